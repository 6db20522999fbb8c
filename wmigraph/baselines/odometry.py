"""Wheel odometry from wheel-mounted gyros: the simplest physical baseline.

Distance per epoch: the spin angle the axle gyros turned (bias from the detected rests removed) times the
nominal wheel radius, averaged over the wheel IMUs present (the vehicle centre's speed for a rigid
body). Heading: ``wheel_odometry`` integrates the chassis gyro's body-z rate (bias removed);
``wheel_odometry_diff`` takes differential wheel speeds over the nominal track (biased for a
skid-steer vehicle, whose wheels slip in turns).
"""

from __future__ import annotations

import numpy as np

from wmigraph.errors import DataError
from wmigraph.gaps import covered, mean_where_covered
from wmigraph.heading import chassis_yaw_at
from wmigraph.inertial import cumulative_trapezoid, spin_rate_radps
from wmigraph.protocol import Protocol
from wmigraph.recording import Recording
from wmigraph.rest import gyro_bias_radps
from wmigraph.trajectory import Trajectory, dead_reckon


def wheel_distance_at(rec: Recording, imu, t_s: np.ndarray, radius_m: float) -> np.ndarray:
    """Distance rolled by one wheel from its first sample up to each of ``t_s`` [m] (gyro bias from
    the recording's rests)."""
    angle = cumulative_trapezoid(imu.t_s, spin_rate_radps(imu, gyro_bias_radps(rec, imu)))
    return np.interp(t_s, imu.t_s, angle) * radius_m


def rolled_distance_m(rec: Recording, t_s: np.ndarray) -> np.ndarray:
    """Distance the vehicle centre rolled up to each of ``t_s`` [m]: per interval, the mean over the
    wheel IMUs that have data there (a wheel in a gap is left out), each at the nominal radius and
    moved to the centre by its lateral lever arm x the chassis heading change (rigid body; exact
    for any subset of wheels). Where no wheel has data, the streams are bridged linearly. A clear
    error when there are no wheel IMUs."""
    r = rec.geometry.wheel_radius_m
    wheels = list(_wheels(rec).values())
    try:
        dyaw = np.diff(chassis_yaw_at(rec, t_s, 0.0))
    except DataError:  # no chassis IMU: no lever-arm correction (cancels for a symmetric wheel set)
        dyaw = np.zeros(len(t_s) - 1)
    steps = np.array(
        [np.diff(wheel_distance_at(rec, imu, t_s, r)) + dyaw * imu.mounting.lever_arm_m[1] for imu in wheels]
    )
    has = np.array([covered(imu, t_s[:-1], t_s[1:]) for imu in wheels])
    return np.concatenate([[0.0], np.cumsum(mean_where_covered(steps, has))])


def _mid(x):
    return 0.5 * (x[1:] + x[:-1])


def _wheels(rec):
    wheels = rec.wheel_imus
    if not wheels:
        raise DataError(rec.name, "imus", "wheel odometry needs wheel IMUs")
    return wheels


def wheel_odometry(rec: Recording, proto: Protocol, models=None) -> Trajectory:
    dist = rolled_distance_m(rec, proto.t_s)
    yaw = chassis_yaw_at(rec, proto.t_s, proto.yaw0_rad)
    return Trajectory(proto.t_s, dead_reckon(proto.xy0_n_m, np.diff(dist), _mid(yaw)), yaw)


def wheel_odometry_diff(rec: Recording, proto: Protocol, models=None) -> Trajectory:
    r, track = rec.geometry.wheel_radius_m, rec.geometry.track_m
    wheels = _wheels(rec)
    left = [wheel_distance_at(rec, i, proto.t_s, r) for i in wheels.values() if i.mounting.side > 0]
    right = [wheel_distance_at(rec, i, proto.t_s, r) for i in wheels.values() if i.mounting.side < 0]
    if not left or not right:
        raise DataError(rec.name, "imus", "differential odometry needs left and right wheel IMUs")
    dl, dr = np.mean(left, axis=0), np.mean(right, axis=0)
    yaw = proto.yaw0_rad + (dr - dl) / track
    dist = 0.5 * (dl + dr)
    return Trajectory(proto.t_s, dead_reckon(proto.xy0_n_m, np.diff(dist), _mid(yaw)), yaw)
