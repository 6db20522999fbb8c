"""How far the windowed smoother's track is from the whole graph's optimum (issue #16).

    python evaluation/window_accuracy.py --rec REC.pkl [--variant window_overlap_s=120] [--variant ...]
    python evaluation/window_accuracy.py --minutes 20            # simulate as bench_graph.py does

Runs on one recording (a pickled ``Recording``, as ``bench_graph.py`` hands its parts, or simulated
with bench_graph's recipe): the windowed smoother with the shipped settings and with each variant
(``GraphConfig`` fields, e.g. ``lm_relative_error_tol=1e-6``), the whole batch in one solve (its
memory whatever it is: 3.4 GB at 120 minutes), and the whole graph's optimum, Levenberg-Marquardt
continued from the shipped windowed estimate until an iteration gains less than one unit of cost
(9 and 13 iterations at 120 minutes from two windowed estimates; continuing the whole batch's own
run instead crept).
Prints, for each, its time, its cost in the whole graph and the reference point's largest, mean and
95th-percentile distance from the optimum. A comparison at the shipped tolerance alone measures the
two solvers' stopping points as much as the windows. "The optimum" is the one LM finds from the
windowed estimate: before the hubs' level tie (``GraphConfig.level_sigma_rad``) the whole batch,
continued, found a lower one on a 60-minute run, the hubs' height difference mirrored
(evaluation/logs/scale.md, "The hubs' level tie").
"""

from __future__ import annotations

import argparse
import importlib.util
import pickle
import time
from pathlib import Path

import gtsam
import numpy as np

from wmigraph.errors import WmigraphError
from wmigraph.graph.builder import GraphConfig, GraphInputs
from wmigraph.graph.smoother import BatchSmoother
from wmigraph.graph.windowed import WindowedSmoother
from wmigraph.pipeline import load_models
from wmigraph.protocol import Protocol

REPO = Path(__file__).resolve().parents[1]


class _Keeping(WindowedSmoother):
    """The windowed smoother, keeping every window's final estimate (all variables) in ``self.values``."""

    def _record(self, graph, est, s, keep):
        if not hasattr(self, "values"):
            self.values = gtsam.Values()
        self.values.insert_or_assign(est)
        super()._record(graph, est, s, keep)


def _recording(args):
    if args.rec is not None:
        return pickle.loads(args.rec.read_bytes())
    spec = importlib.util.spec_from_file_location("bench_graph", REPO / "evaluation" / "bench_graph.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench._recording(args.minutes)


def _variant(text: str) -> dict:
    try:
        return GraphConfig.override(text)
    except WmigraphError as exc:
        raise SystemExit(f"window_accuracy: --variant {exc}") from None


def _distance(xy, ref) -> str:
    d = np.linalg.norm(xy - ref, axis=1) * 100
    return f"max {d.max():6.2f} cm (epoch {int(d.argmax())}), mean {d.mean():5.2f}, p95 {np.percentile(d, 95):5.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--rec", type=Path, help="a pickled Recording (bench_graph.py's rec.pkl)")
    src.add_argument("--minutes", type=float, help="simulate a recording of this length as bench_graph.py does")
    ap.add_argument("--variant", action="append", default=[], help="FIELD=VALUE: a windowed run with that setting")
    args = ap.parse_args()
    variants = [_variant(v) for v in args.variant]
    rec = _recording(args)
    proto = Protocol.from_recording(rec)
    models = load_models(REPO / "data" / "checkpoints" / "paper", {"wminet_hi"})
    runs = {}
    for overrides in [{}] + variants:
        cfg = GraphConfig.for_recording(rec, batch_max_s=0.0, **overrides)
        t0 = time.perf_counter()
        sm = _Keeping(GraphInputs(rec, proto, models, cfg), cfg.window_s, cfg.window_overlap_s, covariance=False)
        res = sm.solve()
        name = "windowed" + "".join(f", {k}={v}" for k, v in overrides.items())
        runs[name] = (res.xy_n_m, sm.values, time.perf_counter() - t0)
        print(f"{name}: {runs[name][2]:.1f} s, {res.stats['windows']} windows", flush=True)
    whole = BatchSmoother(rec, proto, models, GraphConfig.for_recording(rec, batch_max_s=np.inf), covariance=False)
    t0 = time.perf_counter()
    res = whole.solve()
    runs["whole batch"] = (res.xy_n_m, whole.estimate, time.perf_counter() - t0)
    print(f"whole batch: {runs['whole batch'][2]:.1f} s, {res.stats['iterations']} LM iterations", flush=True)
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(0.0)
    params.setAbsoluteErrorTol(1.0)
    params.setMaxIterations(50)
    t0 = time.perf_counter()
    opt = gtsam.LevenbergMarquardtOptimizer(whole.graph, runs["windowed"][1], params)
    optimum = opt.optimize()
    ref = whole._result(optimum, {}, rec.name).xy_n_m
    print(f"optimum: {time.perf_counter() - t0:.1f} s, {opt.iterations()} LM iterations from the windowed estimate")
    print(f"\n{'run':<44} {'cost':>12}  from the optimum")
    print(f"{'optimum':<44} {whole.graph.error(optimum):>12.1f}")
    for name, (xy, values, _) in runs.items():
        print(f"{name:<44} {whole.graph.error(values):>12.1f}  {_distance(xy, ref)}")


if __name__ == "__main__":
    main()
