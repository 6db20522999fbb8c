"""The graphs as evaluation methods: ``graph_batch``, ``graph_isam2`` (each epoch's estimate as it
arrived), ``graph_isam2_final`` (iSAM2's smoothed estimate at the end) and the ablations, each
leaving one factor family out; the chassis-only graph's ``graph_chassis`` (LM),
``graph_chassis_isam2`` and ``graph_chassis_isam2_final``.

GNSS-aided (the fixes a recording carries, those outside any outage under the outage protocol):
``graph_gnss`` (two-chain, LM, smoothed), ``graph_gnss_isam2`` (online), ``graph_chassis_gnss`` /
``graph_chassis_gnss_isam2`` (chassis graph with D-Net), ``gnss_ins_chassis`` /
``gnss_ins_chassis_isam2`` (the chassis IMU and GNSS only: an ordinary GNSS/INS). The two-chain
GNSS graph leaves the network out: its heading-invariant steps are turned by the uncorrected gyro
heading, which GNSS corrects (and at the checkpoint's x100 inflation they carry nothing measurable)."""

from __future__ import annotations

import time

import numpy as np

from wmigraph.graph.builder import VEHICLE, GraphConfig, GraphInputs
from wmigraph.graph.chassis import ChassisGraphConfig, ChassisSmoother
from wmigraph.graph.gnss_factors import LEVER_X
from wmigraph.graph.smoother import (
    BatchSmoother,
    SmootherResult,
    marginal_covariances,
    run_incremental,
)
from wmigraph.inertial import R_b_s
from wmigraph.protocol import Protocol
from wmigraph.recording import Recording
from wmigraph.rest import gyro_bias_radps
from wmigraph.trajectory import Trajectory

#: The graphs' position covariance is sampled every this many epochs (5 s at 5 Hz) for the
#: consistency check (NEES in metrics.csv): a marginal per epoch would cost more than the solve.
NEES_EVERY = 25


#: Methods that read one memoised solve (an iSAM2 run's online and final estimates): run them in
#: one unit of work, or the solve is repeated.
SHARED_SOLVES = [("graph_isam2", "graph_isam2_final"), ("graph_chassis_isam2", "graph_chassis_isam2_final")]


def _once_per_recording(solve):
    """``solve(rec, proto, models)``, run once for the recording asked last: an iSAM2 run serves
    both its online and its final method."""
    memo: dict = {"rec": None}

    def get(rec, proto, models):
        # Held by reference, not by id(): a later recording may reuse a freed one's address.
        if memo["rec"] is not rec:
            memo["rec"], memo["value"] = rec, solve(rec, proto, models)
        return memo["value"]

    return get


def _trajectory(res: SmootherResult, runtime_s: float) -> Trajectory:
    return Trajectory(res.t_s, res.xy_n_m, res.yaw_rad, cov_xy_m2=res.cov_xy_m2, runtime_s=runtime_s)


def batch(rec: Recording, proto: Protocol, models: dict, cfg: GraphConfig | None = None) -> Trajectory:
    t0 = time.perf_counter()
    res = BatchSmoother(rec, proto, models, cfg, covariance=True, covariance_every=NEES_EVERY).solve()
    return _trajectory(res, time.perf_counter() - t0)


@_once_per_recording
def _isam2(rec, proto, models):
    t0 = time.perf_counter()
    sm = run_incremental(
        rec, proto, models, GraphConfig.for_recording(rec), covariance=True, covariance_every=NEES_EVERY
    )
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


def _gnss_config(rec: Recording, **overrides) -> GraphConfig:
    """graph_gnss's configuration. Without the wheel IMU chains: with them the smoother held the
    heading near the chassis gyro's (up to 18 deg off on a training run, its scale error) against
    the fixes; chosen on the outages preset's training runs, mean max error per outage 3.75 m with
    the chains, 1.52 m without (x1 / 60 s, the setting chosen since on six training runs;
    evaluation/gnss_settings.py).
    QR: Cholesky called the first epochs' wheel poses indeterminate (with the chains). Diagonal
    damping: the heading state's bias and scale trade off in a long, narrow valley that plain LM
    left 18 % above its minimum. The vehicle's GNSS-graph settings (``gnss_graph_config``) apply."""
    return GraphConfig.for_gnss_recording(
        rec, **{"gnss": True, "nn": False, "imu": False, "isam2_qr": True, "lm_diagonal_damping": True, **overrides}
    )


def _gnss_online_config(rec: Recording, **overrides) -> GraphConfig:
    """graph_gnss_isam2's: graph_gnss's, with a fix's unknown sigma from the fixes before it."""
    return _gnss_config(rec, **{"gnss_sigma_causal": True, **overrides})


#: The GNSS graph's vehicle vector: (quantity, unit, factor to that unit).
CALIBRATION = (
    ("radius_scale", "r_eff/r_nominal", 1.0),
    ("over_spin", "1/(rad/s)", 1.0),
    ("yaw_correction", "deg", np.rad2deg(1.0)),
    ("chassis_gyro_z_bias", "deg/s", np.rad2deg(1.0)),
    ("chassis_gyro_z_scale_error", "1", 1.0),
)


def _calibration_rows(inputs: GraphInputs, k: int, vec: np.ndarray, cov: np.ndarray | None) -> list[dict]:
    """The vehicle vector at epoch k as calibration rows; the chassis z bias is the rests' estimate
    (body z) plus the graph's residual."""
    imu = inputs.chassis
    rest_bz = float(np.interp(inputs.t[k], imu.t_s, (gyro_bias_radps(inputs.rec, imu) @ R_b_s(imu).T)[:, 2]))
    rows = []
    for i, (name, unit, f) in enumerate(CALIBRATION[: len(vec)]):
        value = vec[i] + (rest_bz if name == "chassis_gyro_z_bias" else 0.0)
        std = float(np.sqrt(cov[i, i])) * f if cov is not None else float("nan")
        rows.append({"t_s": float(inputs.t[k]), "quantity": name, "value": float(value) * f, "std": std, "unit": unit})
    return rows


def _lever_row(t_s: float, value: float, var: float) -> dict:
    """The antenna's estimated offset along the body x axis from its stated place, as a calibration row."""
    return {"t_s": float(t_s), "quantity": "antenna_x_offset", "value": value, "std": float(np.sqrt(var)), "unit": "m"}


def graph_gnss(rec: Recording, proto: Protocol, models: dict) -> Trajectory:
    """The two-chain graph with GNSS fixes and the heading state, LM (smoothed); its calibration at
    the last epoch with the marginal standard deviation."""
    t0 = time.perf_counter()
    sm = BatchSmoother(rec, proto, models, _gnss_config(rec), covariance=True, covariance_every=NEES_EVERY)
    res = sm.solve()
    K = sm.inputs.K
    cal = None
    if res.vehicle_series is not None:
        lever = sm.estimate.exists(LEVER_X)
        cov, *var = marginal_covariances(sm.graph, sm.estimate, [VEHICLE(K - 1)] + [LEVER_X] * lever)
        cal = _calibration_rows(sm.inputs, K - 1, res.vehicle_series[-1], cov)
        if lever:
            cal.append(_lever_row(sm.inputs.t[K - 1], float(sm.estimate.atVector(LEVER_X)[0]), float(var[0][0, 0])))
    traj = _trajectory(res, time.perf_counter() - t0)
    traj.calibration = cal
    return traj


@_once_per_recording
def _gnss_isam2(rec, proto, models):
    t0 = time.perf_counter()
    sm = run_incremental(rec, proto, models, _gnss_online_config(rec), covariance=True, covariance_every=NEES_EVERY)
    cal = []
    if sm.vehicle_running:  # the physics family is on
        last = [(sm.k, np.asarray(sm.isam.marginalCovariance(VEHICLE(sm.k))))]
        for k, cov in sorted(sm.vehicle_cov_running.items()) + last:
            cal += _calibration_rows(sm.inputs, k, sm.vehicle_running[k], cov)
            lever = sm.lever_running.get(k) or (sm.lever_x() if k == sm.k and sm.has_lever_x() else None)
            if lever is not None:
                cal.append(_lever_row(sm.inputs.t[k], *lever))
    return sm.running_result(), cal, time.perf_counter() - t0


def graph_gnss_isam2(rec, proto, models):
    """The two-chain GNSS graph's iSAM2 estimate of each epoch as it arrived (online), and its
    calibration as it stood every minute and at the end."""
    running, cal, runtime = _gnss_isam2(rec, proto, models)
    traj = _trajectory(running, runtime)
    traj.calibration = cal
    return traj


#: An ordinary GNSS/INS trusts its accelerometers (the D-Net graph weights them down x1000).
INS_CONFIG = {"dnet": False, "gnss": True, "acc_noise_inflate": 3.0, "gyro_noise_inflate": 3.0}


def graph_chassis_gnss(rec, proto, models):
    """The chassis graph (D-Net chords) with GNSS fixes, LM (smoothed)."""
    return ChassisSmoother(rec, proto, models, ChassisGraphConfig(gnss=True)).solve()


def graph_chassis_gnss_isam2(rec, proto, models):
    """... its iSAM2 estimate of each state as it arrived (online)."""
    return ChassisSmoother(rec, proto, models, ChassisGraphConfig(gnss=True)).solve_incremental()[0]


def gnss_ins_chassis(rec, proto, models):
    """The chassis IMU and GNSS only (no D-Net, no wheels): an ordinary GNSS/INS, LM."""
    return ChassisSmoother(rec, proto, models, ChassisGraphConfig(**INS_CONFIG)).solve()


def gnss_ins_chassis_isam2(rec, proto, models):
    """... online (iSAM2, each state as it arrived)."""
    return ChassisSmoother(rec, proto, models, ChassisGraphConfig(**INS_CONFIG)).solve_incremental()[0]


def graph_chassis(rec: Recording, proto: Protocol, models: dict) -> Trajectory:
    return ChassisSmoother(rec, proto, models).solve()


def graph_chassis_isam2(rec: Recording, proto: Protocol, models: dict) -> Trajectory:
    """The chassis graph's iSAM2 estimate of each state as it arrived (online)."""
    return _chassis_isam2(rec, proto, models)[0]


def graph_chassis_isam2_final(rec: Recording, proto: Protocol, models: dict) -> Trajectory:
    """The chassis graph's smoothed estimate after the last update (iSAM2's, polished by LM)."""
    return _chassis_isam2(rec, proto, models)[1]
