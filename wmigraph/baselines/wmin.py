"""WMIN: the model-based wheel-mounted INS of the WMINet paper (eqs. 1-8).

The wheel's phase angle is the integral of the spin-axis gyro (eq. 4); rotating the samples by it
(eqs. 5-8) gives body-aligned specific force and rate; a strapdown in the navigation frame follows,
levelled from the specific force at the start (a rest's mean when it starts at rest); gyro
biases from the recording's detected rests (:mod:`wmigraph.rest`). ``wmin_3d`` integrates the
full attitude of the spinning sensor; ``wmin_2d`` is the paper's planar variant (f_z = w_x = w_y = 0
in the de-spun body-aligned frame: only yaw, no gravity).
"""

from __future__ import annotations

import numpy as np

from wmigraph.frames import rot_z
from wmigraph.inertial import (
    cumulative_trapezoid,
    initial_sensor_attitude,
    spin_rate_radps,
    strapdown,
    wheel_spin_angle0_rad,
)
from wmigraph.protocol import Protocol
from wmigraph.recording import Recording, pick_imu
from wmigraph.rest import gyro_bias_radps, rest_specific_force_mps2
from wmigraph.trajectory import Trajectory, point_to_reference

WHEELS = ("front_left", "rear_left", "front_right", "rear_right")


def run_wmin(rec: Recording, proto: Protocol, planar: bool) -> Trajectory:
    imu = pick_imu(rec, WHEELS)
    bias = gyro_bias_radps(rec, imu)
    gyr = imu.gyr_radps - bias
    f0 = rest_specific_force_mps2(rec, imu, imu.t_s[0])
    R0 = initial_sensor_attitude(imu, proto.yaw0_rad, f0)
    m = imu.mounting
    if planar:
        # Eqs. 4-8: de-spin with the integrated phase angle into the body-aligned frame.
        # d(alpha)/dt is the rate about the outward axle: side * rolling rate.
        alpha0 = wheel_spin_angle0_rad(imu, f0)
        alpha = alpha0 + cumulative_trapezoid(imu.t_s, m.side * spin_rate_radps(imu, bias))
        R_b_s = np.einsum("ij,njk,kl->nil", m.R_b_w(), rot_z(alpha), m.R_w_s())
        f_b = np.einsum("nij,nj->ni", R_b_s, imu.acc_mps2)
        w_b = np.einsum("nij,nj->ni", R_b_s, gyr)
        # Level body frame at the protocol's heading; only yaw rotates (w_x = w_y = 0, f_z = 0).
        pos, R = strapdown(imu.t_s, f_b, w_b, rot_z(proto.yaw0_rad), planar=True)
        yaw_s = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    else:
        pos, R = strapdown(imu.t_s, imu.acc_mps2, gyr, R0)
        # Heading from the axle direction: body left = side * axle (outward).
        axle = np.einsum("nij,j->ni", R, np.asarray(m.spin_axis_sensor, float)) * m.side
        yaw_s = np.arctan2(-axle[:, 0], axle[:, 1])
        # The sensor sits off the hub by the radial offset: move back to the hub.
        pos = (
            pos
            - np.einsum("nij,j->ni", R, m.radial_offset_m * m.radial_direction_s())
            + (R0 @ (m.radial_offset_m * m.radial_direction_s()))
        )
    xy = np.column_stack([np.interp(proto.t_s, imu.t_s, pos[:, i]) for i in (0, 1)])
    yaw = np.interp(proto.t_s, imu.t_s, np.unwrap(yaw_s))
    hub0 = point_to_reference(proto.xy0_n_m[None], np.array([proto.yaw0_rad]), -np.asarray(m.lever_arm_m))[0]
    xy = xy + hub0
    return Trajectory(proto.t_s, point_to_reference(xy, yaw, m.lever_arm_m), yaw)


def wmin_2d(rec: Recording, proto: Protocol, models=None) -> Trajectory:
    return run_wmin(rec, proto, planar=True)


def wmin_3d(rec: Recording, proto: Protocol, models=None) -> Trajectory:
    return run_wmin(rec, proto, planar=False)
