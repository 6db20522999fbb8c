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
