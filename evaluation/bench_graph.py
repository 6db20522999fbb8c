"""Cost of the two-chain smoother on recordings of 1, 5 and 20 minutes (simulated, varied preset).

    python evaluation/bench_graph.py [--minutes 1,5,20] [--threads 2] [--json FILE]

Per length: graph build time (network inference, preintegration, factors), batch Levenberg-Marquardt
solve time, iSAM2 per-update latency p50/p99 (one update per 5 Hz epoch, no lag; the latency
includes building the epoch's factors and reading its estimate), peak resident memory of the
process that did it, and the same latencies with a 4 s fixed lag. Each length runs in its own
process so its peak memory is its own. Targets (issue #5, 2 cores): batch under 10 s at 20 minutes,
iSAM2 p50 under 5 ms and p99 under 50 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
KEYS = ["minutes", "epochs", "build_s", "batch_solve_s", "isam2_p50_ms", "isam2_p99_ms", "peak_rss_mb"]
LAG_S = 4.0


def _recording(minutes: float):
    from wmigraph.sim.simulator import SimConfig, simulate_run

    cfg = SimConfig.load("varied")
    cfg.groups = [
        dict(
            cfg.groups[0],
            name=f"bench_{minutes:g}min",
            count=1,
            split="test",
            duration_s=[60.0 * minutes, 60.0 * minutes],
        )
    ]
    ((spec, ss),) = cfg.runs()
    return simulate_run(cfg, spec, ss).recording


def one(minutes: float) -> dict:
    from wmigraph.graph.builder import GraphConfig
    from wmigraph.graph.smoother import (
        BatchSmoother,
        latency_percentiles_ms,
        run_incremental,
    )
    from wmigraph.pipeline import load_models
    from wmigraph.protocol import Protocol

    rec = _recording(minutes)
    proto = Protocol.from_recording(rec)
    models = load_models(REPO / "data" / "checkpoints" / "paper", {"wminet_hi"})
    t0 = time.perf_counter()
    sm = BatchSmoother(rec, proto, models, covariance=False)
    sm.graph, sm.initial = sm.build()
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = sm.solve_built()
    batch_s = time.perf_counter() - t0
    inc = run_incremental(rec, proto, models, GraphConfig())
    final = inc.final()
    lag_s = run_incremental(rec, proto, models, GraphConfig(fixed_lag_s=LAG_S)).latency_s
    rms = float(np.sqrt(np.mean(np.sum((final.xy_n_m - res.xy_n_m) ** 2, axis=1))))
    return {
        "minutes": minutes,
        "epochs": len(proto.t_s),
        "build_s": build_s,
        "batch_solve_s": batch_s,
        **latency_percentiles_ms(inc.latency_s),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        **latency_percentiles_ms(lag_s, prefix="lag"),
        "lm_iterations": res.stats["iterations"],
        "isam2_final_vs_batch_rms_m": rms,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", default="1,5,20")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--one", type=float, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one is not None:
        print(json.dumps(one(args.one)))
        return
    env = dict(os.environ, OMP_NUM_THREADS=str(args.threads), MKL_NUM_THREADS=str(args.threads))
    rows = []
    print(
        f"{'min':>4} {'epochs':>6} {'build s':>8} {'batch s':>8} {'iSAM2 p50 ms':>12} {'p99 ms':>7} "
        f"{'peak MB':>8} | {'lag p50':>7} {'lag p99':>7} {'LM it':>5} {'final-batch m':>13}",
        flush=True,
    )
    for m in [float(x) for x in args.minutes.split(",")]:
        out = subprocess.run([sys.executable, __file__, "--one", str(m)], capture_output=True, text=True, env=env)
        if out.returncode != 0:
            sys.exit(f"bench_graph: {m:g} min failed:\n{out.stderr[-2000:]}")
        r = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(r)
        print(
            f"{r['minutes']:>4g} {r['epochs']:>6d} {r['build_s']:>8.2f} {r['batch_solve_s']:>8.2f} "
            f"{r['isam2_p50_ms']:>12.2f} {r['isam2_p99_ms']:>7.1f} {r['peak_rss_mb']:>8.0f} | "
            f"{r['lag_p50_ms']:>7.2f} {r['lag_p99_ms']:>7.1f} {r['lm_iterations']:>5d} {r['isam2_final_vs_batch_rms_m']:>13.4f}",
            flush=True,
        )
    if args.json:
        args.json.write_text(json.dumps([{k: r[k] for k in KEYS} for r in rows], indent=1) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
