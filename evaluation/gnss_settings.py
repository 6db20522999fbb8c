"""Choose the GNSS graph's settings on training recordings (never the test ones).

For each candidate (the receiver's sigma inflation / the Gauss-Markov correlation time of its error
[s], 0: independent fixes / 0 to leave the wheel IMU chains out), runs ``graph_gnss`` (smoothed) or,
with ``--method graph_gnss_isam2``, the online graph under the outage protocol on the training
recordings and prints the mean maximum error per outage; the smallest is the choice
(``GraphConfig.gnss_sigma_inflate``, ``gnss_correlation_s``, ``methods._gnss_config``). Recordings
run in parallel processes (each single-threaded); the numbers do not depend on the number of workers.

    python evaluation/gnss_settings.py --data /tmp/outages --outages 60:180 --candidates 0.5,1/60,1/60/0 --jobs 2 [--method graph_gnss_isam2] [--set rho_rw=1e-5]
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def outage_maxima(rec, outages: str, method: str, **config) -> tuple[list[float], list[float]]:
    """``method`` on ``rec`` under the outage schedule ``outages``, handed the fixes outside it: per
    outage the maximum horizontal error [m] and that as % of the outage's distance. ``graph_gnss``
    and ``graph_gnss_isam2`` run on ``methods._gnss_config`` / ``_gnss_online_config(rec, **config)``; ``gnss_odometry`` and
    ``gnss_odometry_closed`` as they are."""
    from wmigraph.baselines import gnss_odometry as baselines
    from wmigraph.graph import methods
    from wmigraph.graph.smoother import BatchSmoother, run_incremental
    from wmigraph.outages import OutageSchedule, outage_errors, withhold
    from wmigraph.protocol import Protocol

    gt = rec.ground_truth
    iv = OutageSchedule.parse(outages).intervals(gt.t_s[0], gt.t_s[-1])
    given, proto = withhold(rec, iv), Protocol.from_recording(rec)
    if method == "graph_gnss":
        res = BatchSmoother(given, proto, {}, methods._gnss_config(given, **config), covariance=False).solve()
    elif method == "graph_gnss_isam2":
        res = run_incremental(given, proto, {}, methods._gnss_online_config(given, **config)).running_result()
    else:
        res = getattr(baselines, method)(given, proto, {})
    rows = outage_errors(gt.t_s, gt.score_xy_n_m, res.xy_n_m, iv)
    return [r["max_err_m"] for r in rows], [r["max_err_pct"] for r in rows]


def _one(args):
    path, outages, (inflate, tau, imu), method, extra = args
    from wmigraph.datasets import load_recording

    config = {} if method == "gnss_odometry" else {"gnss_sigma_inflate": inflate, "gnss_correlation_s": tau}
    if config:
        config.update(imu=bool(imu), **extra)
    errs, _ = outage_maxima(load_recording(path), outages, method, **config)
    return path, (inflate, tau, imu), method, errs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data",
        required=True,
        action="append",
        help="folder of recordings; its split 'train' ones are used; repeatable (e.g. the preset simulated "
        "again with another --seed: more training runs, the test runs untouched)",
    )
    ap.add_argument("--outages", default="60:180")
    ap.add_argument(
        "--candidates",
        default="0.5,1,2,4",
        help="inflations, each optionally INFLATE/TAU (Gauss-Markov s)[/0: without the wheel IMU chains]",
    )
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--method",
        default="graph_gnss",
        choices=["graph_gnss", "graph_gnss_isam2"],
        help="the smoothed (batch) or the online (iSAM2) graph",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="a GraphConfig field for every candidate, e.g. rho_rw=1e-5; repeatable",
    )
    args = ap.parse_args()
    from wmigraph.errors import WmigraphError
    from wmigraph.graph.builder import GraphConfig

    try:
        extra = {k: v for item in args.set for k, v in GraphConfig.override(item).items()}
    except WmigraphError as exc:
        raise SystemExit(f"gnss_settings: --set {exc}") from None
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    from wmigraph.recording_io import split_recordings

    paths = split_recordings(args.data, "train")
    cands = [
        tuple(float(x) for x in (c.split("/") + ["0", "1"][len(c.split("/")) - 1 :])[:3])
        for c in args.candidates.split(",")
    ]
    jobs = [(p, args.outages, (None, None, None), "gnss_odometry", extra) for p in paths] + [
        (p, args.outages, c, args.method, extra) for c in cands for p in paths
    ]
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(_one, jobs))
    print(
        f"training recordings: {', '.join(os.path.basename(p) for p in paths)}; outages {args.outages}; {extra or ''}"
    )
    print("| method | inflation / Gauss-Markov [s] | max error per outage [m], per recording | mean |")
    print("|---|---|---|---|")
    means = {}
    for key in [("gnss_odometry", (None, None, None))] + [(args.method, c) for c in cands]:
        per = [r[3] for r in results if (r[2], r[1]) == key]
        mean = float(np.mean(np.concatenate(per))) if per else float("nan")
        means[key] = mean
        print(
            f"| {key[0]} | {'' if key[1][0] is None else f'{key[1][0]:g} / {key[1][1]:g}' + ('' if key[1][2] else ' / no wheel IMU chains')} | {' / '.join(f'{np.mean(x):.2f}' for x in per)} | {mean:.3f} |"
        )
    best = min(cands, key=lambda c: means[(args.method, c)])
    print(
        f"chosen: inflation {best[0]:g}, Gauss-Markov {best[1]:g} s"
        + ("" if best[2] else ", without the wheel IMU chains")
    )


if __name__ == "__main__":
    main()
