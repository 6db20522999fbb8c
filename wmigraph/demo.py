"""``wmigraph demo``: the main job on the built-in simulator.

Simulates the paper preset (cached in the user cache), evaluates every comparison method on its
test recordings with the shipped checkpoints (``data/checkpoints/paper``), prints the summary table
and the path of the report. ``--preset robust`` does the same on the robust preset's test runs
(long idling rests with creep, stops, warm-up drift, packet gaps), beside it.
"""

from __future__ import annotations

import time
from pathlib import Path

from wmigraph.cache import cached_simulation
from wmigraph.errors import PartialRun, WmigraphError
from wmigraph.execution import make_executor
from wmigraph.pipeline import EvaluationPipeline, default_methods
from wmigraph.presets import data_dir
from wmigraph.report import summary_number

PRESET = "paper"
#: Presets the demo can run: the paper's, and real logs' phenomena (``robust``: never tuned on), both
#: with the checkpoints trained on the paper preset's training runs.
DEMO_PRESETS = ("paper", "robust")


def shipped_checkpoints() -> Path:
    folder = data_dir() / "checkpoints" / PRESET
    if not folder.is_dir():
        raise WmigraphError(f"{folder}: shipped checkpoints missing; rebuild them with training/train_defaults.sh")
    return folder


def run_demo(
    out: str | Path, overwrite: bool = True, preset: str = PRESET, workers: int | None = None, ray: str | None = None
) -> Path:
    """Simulate (once, cached) and evaluate, both on one executor (``workers`` local processes,
    default one per core; ``ray``: a Ray cluster; :func:`wmigraph.execution.make_executor`)."""
    if preset not in DEMO_PRESETS:
        raise WmigraphError(f"demo preset {preset!r}: one of {', '.join(DEMO_PRESETS)}")
    t0 = time.perf_counter()
    with make_executor(workers, ray) as executor:
        data = cached_simulation(preset, executor=executor)
        pipeline = EvaluationPipeline(
            str(data), Path(out), shipped_checkpoints(), default_methods(False), overwrite, executor=executor
        )
        table = pipeline.run()
    summary = table.pivot_table(index="method", columns="recording", values="prmse_m", sort=False)
    summary["mean PRMSE [m]"] = summary.mean(axis=1)
    summary["mean TDE [%]"] = table.groupby("method", sort=False).tde_pct.mean()
    print(summary.to_string(float_format=summary_number))
    print(f"data: {data}")
    print(f"report: {Path(out) / 'report.md'}  ({time.perf_counter() - t0:.0f} s)")
    if pipeline.failed or pipeline.refused:
        raise PartialRun(len(pipeline.refused), len(pipeline.failed), Path(out) / "report.md")
    return Path(out)
