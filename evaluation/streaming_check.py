"""The streaming front end (wmigraph.graph.streaming) against IncrementalSmoother on recorded runs,
and its memory over a long replay.

1. **Same estimates.** Each recording of ``--data`` (default: the paper preset's test runs,
   simulated into a temporary folder) is replayed sample by sample, merged over its IMUs in time
   order, through ``StreamingSmoother``, and run through ``IncrementalSmoother`` with causal biases
   (``GraphConfig.causal_biases``), without a lag and with ``--lag``: the largest difference of the
   running estimates (what the robot saw) and of the final trajectories, the per-sample latency
   (``add`` calls that completed no epoch) and the per-epoch one (its inputs and iSAM2 update). Beside it, the running estimate's PRMSE with causal and with
   whole-recording biases (the latter is what ``graph_isam2`` reports).
2. **Memory.** A simulated ``--replay-minutes`` recording (varied preset, as
   ``bench_graph.py``) replayed with the fixed lag: every simulated minute the process's RSS and the
   samples the front end holds.

    python evaluation/streaming_check.py [--data DIR] [--lag 4] [--replay-minutes 20 | --replay DIR] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "evaluation"))

from wmigraph.datasets import load_recording  # noqa: E402
from wmigraph.graph.builder import GraphConfig  # noqa: E402
from wmigraph.graph.smoother import run_incremental  # noqa: E402
from wmigraph.graph.streaming import StreamingSmoother, samples_in_time_order  # noqa: E402
from wmigraph.graph.windowed import resident_mb  # noqa: E402
from wmigraph.metrics import prmse_m  # noqa: E402
from wmigraph.pipeline import load_models  # noqa: E402
from wmigraph.protocol import Protocol  # noqa: E402
from wmigraph.recording_io import list_recordings, write_recording  # noqa: E402

MODELS = REPO / "data" / "checkpoints" / "paper"


def _paper_test_runs(folder: Path) -> Path:
    """The paper preset's test runs (the demo's, same seeds), simulated into ``folder``."""
    from wmigraph.sim.simulator import SimConfig, simulate_run

    cfg = SimConfig.load("paper")
    for spec, ss in cfg.runs():
        if spec.split == "test":
            write_recording(simulate_run(cfg, spec, ss).recording, folder / spec.name)
    return folder


def stream(rec, proto, models, cfg, every_s: float | None = None):
    """Replay ``rec`` through a StreamingSmoother: (smoother, emitted estimates, add() latencies [s],
    [(data minute, RSS MB, buffered samples)] every ``every_s`` of data)."""
    st = StreamingSmoother(rec, models, proto.xy0_n_m, proto.yaw0_rad, cfg, epoch_times_s=proto.t_s)
    emitted, marks = [], []
    # Preallocated: a Python list of 700,000 latencies would itself grow the RSS being measured.
    n = sum(len(s) for s in rec.imus.values())
    lat, quiet = np.empty(n), np.zeros(n, bool)
    next_mark = proto.t_s[0] if every_s else np.inf
    for i, (name, t, acc, gyr) in enumerate(samples_in_time_order(rec)):
        t0 = time.perf_counter()
        new = st.add(name, t, acc, gyr)
        lat[i] = time.perf_counter() - t0
        quiet[i] = not new
        emitted += new
        if t >= next_mark:
            states = st.smoother.isam.calculateEstimate().size() if st.smoother.k >= 0 else 0
            marks.append((round((t - proto.t_s[0]) / 60.0, 1), round(resident_mb(), 1), st.buffered_samples(), states))
            next_mark += every_s
    emitted += st.finish()
    # Per sample: the calls that completed no epoch (the others are the epochs' cost, timed apart).
    return st, emitted, lat[quiet], marks


def compare(rec, models, lag) -> dict:
    proto = Protocol.from_recording(rec)
    gt = rec.ground_truth.score_xy_n_m
    cfg = GraphConfig.for_recording(rec, causal_biases=True, fixed_lag_s=lag)
    ref = run_incremental(rec, proto, models, cfg)
    st, emitted, lat, _ = stream(rec, proto, models, cfg)
    run = np.array([e.xy_n_m for e in emitted])
    row = {
        "recording": rec.name,
        "lag_s": lag,
        "epochs": len(emitted),
        "running_max_diff_m": float(np.abs(run - ref.running_result().xy_n_m).max()),
        "final_max_diff_m": float(np.abs(st.final().xy_n_m - ref.final().xy_n_m).max()),
        "add_p50_us": float(np.percentile(lat, 50) * 1e6),
        "add_p99_us": float(np.percentile(lat, 99) * 1e6),
        "epoch_p50_ms": float(np.percentile(st.epoch_latency_s, 50) * 1e3),
        "epoch_p99_ms": float(np.percentile(st.epoch_latency_s, 99) * 1e3),
        "running_prmse_causal_m": prmse_m(gt, run),
    }
    whole = run_incremental(rec, proto, models, GraphConfig.for_recording(rec, fixed_lag_s=lag))
    row["running_prmse_whole_m"] = prmse_m(gt, whole.running_result().xy_n_m)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, help="recordings folder (default: the paper test runs, simulated)")
    ap.add_argument("--lag", type=float, default=4.0, help="fixed lag [s] of the second comparison and the replay")
    ap.add_argument("--replay-minutes", type=float, default=20.0, help="0: no memory replay")
    ap.add_argument("--replay", type=Path, help="a recording folder to replay instead of simulating one")
    ap.add_argument("--json", type=Path, help="write the rows here")
    ap.add_argument("--replay-only", action="store_true", help="skip the comparison with IncrementalSmoother")
    args = ap.parse_args()
    models = load_models(MODELS, {"wminet_hi"})
    out = {"equality": [], "replay": None}
    with tempfile.TemporaryDirectory(prefix="wmigraph-stream-") as tmp:
        data = args.data or (None if args.replay_only else _paper_test_runs(Path(tmp)))
        print(
            "recording        lag   epochs  running diff  final diff  add p50/p99 [us]  epoch p50/p99 [ms]  PRMSE causal/whole [m]"
        )
        for folder in [] if args.replay_only else list_recordings(data):
            rec = load_recording(folder)
            for lag in (None, args.lag):
                r = compare(rec, models, lag)
                out["equality"].append(r)
                print(
                    f"{r['recording']:<16} {lag or 0:>4g} {r['epochs']:>8} {r['running_max_diff_m']:>12.2e} "
                    f"{r['final_max_diff_m']:>11.2e} {r['add_p50_us']:>8.1f} / {r['add_p99_us']:<7.1f} "
                    f"{r['epoch_p50_ms']:>8.1f} / {r['epoch_p99_ms']:<8.1f} "
                    f"{r['running_prmse_causal_m']:.4f} / {r['running_prmse_whole_m']:.4f}",
                    flush=True,
                )
    if args.replay_minutes > 0:
        from bench_graph import _recording

        rec = load_recording(args.replay) if args.replay else _recording(args.replay_minutes)
        proto = Protocol.from_recording(rec)
        cfg = GraphConfig.for_recording(rec, causal_biases=True, fixed_lag_s=args.lag)
        t0 = time.perf_counter()
        st, emitted, lat, marks = stream(rec, proto, models, cfg, every_s=60.0)
        wall = time.perf_counter() - t0
        print(f"\nreplay of {args.replay_minutes:g} min ({len(emitted)} epochs, lag {args.lag:g} s) in {wall:.0f} s")
        print("minute  RSS [MB]  buffered samples  smoother variables")
        for m, rss, n, states in marks:
            print(f"{m:>6} {rss:>9} {n:>17} {states:>19}")
        out["replay"] = {
            "minutes": args.replay_minutes,
            "lag_s": args.lag,
            "wall_s": wall,
            "marks": marks,
            "epoch_p50_ms": float(np.percentile(st.epoch_latency_s, 50) * 1e3),
            "epoch_p99_ms": float(np.percentile(st.epoch_latency_s, 99) * 1e3),
            "add_p99_us": float(np.percentile(lat, 99) * 1e6),
        }
        print(
            f"epoch p50 / p99 {out['replay']['epoch_p50_ms']:.1f} / {out['replay']['epoch_p99_ms']:.1f} ms, "
            f"add() p99 {out['replay']['add_p99_us']:.1f} us"
        )
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
