"""What a simulated recording's truth (``meta["simulation"]["truth"]``) says of the quantities the
graphs calibrate. For checks and evaluation scripts only: no method may read it."""

from __future__ import annotations

import numpy as np

from wmigraph.recording import WHEEL_NAMES, Recording


def spin_gyro_factor(rec: Recording, wheel: str) -> float:
    """Measured / true spin rate of ``wheel``'s gyro about the axle the recording declares: the
    gyro's scale and misalignment (its error matrix) seen through the mounting's tilt error."""
    truth = rec.meta["simulation"]["truth"]["imus"][wheel]
    mounting = rec.imus[wheel].mounting
    R_w_s = np.asarray(truth["mounting_tilt_matrix"]) @ mounting.R_w_s()  # as the simulator mounts it
    axle_s = R_w_s.T @ np.array([0.0, 0.0, 1.0])  # the true axle in the sensor frame
    measured = np.asarray(truth["gyro_error_matrix"]) @ axle_s
    return float(np.asarray(mounting.spin_axis_sensor, float) @ measured)


def radius_scale(rec: Recording, through_gyro: bool = True) -> float:
    """The four wheels' mean effective radius over nominal. ``through_gyro``: as the graph's radius
    scale sees it, the distance per radian the wheel gyro reports (r_eff / the gyro's spin factor):
    with the spin measured by that gyro alone, its scale error and the tyre's are one number."""
    truth = rec.meta["simulation"]["truth"]["imus"]
    wheels = [w for w in WHEEL_NAMES if w in truth and w in rec.imus]
    r = np.array([truth[w]["effective_radius_m"] for w in wheels]) / rec.geometry.wheel_radius_m
    if through_gyro:
        r = r / np.array([spin_gyro_factor(rec, w) for w in wheels])
    return float(np.mean(r))


def over_spin_per_radps(rec: Recording) -> float:
    """The run's skid-steer over-spin coefficient [1 per rad/s of smoothed |yaw rate|]."""
    return float(rec.meta["simulation"]["truth"]["turn_slip_per_radps"])
