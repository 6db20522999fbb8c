"""The robust preset's test runs against the same runs without the sensor defects (same seed):
rest detection against the simulator's truth, heading drift while parked, and every method's
final error with / without the defects.

    python evaluation/robust_preset.py [--work /tmp/robust_check]

Simulates ``robust`` with and without its defects into ``--work`` (reused when there), evaluates
the methods below on both with the shipped paper checkpoints, and prints two tables.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from wmigraph.datasets import load_recordings
from wmigraph.heading import chassis_yaw_at
from wmigraph.pipeline import EvaluationPipeline
from wmigraph.protocol import Protocol
from wmigraph.rest import rests_of
from wmigraph.sim.simulator import simulate_preset

REPO = Path(__file__).resolve().parents[1]
METHODS = [
    "wheel_odometry",
    "wminet_hi",
    "graph_batch",
    "graph_isam2",
    "graph_no_nn",
    "graph_chassis",
    "wmin_2d",
    "wminet",
    "morpinet",
]


def evaluated(work: Path, defects: bool) -> tuple[Path, pd.DataFrame]:
    data, out = work / f"sim_{defects}", work / f"eval_{defects}"
    if not data.is_dir():
        simulate_preset("robust", data, defects=defects, progress=False)
    if not (out / "metrics.csv").is_file():
        EvaluationPipeline(
            str(data), out, REPO / "data" / "checkpoints" / "paper", METHODS, overwrite=True, progress=False
        ).run()
    return data, pd.read_csv(out / "metrics.csv")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "robust_check")
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    data, with_defects = evaluated(args.work, True)
    _, without = evaluated(args.work, False)
    print("| run | rests (truth / found) | largest edge error [s] | parked heading drift [deg/min] | gaps kept |")
    print("|---|---|---|---|---|")
    for rec in load_recordings(str(data)):
        truth = np.array(rec.meta["simulation"]["truth"]["rests_s"])
        found = rests_of(rec).intervals_s
        edge = np.abs(found - truth).max() if found.shape == truth.shape else float("nan")
        proto = Protocol.from_recording(rec)
        err = chassis_yaw_at(rec, proto.t_s, proto.yaw0_rad) - rec.ground_truth.exact_yaw_rad
        drift = []
        for a, b in truth:
            if b - a >= 20.0:  # parked
                i0, i1 = np.searchsorted(proto.t_s, [a, b])
                i1 = min(i1, len(proto.t_s)) - 1
                drift.append(abs(np.rad2deg(err[i1] - err[i0])) / ((proto.t_s[i1] - proto.t_s[i0]) / 60.0))
        gaps = sum(d.get("gaps", 0) for d in rec.meta.get("defects", {}).values())
        print(
            f"| {rec.name} | {len(truth)} / {len(found)} | {edge:.3f} | {', '.join(f'{d:.3f}' for d in drift)} | {gaps} |"
        )
    print()
    print("| method | final error with defects [%] | without [%] | ratio of means | worst ratio of a run |")
    print("|---|---|---|---|---|")
    a = with_defects.pivot(index="recording", columns="method", values="final_err_pct")
    b = without.pivot(index="recording", columns="method", values="final_err_pct")
    for m in METHODS:
        ratio = a[m] / b[m]
        print(f"| {m} | {a[m].mean():.3f} | {b[m].mean():.3f} | {a[m].mean() / b[m].mean():.2f} | {ratio.max():.2f} |")


if __name__ == "__main__":
    main()
