"""Cold ``wmigraph demo`` of this checkout against an earlier one, side by side in one run (issue #16).

    git worktree add /tmp/wmigraph-before <commit>
    python evaluation/bench_demo.py --before /tmp/wmigraph-before [--json FILE]

Each demo runs in its own process with an empty cache (``WMIGRAPH_CACHE`` a fresh folder, so both
simulate the paper preset), the earlier checkout first, with this interpreter (its code put first
on ``PYTHONPATH``). Prints both wall times and their ratio, and checks the two summary tables
agree (every method's mean PRMSE within 1e-9 relative).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

HERE = Path(__file__).resolve().parents[1]


def cold_demo(checkout: Path, out: Path) -> float:
    env = dict(os.environ, WMIGRAPH_CACHE=tempfile.mkdtemp(prefix="cache-"), PYTHONPATH=str(checkout))
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "wmigraph.cli", "demo", "--out", str(out)],
        cwd=checkout,
        env=env,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{checkout}: demo exited {proc.returncode}: {proc.stderr.strip().splitlines()[-1:]}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, required=True, help="a checkout (git worktree) of the earlier code")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench_demo-"))
    rows = []
    for label, checkout in (("before", args.before.resolve()), ("now", HERE)):
        wall = cold_demo(checkout, root / label)
        rows.append({"code": label, "checkout": str(checkout), "wall_s": round(wall, 1)})
        print(f"{label:6s} {wall:6.1f} s  ({checkout})", flush=True)
    a, b = (pd.read_csv(root / label / "metrics.csv").groupby("method").prmse_m.mean() for label in ("before", "now"))
    same = bool(((a - b).abs() <= 1e-9 * a.abs().clip(lower=1e-12)).all()) and list(a.index) == list(b.index)
    print(f"now / before: {rows[1]['wall_s'] / rows[0]['wall_s']:.2f}; same mean PRMSE per method: {same}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
