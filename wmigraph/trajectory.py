"""Estimated trajectories (reference point, ENU, at ground-truth epochs) and their TUM files."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from evo.tools import file_interface

from wmigraph.atomic import atomic_file
from wmigraph.metrics import to_evo


@dataclass
class Trajectory:
    """t_s: (M,) epochs [s]; xy_n_m: (M, 2) reference-point position [m]; yaw_rad: (M,) heading.
    cov_xy_m2: (M, 2, 2) position covariance where the method has one. runtime_s: the method's own
    time where it differs from the call's (a shared run). calibration: what the method estimated
    of the vehicle and its sensors, rows of {t_s, quantity, value, std, unit} (GNSS-aided graphs)."""

    t_s: np.ndarray
    xy_n_m: np.ndarray
    yaw_rad: np.ndarray
    cov_xy_m2: np.ndarray | None = None
    runtime_s: float | None = None
    calibration: list[dict] | None = None


def point_to_reference(xy_n_m: np.ndarray, yaw_rad: np.ndarray, lever_b_m) -> np.ndarray:
    """Reference point from the track of a body point at ``lever_b_m`` and the heading."""
    lx, ly = lever_b_m[0], lever_b_m[1]
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return xy_n_m - np.column_stack([c * lx - s * ly, s * lx + c * ly])


def pair_to_reference(front_xy_n_m, rear_xy_n_m, lever_front_b_m, lever_rear_b_m):
    """Reference point (M, 2) and heading (M,) from a front and a rear hub track on the same side."""
    d = front_xy_n_m - rear_xy_n_m
    yaw = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    ref_f = point_to_reference(front_xy_n_m, yaw, lever_front_b_m)
    ref_r = point_to_reference(rear_xy_n_m, yaw, lever_rear_b_m)
    return 0.5 * (ref_f + ref_r), yaw


def heading_of_travel(xy_n_m: np.ndarray, yaw0_rad: float, min_step_m: float = 0.01) -> np.ndarray:
    """Heading of a track's motion (direction of each step), held where it barely moves."""
    d = np.diff(xy_n_m, axis=0)
    yaw = np.empty(len(xy_n_m))
    yaw[0] = yaw0_rad
    for k, step in enumerate(d, start=1):
        yaw[k] = np.arctan2(step[1], step[0]) if np.hypot(*step) > min_step_m else yaw[k - 1]
    return np.unwrap(yaw)


def heading_from_track(t_s: np.ndarray, xy_n_m: np.ndarray, min_speed_mps: float, span: int = 5):
    """Heading of a ground-truth track [rad]: direction of the centred chord over +-``span`` epochs,
    held through stops (and back-filled before the first motion). Returns (yaw, moving mask)."""
    n = len(t_s)
    i0, i1 = np.clip(np.arange(n) - span, 0, n - 1), np.clip(np.arange(n) + span, 0, n - 1)
    d = xy_n_m[i1] - xy_n_m[i0]
    speed = np.linalg.norm(d, axis=1) / np.maximum(t_s[i1] - t_s[i0], 1e-9)
    moving = speed > min_speed_mps
    if not moving.any():
        return np.zeros(n), moving
    yaw = np.arctan2(d[:, 1], d[:, 0])
    idx = np.where(moving, np.arange(n), 0)
    np.maximum.accumulate(idx, out=idx)
    idx[: np.argmax(moving)] = np.argmax(moving)
    return np.unwrap(yaw[idx]), moving


def dead_reckon(start_xy: np.ndarray, distance_m: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """MoRPINet's update (paper eq. 9): x += d cos(psi), y += d sin(psi), per step."""
    steps = np.column_stack([distance_m * np.cos(yaw_rad), distance_m * np.sin(yaw_rad)])
    return np.vstack([start_xy, start_xy + np.cumsum(steps, axis=0)])


def write_tum(path: str | Path, traj: Trajectory) -> None:
    """TUM file (timestamp x y z qx qy qz qw) that ``evo_ape tum`` reads; written atomically."""
    with atomic_file(path) as fh:
        file_interface.write_tum_trajectory_file(fh, to_evo(traj.t_s, traj.xy_n_m, traj.yaw_rad))
