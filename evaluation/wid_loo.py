"""WID car, leave one trial out with nested tuning: every tuned graph setting is chosen on the
training trials only.

    python evaluation/wid_loo.py [--trials 02,04,06,08] [--work /tmp/wid_nested] [--seed N] [--nets-only]
                                 [--validation random|precise_reference] [--ensemble N]

For each test trial T (each of the four shared trials once):

1. inner folds: for each other trial V, the heading-invariant WMINet (an ensemble) is trained on
   the remaining two trials (``training/wid_wminet_hi.yaml``; calibrated and its graph inflation
   chosen on its own validation trial), and ``graph_batch`` runs on V with every setting of the
   grid below; the setting with the lowest mean final error over the three V is chosen;
2. outer: the network is trained on the three training trials, and every method runs on T, the
   graph with the chosen setting.

Every trial is loaded with the GNSS antenna's place along the car (the ground truth's point, from
which every lever arm is measured) fitted on that fold's training trials (``wid_antenna.py``: the
two inner ones for a validation trial, the three for the test trial).

The grid (the settings tuned so far on the WID car, now per fold): the hub-DOT gyro noise inflation
(``gyro_noise_inflate``, the vehicle preset's x100 was chosen on 04 and 06). The graph's inflation
of each network's calibrated variance is chosen as the shipped network's is
(:func:`wmigraph.tuning.choose_graph_inflate`, ``wmigraph calibrate --graph``): on the network's
own validation trial, where its calibration was fitted, and stored in its checkpoint. Until
2026-12-22 it was in the inner grid (x1 / x10 / x100); with the calibration that counts the
reference's noise, the inner folds chose x10 for 08's network, whose errors on 08 are biased
over the trial, and the graph ended 1.29 % where it is 0.27 % without the network. The rest
detector's and gap thresholds are physical constants (``wmigraph.rest``, ``wmigraph.gaps``), not
tuned.

Every network is a three-member ensemble (seeds seed, seed + 1, seed + 2), as the WID config
asks: its members share the validation trial with the most precise reference (``validation:
precise_reference``) and the ensemble is calibrated there. ``--ensemble N`` (1: single networks)
and ``--validation random`` (members drawing their own trials, then uncalibratable as an
ensemble) remake the experiments of ``evaluation/logs/learned_factors.md``.

Checkpoints are cached under ``--work`` (a rerun only evaluates; a cached net of another training
config or member count is retrained). Prints the table of final errors
[% of distance] and PRMSE [m] and, per fold, the chosen setting with its inner score.
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from wmigraph.baselines.networks import wminet_hi
from wmigraph.baselines.odometry import wheel_odometry
from wmigraph.datasets.wid import load_trial
from wmigraph.execution import make_executor
from wmigraph.graph.builder import GraphConfig
from wmigraph.graph.methods import batch
from wmigraph.metrics import trajectory_metrics
from wmigraph.predictions import calibration_of
from wmigraph.protocol import Protocol
from wmigraph.training import VALIDATION_CHOICES, TrainConfig, calibrate_checkpoint, load_model, train, train_ensemble
from wmigraph.tuning import choose_graph_inflate

REPO = Path(__file__).resolve().parents[1]
ROOT = REPO / ".." / "shared" / "data" / "wid-car"
GRID = {"gyro_noise_inflate": [10.0, 30.0, 100.0, 300.0]}


def network(
    held_out: list[str],
    work: Path,
    antenna_x_m: float,
    seed: int | None = None,
    choose: bool = True,
    validation: str | None = None,
    ensemble: int = 1,
) -> dict:
    """wminet_hi trained on the shared trials not in ``held_out`` (cached), loaded with the antenna
    those trials give (its labels, the hubs' steps, are the antenna track's through the levers);
    ``seed``, ``validation``: in place of the config's; ``ensemble``: members; ``choose`` False: no
    graph inflation chosen."""
    ckpt = work / f"wminet_hi_without_{'_'.join(sorted(held_out))}.pt"
    data = f"wid:{ROOT}@{','.join(held_out)}?antenna_x_m={antenna_x_m!r}"
    cfg = TrainConfig.from_yaml(REPO / "training" / "wid_wminet_hi.yaml")
    if seed is not None:
        cfg = replace(cfg, seed=seed)
    if validation is not None:
        cfg = replace(cfg, validation=validation)
    loaded = load_model(ckpt, expected_type="wminet_hi") if ckpt.is_file() else None
    # A cached net trained with another config (the committed one has changed since) or another
    # member count is retrained; the file is read again only after a step below rewrote it.
    if (
        loaded is None
        or TrainConfig.of_checkpoint(loaded[1]).to_dict() != cfg.to_dict()
        or loaded[1]["metrics"].get("members", 1) != ensemble
    ):
        if ensemble > 1:
            train_ensemble(cfg, data, ckpt, ensemble, progress=False, executor=make_executor())
        else:
            train(cfg, data, ckpt, progress=False)
        loaded = load_model(ckpt, expected_type="wminet_hi")
    if calibration_of(loaded[1]) is None:
        raise SystemExit(f"{ckpt}: an ensemble whose members validated on different trials has no calibration")
    if not calibration_of(loaded[1]).counts_reference_noise:
        calibrate_checkpoint(ckpt, data)  # a cached net calibrated before the reference's noise counted
        loaded = load_model(ckpt, expected_type="wminet_hi")
    if choose and "graph_inflate_choice" not in calibration_of(loaded[1]).report:
        choose_graph_inflate(ckpt, data)  # on its validation trial, as the shipped network's
        loaded = load_model(ckpt, expected_type="wminet_hi")
    return {"wminet_hi": loaded}


def scores(rec, traj) -> tuple[float, float]:
    m = trajectory_metrics(Protocol.from_recording(rec).t_s, rec.ground_truth.score_xy_n_m, traj.xy_n_m)
    return m["final_err_pct"], m["prmse_m"]


def graph(rec, models, setting: dict, nn: bool = True):
    cfg = GraphConfig.for_recording(rec, **setting)
    if not nn:
        cfg = cfg.without("nn")
    return batch(rec, Protocol.from_recording(rec), models, cfg)


def wid_antenna():
    """The sibling script wid_antenna.py as a module (its per-trial fits and their pooling)."""
    spec = importlib.util.spec_from_file_location("wid_antenna", Path(__file__).with_name("wid_antenna.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", default="02,04,06,08")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "wid_nested_antenna")
    ap.add_argument("--seed", type=int, help="every network's training seed in place of the config's")
    ap.add_argument(
        "--nets-only", action="store_true", help="train the outer networks (calibrated) and stop: for nn_calibration.py"
    )
    ap.add_argument(
        "--validation", choices=VALIDATION_CHOICES, help="every network's validation choice (default: the config's)"
    )
    ap.add_argument("--ensemble", type=int, default=3, help="members per network (the WID config's 3; 1: single nets)")
    args = ap.parse_args()
    variant = (args.validation, args.ensemble)
    args.work.mkdir(parents=True, exist_ok=True)
    trials = args.trials.split(",")
    # The antenna's place along the car is fitted too (evaluation/wid_antenna.py): a trial is
    # loaded with the antenna its fold's training trials give (inner: the two, outer: the three).
    loaded = {}
    antenna = wid_antenna()
    fits = antenna.trial_fits(trials)

    def antenna_of(train):
        return antenna.fold_antenna_x_m(fits, list(train))

    def rec_of(trial, train):
        key = (trial, tuple(sorted(train)))
        if key not in loaded:
            loaded[key] = load_trial(ROOT / f"trial{trial}", test=True, antenna_x_m=antenna_of(train))
        return loaded[key]

    if args.nets_only:
        for test in trials:
            network([test], args.work, antenna_of([v for v in trials if v != test]), args.seed, False, *variant)
        print(f"the outer networks in {args.work}")
        return
    settings = [dict(zip(GRID, values)) for values in itertools.product(*GRID.values())]
    rows, chosen = {}, {}
    t_start = time.perf_counter()
    for test in trials:
        inner = [v for v in trials if v != test]
        table = np.zeros((len(settings), len(inner)))
        for j, val in enumerate(inner):
            fold = [t for t in inner if t != val]
            models = network([test, val], args.work, antenna_of(fold), args.seed, True, *variant)
            rec_val = rec_of(val, fold)
            for i, s in enumerate(settings):
                table[i, j] = scores(rec_val, graph(rec_val, models, s))[0]
        best = int(np.argmin(table.mean(axis=1)))
        chosen[test] = (settings[best], table[best].tolist())
        models = network([test], args.work, antenna_of(inner), args.seed, True, *variant)
        rec = rec_of(test, inner)
        proto = Protocol.from_recording(rec)
        rows[test] = {
            "wheel_odometry": scores(rec, wheel_odometry(rec, proto)),
            "wminet_hi": scores(rec, wminet_hi(rec, proto, models)),
            "graph_batch (preset setting)": scores(rec, graph(rec, models, {})),
            "graph_batch (nested choice)": scores(rec, graph(rec, models, settings[best])),
            "graph_no_nn (nested choice)": scores(rec, graph(rec, models, settings[best], nn=False)),
        }
        print(
            f"trial {test}: chose {settings[best]} (inner final errors {np.round(table[best], 3).tolist()} %), "
            f"its network's graph inflation x{calibration_of(models['wminet_hi'][1]).graph_inflate:g}, "
            f"{time.perf_counter() - t_start:.0f} s so far",
            flush=True,
        )
    methods = list(next(iter(rows.values())))
    print()
    print(
        "| method | "
        + " | ".join(f"{t} final [%] / PRMSE [m]" for t in trials)
        + " | mean final [%] | mean PRMSE [m] |"
    )
    print("|---|" + "---|" * (len(trials) + 2))
    for m in methods:
        vals = [rows[t][m] for t in trials]
        print(
            f"| {m} | "
            + " | ".join(f"{f:.3f} / {p:.2f}" for f, p in vals)
            + f" | {np.mean([v[0] for v in vals]):.3f} | {np.mean([v[1] for v in vals]):.2f} |"
        )


if __name__ == "__main__":
    main()
