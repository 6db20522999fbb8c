"""Inertial building blocks shared by the baselines and the smoother's initialisation.

Frames as in :mod:`wmigraph.frames`: navigation ENU z-up, body FLU, wheel frame z out of the axle.
"""

from __future__ import annotations

import numpy as np

from wmigraph.frames import GRAVITY_N_MPS2, rodrigues, rot_x, rot_y, rot_z
from wmigraph.recording import ImuStream, Mounting


def R_b_s(imu: ImuStream) -> np.ndarray:
    """Nominal sensor-to-body rotation (for a wheel IMU: at spin angle 0)."""
    r, p, y = imu.mounting.rpy_body_sensor_rad
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def body_frame_stream(imu: ImuStream) -> ImuStream:
    """The stream with its samples rotated into the body frame (FLU), mounting point unchanged."""
    R = R_b_s(imu)
    m = imu.mounting
    return ImuStream(
        imu.name, imu.t_s, imu.acc_mps2 @ R.T, imu.gyr_radps @ R.T, Mounting(m.location, m.lever_arm_m), imu.rate_hz
    )


def same_clock(first: ImuStream, streams: list[ImuStream]) -> list[ImuStream]:
    """The ``streams`` sampled at exactly ``first``'s times (those that can be averaged sample by sample)."""
    return [s for s in streams if len(s) == len(first) and np.allclose(s.t_s, first.t_s, atol=1e-6)]


def mean_body_stream(streams: list[ImuStream]) -> ImuStream:
    """One chassis stream: the body-frame mean of ``streams`` (same clock), at their mean lever arm."""
    body = [body_frame_stream(s) for s in streams]
    levers = np.array([s.mounting.lever_arm_m for s in streams])
    return ImuStream(
        "chassis_mean",
        body[0].t_s,
        np.mean([s.acc_mps2 for s in body], axis=0),
        np.mean([s.gyr_radps for s in body], axis=0),
        Mounting("chassis", tuple(levers.mean(axis=0))),
        body[0].rate_hz,
    )


def spin_rate_radps(imu: ImuStream, bias_radps: np.ndarray | None = None) -> np.ndarray:
    """Rolling rate [rad/s], positive when the wheel rolls forward (either side)."""
    gyr = imu.gyr_radps if bias_radps is None else imu.gyr_radps - bias_radps
    return imu.mounting.side * (gyr @ np.asarray(imu.mounting.spin_axis_sensor, float))


def cumulative_trapezoid(t_s: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """Running integral of ``rate`` sampled at ``t_s`` (starting at 0)."""
    inc = 0.5 * (rate[1:] + rate[:-1]) * np.diff(t_s)[(...,) + (None,) * (rate.ndim - 1)]
    return np.concatenate([np.zeros((1,) + rate.shape[1:]), np.cumsum(inc, axis=0)])


def level_body_attitude(f_b_mps2: np.ndarray, yaw_rad: float) -> np.ndarray:
    """R_n_b from the mean body-frame specific force at rest (roll, pitch) and a given yaw."""
    fx, fy, fz = f_b_mps2
    roll = np.arctan2(fy, fz)
    pitch = np.arctan2(-fx, np.hypot(fy, fz))
    return rot_z(yaw_rad) @ rot_y(pitch) @ rot_x(roll)


def wheel_spin_angle0_rad(imu: ImuStream, f_s_rest_mps2: np.ndarray) -> float:
    """Spin angle at rest from gravity's direction in the wheel plane (body assumed level).

    At rest the wheel frame sees 'up' as R_w_b z_b rotated by -alpha about the axle.
    """
    return float(wheel_spin_angles_rad(imu, np.asarray(f_s_rest_mps2, float)[None])[0])


def wheel_spin_angles_rad(imu: ImuStream, f_s_mps2: np.ndarray) -> np.ndarray:
    """(M,) spin angles [rad] from M sensor-frame specific forces (M, 3): gravity's direction in
    the wheel plane, body assumed level (see :func:`wheel_spin_angle0_rad`)."""
    f_w = f_s_mps2 @ imu.mounting.R_w_s().T
    up_w0 = imu.mounting.R_b_w().T @ np.array([0.0, 0.0, 1.0])  # up in the wheel frame at alpha = 0
    # f_w = Rz(-alpha) up_w0 * g  ->  alpha = angle(up_w0) - angle(f_w) in the wheel plane.
    return np.arctan2(up_w0[1], up_w0[0]) - np.arctan2(f_w[:, 1], f_w[:, 0])


def initial_sensor_attitude(imu: ImuStream, yaw_rad: float, f_s: np.ndarray) -> np.ndarray:
    """R_n_s at the start: levelled from the sensor-frame specific force ``f_s`` [m/s^2] (at rest:
    :func:`wmigraph.rest.rest_specific_force_mps2`), heading from the evaluation protocol."""
    if imu.mounting.is_wheel:
        alpha0 = wheel_spin_angle0_rad(imu, f_s)
        return rot_z(yaw_rad) @ imu.mounting.R_b_w() @ rot_z(alpha0) @ imu.mounting.R_w_s()
    Rbs = R_b_s(imu)
    return level_body_attitude(Rbs @ f_s, yaw_rad) @ Rbs


def strapdown(t_s: np.ndarray, acc_mps2: np.ndarray, gyr_radps: np.ndarray, R0: np.ndarray, planar: bool = False):
    """Strapdown in the ENU frame; returns (positions (N,3), attitudes (N,3,3)).

    Attitude: exact exponential of the trapezoid-averaged rate (the notes measure 10x less error
    than feeding raw samples); velocity and position: trapezoid. ``planar``: the paper's 2D WMIN in
    the body-aligned frame, f_z = w_x = w_y = 0 (only yaw rotates, gravity ignored).
    """
    n = len(t_s)
    dt = np.diff(t_s)
    R = np.empty((n, 3, 3))
    R[0] = R0
    w_mid = 0.5 * (gyr_radps[1:] + gyr_radps[:-1])
    if planar:
        w_mid = w_mid * np.array([0.0, 0.0, 1.0])
    for k in range(n - 1):
        R[k + 1] = R[k] @ rodrigues(w_mid[k] * dt[k])
    f_n = np.einsum("nij,nj->ni", R, acc_mps2)
    if planar:
        f_n[:, 2] = 0.0
    else:
        f_n = f_n + GRAVITY_N_MPS2
    v = cumulative_trapezoid(t_s, f_n)
    p = cumulative_trapezoid(t_s, v)
    return p, R
