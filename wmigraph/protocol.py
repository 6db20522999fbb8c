"""The evaluation protocol: what every method (comparison method or graph) is told of a recording
besides its sensors: the epochs to report, the initial position and heading. Below both the
baselines and the graph, which share it."""

from __future__ import annotations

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
