"""The graphs as evaluation methods: ``graph_batch``, ``graph_isam2`` (each epoch's estimate as it
arrived), ``graph_isam2_final`` (iSAM2's smoothed estimate at the end) and the ablations, each
leaving one factor family out; the chassis-only graph's ``graph_chassis`` (LM),
``graph_chassis_isam2`` and ``graph_chassis_isam2_final``."""

from __future__ import annotations

import time

from wmigraph.baselines import Protocol
from wmigraph.graph.builder import GraphConfig
from wmigraph.graph.chassis import ChassisSmoother
from wmigraph.graph.smoother import BatchSmoother, SmootherResult, run_incremental
from wmigraph.recording import Recording
from wmigraph.trajectory import Trajectory


def _once_per_recording(solve):
    """``solve(rec, proto, models)``, run once for the recording asked last: an iSAM2 run serves
    both its online and its final method."""
    memo: dict = {}

    def get(rec, proto, models):
        key = (id(rec), rec.name)
        if key not in memo:
            memo.clear()
            memo[key] = solve(rec, proto, models)
        return memo[key]

    return get


def _trajectory(res: SmootherResult, runtime_s: float) -> Trajectory:
    return Trajectory(res.t_s, res.xy_n_m, res.yaw_rad, cov_xy_m2=res.cov_xy_m2, runtime_s=runtime_s)


def batch(rec: Recording, proto: Protocol, models: dict, cfg: GraphConfig | None = None) -> Trajectory:
    t0 = time.perf_counter()
    res = BatchSmoother(rec, proto, models, cfg, covariance=False).solve()
    return _trajectory(res, time.perf_counter() - t0)


@_once_per_recording
def _isam2(rec, proto, models):
    t0 = time.perf_counter()
    sm = run_incremental(rec, proto, models, GraphConfig.for_recording(rec))
    return sm.running_result(), sm.final(), time.perf_counter() - t0


@_once_per_recording
def _chassis_isam2(rec, proto, models):
    return ChassisSmoother(rec, proto, models).solve_incremental()


def graph_batch(rec, proto, models):
    return batch(rec, proto, models)


def graph_isam2(rec, proto, models):
    running, _, runtime = _isam2(rec, proto, models)
    return _trajectory(running, runtime)


def graph_isam2_final(rec, proto, models):
    _, final, runtime = _isam2(rec, proto, models)
    return _trajectory(final, runtime)


def _ablation(family: str):
    def method(rec, proto, models):
        return batch(rec, proto, models, GraphConfig.for_recording(rec).without(family))

    method.__name__ = f"graph_no_{family}"
    method.__doc__ = f"graph_batch without the {family} factors."
    return method


graph_no_wc = _ablation("wc")
graph_no_imu = _ablation("imu")
graph_no_nn = _ablation("nn")
graph_no_physics = _ablation("physics")
graph_no_heading = _ablation("heading")


def graph_no_gate(rec, proto, models):
    """graph_batch with every network step, none gated against the rolling prediction."""
    return batch(rec, proto, models, GraphConfig.for_recording(rec, nn_gate_chi2=0.0))


def graph_chassis(rec: Recording, proto: Protocol, models: dict) -> Trajectory:
    return ChassisSmoother(rec, proto, models).solve()


def graph_chassis_isam2(rec: Recording, proto: Protocol, models: dict) -> Trajectory:
    """The chassis graph's iSAM2 estimate of each state as it arrived (online)."""
    return _chassis_isam2(rec, proto, models)[0]


def graph_chassis_isam2_final(rec: Recording, proto: Protocol, models: dict) -> Trajectory:
    """The chassis graph's smoothed estimate after the last update (iSAM2's, polished by LM)."""
    return _chassis_isam2(rec, proto, models)[1]
