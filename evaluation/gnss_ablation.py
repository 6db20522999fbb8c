"""What each factor family of the GNSS graphs contributes during outages: ``graph_gnss`` (smoothed)
and ``graph_gnss_isam2`` (online) on simulated recordings under the outage protocol, as shipped
and with one family or choice left out, the mean maximum error per outage.

    python evaluation/gnss_ablation.py --data /tmp/outages [--split test] [--outages 60:180] [--jobs 2]

The variants are ``GraphConfig`` fields over the graphs' own configuration (``methods._gnss_config``):
a factor family off (``physics``: the rolling constraint, ``wc``: the wheelbase; the axles'
attitude, ``heading``, acts on the wheel IMU chains, which these graphs leave out), the heading
state off (GNSS fixes only; the heading left to the chassis gyro), the wheel IMU chains on, and the
fixes taken as independent. A variant the graph cannot solve is reported with its reason. For reporting: nothing
here is chosen (the settings come from the training runs, ``gnss_settings.py``). Recordings run in
parallel processes (each single-threaded); the numbers do not depend on ``--jobs``.
"""

from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from gnss_settings import outage_maxima  # noqa: E402  (a sibling script: one recording's errors per outage)

VARIANTS = {
    "as shipped": {},
    "without the rolling constraint (physics)": {"physics": False},
    "without the wheelbase (wc)": {"wc": False},
    "without the heading state (fixes only)": {"gnss_heading_state": False},
    "with the wheel IMU chains (imu)": {"imu": True},
    "fixes as independent (gnss_correlation_s 0)": {"gnss_correlation_s": 0.0},
}
METHODS = ("graph_gnss", "graph_gnss_isam2")


def _one(args):
    path, outages, method, variant = args
    from wmigraph.datasets import load_recording
    from wmigraph.errors import reason_of

    rec = load_recording(path)
    try:
        return path, method, variant, outage_maxima(rec, outages, method, **VARIANTS[variant])[0], None
    except Exception as exc:  # a variant that cannot be solved is a result, reported as such
        return path, method, variant, None, reason_of(exc)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, action="append", help="folder of simulated recordings; repeatable")
    ap.add_argument("--split", default="test")
    ap.add_argument("--outages", default="60:180")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from wmigraph.recording_io import split_recordings

    paths = split_recordings(args.data, args.split)
    jobs = [(p, args.outages, m, v) for v in VARIANTS for m in METHODS for p in paths]
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(_one, jobs))
    names = [os.path.basename(p) for p in paths]
    print(f"{', '.join(args.data)} ({args.split}), outages {args.outages}: mean max error per outage [m]")
    print(f"| variant | method | {' | '.join(names)} | mean |")
    print("|---|---|" + "---|" * (len(names) + 1))
    for v in VARIANTS:
        for m in METHODS:
            rows = [r for r in results if r[1] == m and r[2] == v]
            failed = [f"{os.path.basename(r[0])}: {r[4]}" for r in rows if r[3] is None]
            cells = " | ".join("fails" if r[3] is None else f"{np.mean(r[3]):.2f}" for r in rows)
            mean = "-" if failed else f"{np.mean(np.concatenate([r[3] for r in rows])):.2f}"
            print(f"| {v} | {m} | {cells} | {mean} |")
            for line in failed:
                print(f"|   | {line} |")


if __name__ == "__main__":
    main()
