"""Choose the radius-scale prior's width on training recordings (never the test ones).

The graph's vehicle state starts from r_eff / r_nominal = 1 with a prior of ``rho_sigma``; a tight
prior keeps IMU errors out where the data see the radius poorly (slow runs), a loose one lets the
IMU chains and the rolling correct a tyre that is really 1-2 % off (fast runs). For each candidate
width this runs the graph without the network (``graph_no_nn``: the network's own training runs
would be in-sample for it) on every ``train`` recording of the folders given and prints PRMSE [m]
per recording and the mean; the smallest mean is the choice (the vehicle preset's
``graph_config.rho_sigma``). Recordings run in parallel processes (each single-threaded); the
numbers do not depend on the number of workers.

    python evaluation/radius_prior.py --data /tmp/wide --candidates 0.003,0.006,0.012,0.024 --jobs 2
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def _one(args):
    path, rho_sigma = args
    from wmigraph.graph.builder import GraphConfig
    from wmigraph.graph.smoother import BatchSmoother
    from wmigraph.metrics import prmse_m
    from wmigraph.protocol import Protocol
    from wmigraph.recording_io import read_recording

    rec = read_recording(path)
    cfg = GraphConfig.for_recording(rec, nn=False, rho_sigma=rho_sigma)
    res = BatchSmoother(rec, Protocol.from_recording(rec), {}, cfg, covariance=False).solve()
    return path, rho_sigma, prmse_m(rec.ground_truth.score_xy_n_m, res.xy_n_m), float(res.vehicle[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", required=True, action="append", help="folder of recordings (its 'train' ones); repeatable"
    )
    ap.add_argument("--candidates", default="0.003,0.006,0.012,0.024", help="prior widths of r_eff / r_nominal")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from wmigraph.recording_io import split_recordings

    paths = split_recordings(args.data, "train")
    if not paths:
        raise SystemExit(f"radius_prior: no 'train' recordings in {', '.join(args.data)}")
    cands = [float(c) for c in args.candidates.split(",")]
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(_one, [(p, c) for c in cands for p in paths]))
    print(f"training recordings ({len(paths)}): {', '.join(os.path.basename(p) for p in paths)}")
    print("| rho_sigma | PRMSE [m] per recording | mean PRMSE [m] | final radius scale, range |")
    print("|---|---|---|---|")
    means = {}
    for c in cands:
        rows = [r for r in results if r[1] == c]
        means[c] = float(np.mean([r[2] for r in rows]))
        scales = [r[3] for r in rows]
        print(
            f"| {c:g} | {' / '.join(f'{r[2]:.3f}' for r in rows)} | {means[c]:.4f} | {min(scales):.4f}-{max(scales):.4f} |"
        )
    print(f"chosen: rho_sigma {min(cands, key=means.get):g}")


if __name__ == "__main__":
    main()
