"""iSAM2 update latency (no lag, the default settings of the checkout given) on one recording folder:
for side-by-side runs of two checkouts on the same data, one after the other.

    git worktree add /tmp/old 6169b9b          # the code as of issue #16
    python evaluation/isam2_latency.py --code /tmp/old --data /tmp/long20
    python evaluation/isam2_latency.py --code . --data /tmp/long20

``/tmp/long20``: bench_graph.py's 20-minute recording written as a folder (see fixed_lag_check.py).
Prints one JSON line: the percentiles, maximum and mean of the per-epoch update time [ms].
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--code", type=Path, required=True, help="the checkout whose wmigraph runs")
    ap.add_argument("--data", type=Path, required=True, help="one recording folder")
    args = ap.parse_args()
    sys.path.insert(0, str(args.code.resolve()))
    import numpy as np

    import wmigraph
    from wmigraph.graph.builder import GraphConfig
    from wmigraph.graph.smoother import run_incremental
    from wmigraph.pipeline import load_models
    from wmigraph.recording_io import read_recording

    try:
        from wmigraph.protocol import Protocol
    except ImportError:  # older checkouts
        from wmigraph.baselines import Protocol

    rec = read_recording(args.data)
    models = load_models(args.code / "data" / "checkpoints" / "paper", {"wminet_hi"})
    t0 = time.perf_counter()
    inc = run_incremental(rec, Protocol.from_recording(rec), models, GraphConfig())
    lat = np.array(inc.latency_s) * 1e3
    p50, p99, p999 = np.percentile(lat, [50, 99, 99.9])
    row = {"code": str(Path(wmigraph.__file__).parents[1]), "epochs": len(lat), "p50_ms": p50, "p99_ms": p99}
    row.update({"p99.9_ms": p999, "max_ms": float(lat.max()), "mean_ms": float(lat.mean())})
    print(json.dumps({**row, "wall_s": time.perf_counter() - t0}))


if __name__ == "__main__":
    main()
