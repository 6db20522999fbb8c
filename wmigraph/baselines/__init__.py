"""The comparison methods. Each takes a recording (and models) and returns a reference-point
:class:`wmigraph.trajectory.Trajectory` at the ground-truth epochs, starting from the protocol's
initial state: the ground-truth position and yaw at the first epoch (the simulator's noise-free
truth where a recording has it). Nothing else of the ground truth is read."""

from dataclasses import dataclass

import numpy as np

from wmigraph.errors import DataError
from wmigraph.recording import Recording


@dataclass
class Protocol:
    """What a method is told: the epochs to report, the initial position and heading."""

    t_s: np.ndarray
    xy0_n_m: np.ndarray
    yaw0_rad: float

    @classmethod
    def from_recording(cls, rec: Recording) -> "Protocol":
        gt = rec.ground_truth
        if gt is None:
            raise DataError(rec.name, "gt.csv", "missing: evaluation needs ground truth")
        if gt.exact_xy_n_m is not None:  # simulator: start from the truth that metrics score against
            return cls(gt.t_s.copy(), gt.exact_xy_n_m[0].copy(), float(gt.exact_yaw_rad[0]))
        return cls(gt.t_s.copy(), gt.pos_n_m[0, :2].copy(), float(gt.yaw_rad[0]))


def pick_imu(rec: Recording, preferred: tuple[str, ...]):
    """The first of ``preferred`` IMUs the recording has."""
    for name in preferred:
        if name in rec.imus:
            return rec.imus[name]
    raise DataError(rec.name, "imus", f"needs one of {list(preferred)}, has {sorted(rec.imus)}")
