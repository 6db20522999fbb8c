"""WID trials as they come: a dropout in one wheel DOT, in every DOT, and a trial without the left
wheels' DOTs, against the intact trial (issue: real recordings as they come).

    python evaluation/wid_dropouts.py [--trials 02,08] [--models-root /tmp/wid_loo]

For each test trial, the heading-invariant WMINet is trained leave-one-trial-out on the other
shared trials (``training/wid_wminet_hi.yaml``; cached under ``--models-root``), every trial loaded
with the GNSS antenna those trials give (``wid_antenna.py``), then each variant
is built as a folder of links to the real files, with the edited DOT files rewritten there (the
shared data is never modified), and evaluated. Prints the clock offsets (against the README's) and
the final error [% of distance] of wheel odometry and graph_batch per variant.
"""

from __future__ import annotations

import argparse
import gzip
import importlib.util
import sys
import tempfile
from pathlib import Path

from wmigraph.baselines.odometry import wheel_odometry
from wmigraph.datasets.wid import list_trials, load_trial
from wmigraph.errors import WmigraphError
from wmigraph.graph.methods import graph_batch
from wmigraph.metrics import trajectory_metrics
from wmigraph.protocol import Protocol
from wmigraph.training import TrainConfig, load_model, train

ROOT = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "wid-car"
README_OFFSETS = {
    "trial02": (-847.866, -715.120),
    "trial04": (-1892.982, -1760.306),
    "trial06": (-2299.670, -2166.973),
    "trial08": (-2600.801, -2468.089),
}
CUT_S = 2.0
CUT_AT_S = 70.0  # seconds into the file, as the held-back trial's 1.6 s dropout


def _cut(src: Path, dst: Path, at_s: float, length_s: float) -> None:
    lines = gzip.open(src, "rt").read().splitlines()
    first = 2 + int(at_s * 120)  # the sep= line and the header come first
    with gzip.open(dst, "wt") as fh:
        fh.write("\n".join(lines[:first] + lines[first + int(length_s * 120) :]) + "\n")


def variant(trial: Path, root: Path, name: str, cut: tuple[str, ...] = (), leave_out: tuple[str, ...] = ()) -> Path:
    folder = root / name / trial.name
    folder.mkdir(parents=True)
    for f in trial.iterdir():
        stem = f.name.split(".")[0]
        if stem.split("_")[0] in leave_out:
            continue
        if stem in cut:
            _cut(f, folder / f.name, CUT_AT_S, CUT_S)
        else:
            (folder / f.name).symlink_to(f.resolve())
    return folder


def wid_antenna():
    """The sibling script wid_antenna.py as a module (its per-trial fits and their pooling)."""
    spec = importlib.util.spec_from_file_location("wid_antenna", Path(__file__).with_name("wid_antenna.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def models_for(trial: str, models_root: Path, antenna_x_m: float) -> dict:
    ckpt = models_root / f"loo{trial}" / "wminet_hi.pt"
    if not ckpt.is_file():
        cfg = TrainConfig.from_yaml(Path(__file__).resolve().parents[1] / "training" / "wid_wminet_hi.yaml")
        train(cfg, f"wid:{ROOT}@{trial}?antenna_x_m={antenna_x_m!r}", ckpt, progress=False)
    return {"wminet_hi": load_model(ckpt, expected_type="wminet_hi")}


def final_pct(rec, method, models) -> float:
    proto = Protocol.from_recording(rec)
    traj = method(rec, proto, models)
    return trajectory_metrics(proto.t_s, rec.ground_truth.score_xy_n_m, traj.xy_n_m)["final_err_pct"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", default="02,08")
    ap.add_argument("--models-root", type=Path, default=Path(tempfile.gettempdir()) / "wid_loo_antenna")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="wid_dropouts_"))
    print(
        "| trial | variant | IMUs | clock B error [ms] | clock A error [ms] | wheel_odometry final [%] | graph_batch final [%] |"
    )
    print("|---|---|---|---|---|---|---|")
    shared = [p.name.replace("trial", "") for p in list_trials(ROOT)]
    fitter = wid_antenna()
    fits = fitter.trial_fits(shared)
    for t in args.trials.split(","):
        trial = ROOT / f"trial{t}"
        antenna = fitter.fold_antenna_x_m(fits, [o for o in shared if o != t])  # the fold's training trials
        models = models_for(t, args.models_root, antenna)
        variants = {
            "intact": variant(trial, work, "intact"),
            "2 s cut from IMU4 (rear left)": variant(trial, work, "cut1", cut=("IMU4",)),
            "2 s cut from every DOT": variant(trial, work, "cutall", cut=("CAR", "IMU1", "IMU2", "IMU3", "IMU4")),
            "no left-wheel DOTs": variant(trial, work, "right", leave_out=("IMU3", "IMU4")),
        }
        for label, folder in variants.items():
            try:
                rec = load_trial(folder, test=True, antenna_x_m=antenna)
            except WmigraphError as exc:
                print(f"| {t} | {label} | refused: {exc} | | | | |")
                continue
            sync = rec.meta["sync"]
            b, a = README_OFFSETS[trial.name]
            err_a = "n/a" if sync["offset_clock_a_s"] is None else f"{(sync['offset_clock_a_s'] - a) * 1e3:+.1f}"
            cells = []
            for method in (wheel_odometry, graph_batch):
                try:
                    cells.append(f"{final_pct(rec, method, models):.3f}")
                except Exception as exc:  # noqa: BLE001 -- report, go on
                    cells.append(f"failed: {type(exc).__name__}: {exc}")
            print(
                f"| {t} | {label} | {len(rec.imus)} | {(sync['offset_clock_b_s'] - b) * 1e3:+.1f} | {err_a} | "
                f"{cells[0]} | {cells[1]} |",
                flush=True,
            )
    sys.exit(0)


if __name__ == "__main__":
    main()
