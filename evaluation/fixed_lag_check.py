"""The fixed-lag iSAM2 smoother on one recording with Cholesky and with QR factorisation: whether it
runs to the end (or the epoch where it fails), its update latency, its PRMSE, and how far the two
final trajectories are apart.

    python evaluation/fixed_lag_check.py --data REC_FOLDER [--lag 4]

A long recording as ``bench_graph.py`` simulates it: ``python -c "import sys; sys.path.insert(0,
'evaluation'); from bench_graph import _recording; from wmigraph.recording_io import
write_recording; write_recording(_recording(120), '/tmp/long120')"``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from wmigraph.datasets import load_recording  # noqa: E402
from wmigraph.errors import WmigraphError  # noqa: E402
from wmigraph.graph.builder import GraphConfig, GraphInputs  # noqa: E402
from wmigraph.graph.smoother import IncrementalSmoother, latency_percentiles_ms  # noqa: E402
from wmigraph.metrics import prmse_m  # noqa: E402
from wmigraph.pipeline import load_models  # noqa: E402
from wmigraph.protocol import Protocol  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="one recording folder")
    ap.add_argument("--lag", type=float, default=4.0)
    args = ap.parse_args()
    rec = load_recording(args.data)
    proto = Protocol.from_recording(rec)
    models = load_models(REPO / "data" / "checkpoints" / "paper", {"wminet_hi"})
    finals = {}
    print(f"{rec.name}: {len(proto.t_s)} epochs, lag {args.lag:g} s")
    for name, qr in (("cholesky", False), ("qr", True)):
        inputs = GraphInputs(rec, proto, models, GraphConfig(fixed_lag_s=args.lag, isam2_qr=qr))
        sm = IncrementalSmoother(inputs, covariance=False)
        t0 = time.perf_counter()
        try:
            for k in range(inputs.K):
                sm.push(inputs.epoch(k))
        except WmigraphError as exc:
            print(f"{name:<9} FAILED at epoch {k} after {time.perf_counter() - t0:.0f} s: {str(exc)[:160]}", flush=True)
            continue
        final = sm.final()
        finals[name] = final.xy_n_m
        lat = latency_percentiles_ms(sm.latency_s, "lag")
        print(
            f"{name:<9} ran to the end in {time.perf_counter() - t0:.0f} s; update p50 {lat['lag_p50_ms']:.1f} ms, "
            f"p99 {lat['lag_p99_ms']:.1f} ms; PRMSE {prmse_m(rec.ground_truth.score_xy_n_m, final.xy_n_m):.4f} m",
            flush=True,
        )
    if len(finals) == 2:
        print(f"final trajectories apart by {float(np.abs(finals['qr'] - finals['cholesky']).max()):.2e} m at most")


if __name__ == "__main__":
    main()
