"""Cost and accuracy of the chassis-only smoother, batch (LM) against iSAM2, per recording.

    python evaluation/bench_chassis.py [--data morpinet:../shared/data/morpinet] \
        [--models data/checkpoints/morpinet] [--recordings morpinet_b,morpinet_i] [--json FILE]

Per recording: duration, states (every 0.2 s), LM solve time, iSAM2 per-update latency p50 / p99 /
max (one update per state; the latency includes preintegrating the interval and reading the new
state's estimate), and PRMSE of LM, iSAM2 online and iSAM2 final against the recording's ground
truth. Without ``--data`` it runs on the simulated paper preset's test recordings with the shipped
``data/checkpoints/paper`` D-Net.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def row(rec, models) -> dict:
    from wmigraph.graph.chassis import ChassisSmoother
    from wmigraph.graph.smoother import latency_percentiles_ms
    from wmigraph.metrics import prmse_m
    from wmigraph.protocol import Protocol

    proto = Protocol.from_recording(rec)
    truth = rec.ground_truth.score_xy_n_m
    t0 = time.perf_counter()
    sm = ChassisSmoother(rec, proto, models)
    lm = sm.solve()
    lm_s = time.perf_counter() - t0
    online, final, latency_s = sm.solve_incremental()  # the same D-Net distances and factors
    return {
        "recording": rec.name,
        "duration_s": float(proto.t_s[-1] - proto.t_s[0]),
        "states": int(len(sm.knots)),
        "lm_s": lm_s,
        **latency_percentiles_ms(latency_s),
        "isam2_max_ms": float(latency_s.max() * 1e3),
        "prmse_lm_m": prmse_m(truth, lm.xy_n_m),
        "prmse_isam2_online_m": prmse_m(truth, online.xy_n_m),
        "prmse_isam2_final_m": prmse_m(truth, final.xy_n_m),
    }


def main() -> None:
    from wmigraph.cache import cached_simulation
    from wmigraph.datasets import load_recordings
    from wmigraph.pipeline import load_models

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=None, help="recordings (default: the simulated paper preset's test runs)")
    ap.add_argument("--models", default=None, help="folder with dnet.pt (default: the shipped one for the data)")
    ap.add_argument("--recordings", default=None, help="comma-separated recording names (default: all)")
    ap.add_argument("--json", default=None, help="also write the rows as a JSON list")
    args = ap.parse_args()
    recs = load_recordings(args.data or cached_simulation("paper"))
    if not args.data:
        recs = [r for r in recs if r.split == "test"]
    if args.recordings:
        wanted = set(args.recordings.split(","))
        recs = [r for r in recs if r.name in wanted]
        if not recs:
            raise SystemExit(f"none of {sorted(wanted)} in {args.data}")
    default = "morpinet" if args.data and args.data.startswith("morpinet:") else "paper"
    models = load_models(args.models or REPO / "data" / "checkpoints" / default, {"dnet"})
    rows = []
    print(
        f"{'recording':<16} {'s':>6} {'states':>6} {'LM s':>6} {'iSAM2 p50 / p99 / max ms':>26} "
        f"{'PRMSE LM / online / final m':>30}"
    )
    for rec in recs:
        r = row(rec, models)
        rows.append(r)
        print(
            f"{r['recording']:<16} {r['duration_s']:6.0f} {r['states']:6d} {r['lm_s']:6.2f} "
            f"{r['isam2_p50_ms']:8.2f} / {r['isam2_p99_ms']:6.1f} / {r['isam2_max_ms']:6.1f} "
            f"{r['prmse_lm_m']:10.2f} / {r['prmse_isam2_online_m']:6.2f} / {r['prmse_isam2_final_m']:6.2f}",
            flush=True,
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
