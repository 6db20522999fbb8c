"""Backends side by side (issue #16): ``wmigraph evaluate`` of 8 simulated recordings with 1 and 2
local workers and with Ray on a local 2-CPU runtime, in one run, on the same data and checkpoints.

    python evaluation/bench_scale.py [--json FILE] [--methods M1,M2] [--keep DIR]

The recordings: the paper preset's test group, 8 runs of 90-120 s (their own seed); the shipped
paper checkpoints; every default method. Each backend's results are checked equal to the first's
(metrics without runtime_s). Prints wall times and speedups; ``--json`` writes a list of rows
``{"backend", "workers", "recordings", "wall_s"}``. Ray's row includes starting its runtime.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import pandas as pd
import yaml

from wmigraph.demo import shipped_checkpoints
from wmigraph.execution import LocalProcesses, RayCluster, available_cores
from wmigraph.pipeline import EvaluationPipeline, default_methods
from wmigraph.presets import data_dir
from wmigraph.sim.simulator import simulate_preset

RECORDINGS = 8


def bench_preset(folder: Path) -> Path:
    raw = yaml.safe_load((data_dir() / "sim" / "paper.yaml").read_text())
    test = next(g for g in raw["groups"] if g["split"] == "test")
    raw.update(name="bench", seed=16, groups=[dict(test, count=RECORDINGS, duration_s=[90, 120])])
    path = folder / "bench.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the rows here")
    ap.add_argument("--methods", help="comma-separated methods (default: every default method)")
    ap.add_argument("--keep", type=Path, help="keep the simulated recordings and results here")
    args = ap.parse_args()
    methods = args.methods.split(",") if args.methods else default_methods(False)
    root = args.keep or Path(tempfile.mkdtemp(prefix="bench_scale-"))
    root.mkdir(parents=True, exist_ok=True)
    data = root / "recordings"
    if not data.is_dir():
        with LocalProcesses() as ex:
            simulate_preset(bench_preset(root), data, executor=ex, progress=False)
    rows, tables = [], {}
    cases = [
        ("local", 1, lambda: LocalProcesses(1)),
        ("local", 2, lambda: LocalProcesses(2)),
        ("ray", 2, lambda: RayCluster("local", 2)),
    ]
    for backend, workers, make in cases:
        t0 = time.perf_counter()
        with make() as ex:
            EvaluationPipeline(
                str(data),
                root / f"results-{backend}-{workers}",
                shipped_checkpoints(),
                methods,
                True,
                progress=False,
                executor=ex,
            ).run()
        wall = time.perf_counter() - t0
        rows.append({"backend": backend, "workers": workers, "recordings": RECORDINGS, "wall_s": round(wall, 2)})
        tables[(backend, workers)] = pd.read_csv(root / f"results-{backend}-{workers}" / "metrics.csv").drop(
            columns="runtime_s"
        )
        print(f"{backend:6s} x{workers}: {wall:7.1f} s", flush=True)
    first = tables[("local", 1)]
    same = all(t.equals(first) for t in tables.values())
    one, two, ray = (r["wall_s"] for r in rows)
    print(f"\n{RECORDINGS} recordings, {len(methods)} methods, {available_cores()} cores")
    print(f"2 local workers: {one / two:.2f}x faster than 1; Ray (2 CPUs) / local x2: {ray / two:.2f}")
    print(f"results identical on every backend: {same}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    if not same:
        raise SystemExit("results differ between backends")


if __name__ == "__main__":
    main()
