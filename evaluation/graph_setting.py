"""Choose one setting of the two-chain graph on training recordings (never the test ones).

For each candidate value of a ``GraphConfig`` field this runs the batch graph on every ``train``
recording of the folders given and prints PRMSE [m] per recording and the mean, with the final
radius scale's range (and, on simulated recordings, its RMS error against the truth: reported, not
chosen on); the smallest mean is the choice. By default the graph without the network
(``graph_no_nn``: the network's own training runs would be in-sample for it); ``--method
graph_batch`` adds the shipped paper networks, ``graph_no_physics`` is the ablation without the
physics family (for how a setting moves it, not to choose one). Recordings run in parallel
processes (each single-threaded); the numbers do not depend on the number of workers.

    python evaluation/graph_setting.py --data /tmp/wide --field rho_sigma --candidates 0.003,0.006,0.012,0.024 --jobs 2
    python evaluation/graph_setting.py --data /tmp/varied --field level_sigma_rad --candidates 0,0.05,0.1,0.2
    python evaluation/graph_setting.py --data <paper cache> --field level_sigma_rad --candidates 0,0.1,1 --method graph_no_physics
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _one(args):
    path, field, value, method = args
    from wmigraph.datasets import load_recording
    from wmigraph.graph.builder import GraphConfig
    from wmigraph.graph.smoother import BatchSmoother
    from wmigraph.metrics import prmse_m
    from wmigraph.pipeline import load_models
    from wmigraph.protocol import Protocol

    rec = load_recording(path)
    nn = method != "graph_no_nn"
    models = load_models(REPO / "data" / "checkpoints" / "paper", {"wminet_hi"}) if nn else {}
    cfg = GraphConfig.for_recording(rec, nn=nn, **{field: value})
    if method == "graph_no_physics":
        cfg = cfg.without("physics")
    res = BatchSmoother(rec, Protocol.from_recording(rec), models, cfg, covariance=False).solve()
    scale = float("nan") if res.vehicle is None else float(res.vehicle[0])  # no vehicle vector without physics
    truth = float("nan")
    if "simulation" in rec.meta:  # reported, never chosen on: what the tyres really were
        from wmigraph.sim.truth import radius_scale

        truth = radius_scale(rec)
    return path, value, prmse_m(rec.ground_truth.score_xy_n_m, res.xy_n_m), scale, truth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", required=True, action="append", help="folder of recordings (its 'train' ones); repeatable"
    )
    ap.add_argument("--field", default="rho_sigma", help="a GraphConfig field (default: the radius-scale prior)")
    ap.add_argument("--candidates", default="0.003,0.006,0.012,0.024", help="comma-separated values of the field")
    ap.add_argument("--method", choices=("graph_no_nn", "graph_batch", "graph_no_physics"), default="graph_no_nn")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from wmigraph.graph.builder import GraphConfig
    from wmigraph.recording_io import split_recordings

    if args.field not in GraphConfig.__dataclass_fields__:
        raise SystemExit(f"graph_setting: --field {args.field!r} is not a GraphConfig field")
    paths = split_recordings(args.data, "train")
    if not paths:
        raise SystemExit(f"graph_setting: no 'train' recordings in {', '.join(args.data)}")
    cands = [float(c) for c in args.candidates.split(",")]
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(_one, [(p, args.field, c, args.method) for c in cands for p in paths]))
    print(f"training recordings ({len(paths)}): {', '.join(os.path.basename(p) for p in paths)}; {args.method}")
    print(
        f"| {args.field} | PRMSE [m] per recording | mean PRMSE [m] | final radius scale, range "
        "| its error against the simulator's truth, RMS |"
    )
    print("|---|---|---|---|---|")
    means = {}
    for c in cands:
        rows = [r for r in results if r[1] == c]
        means[c] = float(np.mean([r[2] for r in rows]))
        scales = [r[3] for r in rows]
        err = np.sqrt(np.mean([(r[3] - r[4]) ** 2 for r in rows]))
        print(
            f"| {c:g} | {' / '.join(f'{r[2]:.3f}' for r in rows)} | {means[c]:.4f} | {min(scales):.4f}-{max(scales):.4f} "
            f"| {100 * err:.2f} % |"
        )
    print(f"chosen: {args.field} {min(cands, key=means.get):g}")


if __name__ == "__main__":
    main()
