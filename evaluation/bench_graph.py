"""Cost of the two-chain smoother on simulated recordings of 1, 5, 20 and 120 minutes (varied preset).

    python evaluation/bench_graph.py [--minutes 1,5,20,120] [--parts batch,isam2,lag] [--threads 2] [--json FILE]
                                     [--window-check 20] [--whole-check M]

Per length, each part in its own process (so that its peak memory is its own), on the same
recording (simulated once, handed over in a temporary file):

- batch: graph build time (inputs, network inference, preintegration, factors) and smoothing time
  (Levenberg-Marquardt; past ``GraphConfig.batch_max_s`` in windows, :mod:`wmigraph.graph.windowed`,
  whose build and solve times are summed over its forward and backward passes), peak resident memory;
- isam2: per-update latency p50/p99 (one update per 5 Hz epoch, no lag; the latency includes
  building the epoch's factors and reading its estimate), peak memory, and up to 20 minutes the
  final estimate's RMS distance from the batch's;
- lag: the same latencies with a 4 s fixed lag.

``--parts``: which of batch, isam2 and lag to run (batch always: the others compare with it).
A length may be listed more than once (``--minutes 20,120,20 --parts batch``: the same seeded
recordings, their runs interleaved, for a ratio on a machine whose speed drifts).
``--window-check M``: at M minutes also the windowed smoother (10-minute windows, as a longer
recording gets them) against the whole batch: the largest and mean distance of the reference
point, and its time. ``--whole-check M``: at M minutes also the whole recording in one batch
solve, however much memory that takes (past ``batch_max_s`` the batch part is windowed): the
windowed track's largest and mean distance from it, its time and peak memory. Targets (issue #16,
2 cores): see evaluation/README.md.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
KEYS = [
    "minutes",
    "epochs",
    "build_s",
    "batch_solve_s",
    "windows",
    "peak_rss_mb",
    "isam2_p50_ms",
    "isam2_p99_ms",
    "isam2_peak_rss_mb",
    "lag_p50_ms",
    "lag_p99_ms",
    "lag_peak_rss_mb",
]
LAG_S = 4.0
FINAL_UP_TO_MIN = 20.0


def _recording(minutes: float):
    """The bench's recording as ``load_recordings`` would hand it over (its wheel IMU clocks aligned
    to the chassis IMU's: the simulator's drift, 20 ppm per IMU, is 0.2 s at 120 minutes)."""
    from wmigraph.clocks import align_clocks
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
    return align_clocks(simulate_run(cfg, spec, ss).recording)


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def part(name: str, rec_file: Path, work: Path) -> dict:
    from wmigraph.graph.builder import GraphConfig
    from wmigraph.graph.smoother import BatchSmoother, latency_percentiles_ms, run_incremental
    from wmigraph.pipeline import load_models
    from wmigraph.protocol import Protocol

    rec = pickle.loads(rec_file.read_bytes())
    proto = Protocol.from_recording(rec)
    models = load_models(REPO / "data" / "checkpoints" / "paper", {"wminet_hi"})
    minutes = (proto.t_s[-1] - proto.t_s[0]) / 60.0
    if name == "batch":
        cpu0 = time.process_time()
        t0 = time.perf_counter()
        sm = BatchSmoother(rec, proto, models, covariance=False)
        inputs_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = sm.solve()
        total_s = time.perf_counter() - t0
        cpu_s = time.process_time() - cpu0
        np.save(work / "batch_xy.npy", res.xy_n_m)
        build_s = inputs_s + res.stats["build_s"]
        return {
            "epochs": len(proto.t_s),
            "build_s": build_s,
            "batch_solve_s": inputs_s + total_s - build_s,
            # CPU time of build and solve (every thread): steadier than the wall clock where the
            # machine's speed drifts (other tenants) between the runs of a side-by-side comparison.
            "cpu_s": cpu_s,
            "windows": res.stats.get("windows", 1),
            "lm_iterations": res.stats["iterations"],
            "peak_rss_mb": _peak_mb(),
            # Where a windowed solve's time went (LM, marginals, back-substitution, spilled nets).
            "solver_stats": {k: v for k, v in res.stats.items() if isinstance(v, (int, float))},
        }
    if name in ("window", "whole"):
        # Against the batch part: forced windows (window), or one solve however long (whole).
        batch = np.load(work / "batch_xy.npy")
        cfg = GraphConfig.for_recording(rec, batch_max_s=0.0 if name == "window" else np.inf)
        t0 = time.perf_counter()
        res = BatchSmoother(rec, proto, models, cfg, covariance=False).solve()
        d = np.linalg.norm(res.xy_n_m - batch, axis=1)
        pre, dist = ("windowed", "windowed_vs_batch") if name == "window" else ("whole", "batch_vs_whole")
        extra = {"windowed_windows": res.stats["windows"]} if name == "window" else {}
        return {
            f"{pre}_s": time.perf_counter() - t0,
            f"{pre}_lm_iterations": res.stats["iterations"],
            f"{dist}_max_m": float(d.max()),
            f"{dist}_mean_m": float(d.mean()),
            f"{pre}_peak_rss_mb": _peak_mb(),
            **extra,
        }
    lag = LAG_S if name == "lag" else None
    inc = run_incremental(rec, proto, models, GraphConfig(fixed_lag_s=lag))
    out = {**latency_percentiles_ms(inc.latency_s, prefix=name), f"{name}_peak_rss_mb": _peak_mb()}
    # How the latency grows along the run: the p50 of each 20 minutes of updates (6000 at 5 Hz; the
    # last 20 also take what is left over).
    lat_ms = np.asarray(inc.latency_s) * 1e3
    block = np.minimum(np.arange(len(lat_ms)) // 6000, max(1, len(lat_ms) // 6000) - 1)
    out[f"{name}_p50_by_20min_ms"] = [float(np.median(lat_ms[block == b])) for b in range(block[-1] + 1)]
    if name == "isam2" and minutes <= FINAL_UP_TO_MIN + 1e-6:
        batch = np.load(work / "batch_xy.npy")
        final = inc.final()
        out["isam2_final_vs_batch_rms_m"] = float(np.sqrt(np.mean(np.sum((final.xy_n_m - batch) ** 2, axis=1))))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", default="1,5,20,120")
    ap.add_argument("--parts", default="batch,isam2,lag", help="of batch, isam2, lag (batch is always run)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--window-check", type=float, default=20.0, help="minutes at which to compare windowed and batch")
    ap.add_argument(
        "--whole-check",
        type=float,
        default=None,
        help="minutes at which to solve the whole recording in one batch (whatever its memory) against the batch part",
    )
    ap.add_argument("--part", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--rec", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--work", type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.part is not None:
        print(json.dumps(part(args.part, args.rec, args.work)))
        return
    env = dict(os.environ, OMP_NUM_THREADS=str(args.threads), MKL_NUM_THREADS=str(args.threads))
    rows = []
    print(
        f"{'min':>4} {'epochs':>6} {'build s':>8} {'smooth s':>8} {'win':>3} {'peak MB':>8} | "
        f"{'iSAM2 p50':>9} {'p99 ms':>7} {'MB':>6} | {'lag p50':>7} {'lag p99':>7} {'MB':>6} | {'final-batch m':>13}",
        flush=True,
    )
    for m in [float(x) for x in args.minutes.split(",")]:
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(tmp)
            rec_file = work / "rec.pkl"
            rec_file.write_bytes(pickle.dumps(_recording(m)))
            r = {"minutes": m}
            parts = ["batch"] + [p for p in ("isam2", "lag") if p in args.parts.split(",")]
            parts += ["window"] if abs(m - args.window_check) < 1e-9 else []
            parts += ["whole"] if args.whole_check is not None and abs(m - args.whole_check) < 1e-9 else []
            for p in parts:
                cmd = [sys.executable, __file__, "--part", p, "--rec", str(rec_file), "--work", str(work)]
                out = subprocess.run(cmd, capture_output=True, text=True, env=env)
                if out.returncode != 0:
                    sys.exit(f"bench_graph: {m:g} min, {p} failed:\n{out.stderr[-2000:]}")
                r.update(json.loads(out.stdout.strip().splitlines()[-1]))
        rows.append(r)
        nan = float("nan")
        fin = r.get("isam2_final_vs_batch_rms_m", nan)
        print(
            f"{m:>4g} {r['epochs']:>6d} {r['build_s']:>8.2f} {r['batch_solve_s']:>8.2f} {r['windows']:>3d} "
            f"{r['peak_rss_mb']:>8.0f} | {r.get('isam2_p50_ms', nan):>9.2f} {r.get('isam2_p99_ms', nan):>7.1f} "
            f"{r.get('isam2_peak_rss_mb', nan):>6.0f} | {r.get('lag_p50_ms', nan):>7.2f} {r.get('lag_p99_ms', nan):>7.1f} "
            f"{r.get('lag_peak_rss_mb', nan):>6.0f} | {fin:>13.4f}",
            flush=True,
        )
        if "windowed_s" in r:
            print(
                f"     windowed ({r['windowed_windows']} window solves): {r['windowed_s']:.1f} s, "
                f"{r['windowed_peak_rss_mb']:.0f} MB, from the whole batch: max {r['windowed_vs_batch_max_m'] * 100:.2f} cm, "
                f"mean {r['windowed_vs_batch_mean_m'] * 100:.2f} cm",
                flush=True,
            )
        if "whole_s" in r:
            print(
                f"     whole batch in one solve: {r['whole_s']:.1f} s, {r['whole_lm_iterations']} LM iterations, "
                f"{r['whole_peak_rss_mb']:.0f} MB; the batch part from it: max {r['batch_vs_whole_max_m'] * 100:.2f} cm, "
                f"mean {r['batch_vs_whole_mean_m'] * 100:.2f} cm",
                flush=True,
            )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
