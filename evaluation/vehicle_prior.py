"""A vehicle's over-spin model from its GNSS training runs (never the test ones).

The graph's rolled distance is rho x D - slip x E, E the distance rolled weighted by the over-spin
regressor (|yaw rate| smoothed at zero by c: ``GraphConfig.over_spin_smoothing_radps``). Without
GNSS the over-spin is barely observable and its prior (``slip_prior`` +- ``slip_sigma``) decides;
online with GNSS it trades against the radius scale until the path has turned enough ways. For
each candidate c this smooths every ``train`` recording of the folders given with all its fixes
(``graph_gnss``, the over-spin's prior uninformative: 0 +- 1) and prints the run's over-spin and
radius scale at its end, and, on simulated runs, the radius scale's error against the truth as the
graph sees it (``wmigraph.sim.truth.radius_scale``: r_eff over the wheel gyro's spin factor). The
choice: the c with the smallest mean absolute radius-scale error; the prior: the mean and standard
deviation (over runs) of its over-spin estimates. They go into the vehicle preset's
``graph_config``. Recordings run in parallel processes (each single-threaded).

    python evaluation/vehicle_prior.py --data /tmp/outages_rtk --data /tmp/outages_rtk_s2 --candidates 0,0.025,0.05,0.1 --jobs 2
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np

#: The over-spin's prior while the population is being measured: wide against any vehicle's.
UNINFORMATIVE = {"slip_prior": 0.0, "slip_sigma": 1.0}


def _one(args):
    path, c = args
    from wmigraph.datasets import load_recording
    from wmigraph.graph import methods
    from wmigraph.graph.smoother import BatchSmoother
    from wmigraph.protocol import Protocol
    from wmigraph.sim import truth

    rec = load_recording(path)
    cfg = methods._gnss_config(rec, over_spin_smoothing_radps=c, **UNINFORMATIVE)
    res = BatchSmoother(rec, Protocol.from_recording(rec), {}, cfg, covariance=False).solve()
    rho, slip = (float(v) for v in res.vehicle[:2])
    simulated = "simulation" in rec.meta
    true_rho = truth.radius_scale(rec) if simulated else float("nan")
    true_slip = truth.over_spin_per_radps(rec) if simulated else float("nan")
    return path, c, rho, slip, true_rho, true_slip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", required=True, action="append", help="folder of recordings with GNSS (its 'train' ones); repeatable"
    )
    ap.add_argument("--candidates", default="0,0.025,0.05,0.1", help="over-spin smoothing c [rad/s]")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from wmigraph.recording_io import split_recordings

    paths = split_recordings(args.data, "train")
    if not paths:
        raise SystemExit(f"vehicle_prior: no 'train' recordings in {', '.join(args.data)}")
    cands = [float(c) for c in args.candidates.split(",")]
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(_one, [(p, c) for c in cands for p in paths]))
    print(f"training recordings ({len(paths)}): {', '.join(os.path.basename(p) for p in paths)}")
    print(
        "| c [rad/s] | over-spin per run [1/(rad/s)] (truth) | mean +- std | radius-scale error per run [%] | mean abs [%] |"
    )
    print("|---|---|---|---|---|")
    score, prior = {}, {}
    for c in cands:
        rows = [r for r in results if r[1] == c]
        slips = np.array([r[3] for r in rows])
        errs = 100.0 * np.array([r[2] - r[4] for r in rows])
        score[c], prior[c] = float(np.mean(np.abs(errs))), (float(slips.mean()), float(slips.std(ddof=1)))
        print(
            f"| {c:g} | {' / '.join(f'{r[3]:.4f} ({r[5]:.4f})' for r in rows)} | {prior[c][0]:.4f} +- {prior[c][1]:.4f} "
            f"| {' / '.join(f'{e:+.3f}' for e in errs)} | {score[c]:.3f} |"
        )
    best = min(cands, key=lambda c: score[c]) if np.all(np.isfinite(list(score.values()))) else cands[0]
    print(
        f"chosen: over_spin_smoothing_radps {best:g}, slip_prior {prior[best][0]:.3f}, slip_sigma {prior[best][1]:.3f}"
    )


if __name__ == "__main__":
    main()
