"""The chassis-only graph's settings on the MoRPINet missions it trains on (never the test ones).

Each candidate is a set of ``ChassisGraphConfig`` fields (``default`` for the shipped ones); every
candidate runs ``graph_chassis`` on the 25 m pieces of every DOT of the given missions, each DOT its
own recording as the published tester scores them, and prints the mean PRMSE [m] (and per
mission) beside MoRPINet's on the same pieces. D-Net is in-sample on its training missions (k
validates it), so settings of its distances would be chosen optimistically: the heading and
accelerometer settings are what this is for. Pieces run in parallel processes; the numbers do not
depend on their number.

    python evaluation/chassis_setting.py --missions h,j,k,l,m,n,o,r default acc_noise_inflate=300 gyro_bias_sigma_radps=0.01
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / ".." / "shared" / "data" / "morpinet"
_PIECES: list | None = None  # each worker's own copy, loaded once


def _pieces(missions: str) -> list:
    from wmigraph.pipeline import EvaluationPipeline

    pipe = EvaluationPipeline(
        data=f"morpinet-dots:{DATA}@{missions}", out=Path("unused"), methods=["graph_chassis"], segment_m=25.0
    )
    return pipe._recordings()


def _parse(candidate: str) -> dict:
    """``default`` -> {}; ``field=value,field=value`` -> the fields, typed as the config's."""
    from wmigraph.graph.chassis import ChassisGraphConfig

    if candidate in ("default", "morpinet"):
        return {}
    out = {}
    for item in candidate.split(","):
        field, _, value = item.partition("=")
        if field not in ChassisGraphConfig.__dataclass_fields__:
            raise SystemExit(f"chassis_setting: {field!r} is not a ChassisGraphConfig field")
        default = getattr(ChassisGraphConfig, field)
        out[field] = value.lower() in ("1", "true", "yes") if isinstance(default, bool) else type(default)(value)
    return out


def _one(args) -> tuple[int, str, float]:
    global _PIECES
    missions, c, candidate, i = args
    if _PIECES is None:
        _PIECES = _pieces(missions)
    from wmigraph.baselines.morpinet import morpinet
    from wmigraph.graph.chassis import ChassisGraphConfig, ChassisSmoother
    from wmigraph.metrics import prmse_m
    from wmigraph.pipeline import load_models
    from wmigraph.protocol import Protocol

    rec = _PIECES[i]
    proto = Protocol.from_recording(rec)
    models = load_models(REPO / "data" / "checkpoints" / "morpinet", {"dnet"})
    if candidate == "morpinet":
        traj = morpinet(rec, proto, models)
    else:
        traj = ChassisSmoother(rec, proto, models, ChassisGraphConfig(**_parse(candidate))).solve()
    return c, rec.name, prmse_m(rec.ground_truth.score_xy_n_m, traj.xy_n_m)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", default="h,j,k,l,m,n,o,r", help="the missions whose pieces are scored")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("candidates", nargs="+", help="default, or field=value[,field=value]")
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    for c in args.candidates:
        _parse(c)  # a bad field fails before any work
    candidates = ["morpinet", *args.candidates]
    n = len(_pieces(args.missions))
    with ProcessPoolExecutor(args.jobs) as pool:
        work = [(args.missions, c, cand, i) for c, cand in enumerate(candidates) for i in range(n)]
        results = list(pool.map(_one, work, chunksize=8))
    missions = sorted({name.split("_")[1] for _, name, _ in results})
    print(f"missions {args.missions}: {n} pieces of 25 m (every DOT); PRMSE [m]")
    print("| candidate | mean | median | " + " | ".join(missions) + " |")
    print("|---|---|---|" + "---|" * len(missions))
    for c, cand in enumerate(candidates):
        rows = [(name, v) for k, name, v in results if k == c]
        vals = np.array([v for _, v in rows])
        per = [np.mean([v for name, v in rows if name.split("_")[1] == m]) for m in missions]
        label = "morpinet (for scale)" if cand == "morpinet" else f"graph_chassis {cand}"
        print(f"| {label} | {vals.mean():.3f} | {np.median(vals):.3f} | " + " | ".join(f"{p:.2f}" for p in per) + " |")


if __name__ == "__main__":
    main()
