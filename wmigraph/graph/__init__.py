"""The factor-graph smoother (GTSAM): two wheel-IMU chains, learned displacements, wheelbase and
physical wheel constraints, IMU preintegration. Navigation frame ENU z-up (``MakeSharedU``)."""

from wmigraph.graph.builder import EpochInputs, GraphConfig, GraphInputs
from wmigraph.graph.smoother import BatchSmoother, GraphSolveError, IncrementalSmoother, SmootherResult, run_incremental
from wmigraph.graph.streaming import StreamingSmoother

__all__ = [
    "BatchSmoother",
    "EpochInputs",
    "GraphConfig",
    "GraphInputs",
    "GraphSolveError",
    "IncrementalSmoother",
    "SmootherResult",
    "StreamingSmoother",
    "run_incremental",
]
