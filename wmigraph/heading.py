"""The chassis gyro's heading: what wheel odometry, the networks' nav-frame methods and the graph's
direction reference all integrate (biases from the detected rests). Below the baselines and the
graph, which share it."""

from __future__ import annotations

import numpy as np

from wmigraph.inertial import R_b_s, cumulative_trapezoid
from wmigraph.recording import Recording, pick_imu
from wmigraph.rest import gyro_bias_radps


def chassis_imu(rec: Recording):
    """The chassis IMU (``chassis``, else the first ``chassis_*``); a clear error when there is none."""
    return pick_imu(rec, ("chassis",) + tuple(n for n in rec.imus if n.startswith("chassis")))


def chassis_yaw_at(rec: Recording, t_s: np.ndarray, yaw0_rad: float, causal: bool = False) -> np.ndarray:
    """Heading at ``t_s`` from the chassis gyro's body-frame z rate, starting at ``yaw0_rad``
    (``causal``: the biases an online run knows, :func:`wmigraph.rest.gyro_bias_radps`)."""
    imu = chassis_imu(rec)
    rate_b = (imu.gyr_radps - gyro_bias_radps(rec, imu, causal)) @ R_b_s(imu).T
    yaw = cumulative_trapezoid(imu.t_s, rate_b[:, 2])
    return yaw0_rad + np.interp(t_s, imu.t_s, yaw) - np.interp(t_s[0], imu.t_s, yaw)


def ahead_of_turn_point_m(rec: Recording, min_speed_mps: float) -> tuple[float, float]:
    """(k, its variance [m^2]): how far the reference point sits ahead of the point the vehicle
    turns about (the one that does not slide sideways: a front-steered car's rear axle), from the
    recording's ground truth. A rigid body turning about that point moves a point k ahead of it at
    atan(k yaw_rate / v) from its heading, so the reference track's direction minus the chassis
    gyro heading is regressed on yaw_rate / v, with an offset and a drift for the heading's own
    error, where the reference moves faster than ``min_speed_mps`` (its direction is noise below).
    Reads the ground truth: a calibration on training recordings only."""
    gt = rec.ground_truth
    t, p = gt.t_s, gt.pos_n_m[:, :2]
    yaw = np.unwrap(chassis_yaw_at(rec, t, float(gt.yaw_rad[0])))
    vel = np.gradient(p, t, axis=0)
    speed = np.linalg.norm(vel, axis=1)
    sel = speed > min_speed_mps
    if sel.sum() < 10:
        return 0.0, np.inf
    off = np.angle(np.exp(1j * (np.arctan2(vel[:, 1], vel[:, 0]) - yaw)))
    A = np.column_stack([np.ones(sel.sum()), t[sel] - t[0], np.gradient(yaw, t)[sel] / speed[sel]])
    coef, *_ = np.linalg.lstsq(A, off[sel], rcond=None)
    resid = off[sel] - A @ coef
    cov = np.linalg.inv(A.T @ A) * float(resid @ resid) / max(len(resid) - 3, 1)
    return float(coef[2]), float(cov[2, 2])


def fit_ahead_of_turn_point_m(recs: list[Recording], min_speed_mps: float) -> float:
    """:func:`ahead_of_turn_point_m` pooled over recordings (:func:`pool_ahead_of_turn_point_m`)."""
    return pool_ahead_of_turn_point_m([ahead_of_turn_point_m(r, min_speed_mps) for r in recs])


def pool_ahead_of_turn_point_m(fits: list[tuple[float, float]]) -> float:
    """Recordings' (k, variance) fits pooled by inverse variance (a recording with a noisy reference
    counts little); NaN where none moved fast enough."""
    w = np.array([1.0 / v if np.isfinite(v) and v > 0 else 0.0 for _, v in fits])
    if w.sum() == 0:
        return float("nan")
    return float(np.sum(w * np.array([k for k, _ in fits])) / w.sum())
