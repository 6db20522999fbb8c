"""End-to-end network trajectories: WMINet and WMINet+WC (paper eq. 17: sum the predicted nav-frame
displacements), and the heading-invariant WMINet integrated with the chassis-gyro heading. The
per-interval predictions come from :mod:`wmigraph.predictions`.
"""

from __future__ import annotations

import numpy as np

from wmigraph.errors import WmigraphError
from wmigraph.heading import chassis_yaw_at
from wmigraph.predictions import step_predictions
from wmigraph.protocol import Protocol
from wmigraph.recording import Recording
from wmigraph.trajectory import (
    Trajectory,
    heading_of_travel,
    pair_to_reference,
    point_to_reference,
)


def _model(models: dict, kind: str):
    if kind not in models:
        raise WmigraphError(f"method needs a {kind} checkpoint in the models folder")
    return models[kind]


def _track(xy0, disp):
    return np.vstack([xy0, xy0 + np.cumsum(disp, axis=0)])


def _hub0(proto, lever):
    return point_to_reference(proto.xy0_n_m[None], np.array([proto.yaw0_rad]), -np.asarray(lever))[0]


def wminet(rec: Recording, proto: Protocol, models: dict) -> Trajectory:
    model, ckpt = _model(models, "wminet")
    imu = rec.imu(ckpt["train_config"]["imus"][0])
    disp, _ = step_predictions(rec, imu.name, model, ckpt, len(proto.t_s))
    hub = _track(_hub0(proto, imu.mounting.lever_arm_m), disp)
    yaw = heading_of_travel(hub, proto.yaw0_rad)
    return Trajectory(proto.t_s, point_to_reference(hub, yaw, imu.mounting.lever_arm_m), yaw)


def wminet_wc(rec: Recording, proto: Protocol, models: dict) -> Trajectory:
    model, ckpt = _model(models, "wminet_wc")
    names = ckpt["train_config"]["imus"]
    levers = [rec.imu(n).mounting.lever_arm_m for n in names]
    tracks = [
        _track(_hub0(proto, lv), step_predictions(rec, n, model, ckpt, len(proto.t_s))[0])
        for n, lv in zip(names, levers)
    ]
    xy, yaw = pair_to_reference(tracks[0], tracks[1], levers[0], levers[1])
    return Trajectory(proto.t_s, xy, yaw)


def wminet_hi(rec: Recording, proto: Protocol, models: dict) -> Trajectory:
    """Wheel-frame displacements of the trained wheels, averaged (inverse-variance), rotated by the
    chassis-gyro heading at the start of each interval, summed."""
    model, ckpt = _model(models, "wminet_hi")
    names = ckpt["train_config"]["imus"]
    preds = [step_predictions(rec, n, model, ckpt, len(proto.t_s)) for n in names]
    lever = np.mean([rec.imu(n).mounting.lever_arm_m for n in names], axis=0)
    w = np.stack([1.0 / np.nan_to_num(v, nan=1.0) for _, v in preds])  # NaN: no window covers the step
    disp_w = np.sum(w * np.stack([d for d, _ in preds]), axis=0) / np.sum(w, axis=0)
    yaw = chassis_yaw_at(rec, proto.t_s, proto.yaw0_rad)
    c, s = np.cos(yaw[:-1]), np.sin(yaw[:-1])
    disp_n = np.column_stack([c * disp_w[:, 0] - s * disp_w[:, 1], s * disp_w[:, 0] + c * disp_w[:, 1]])
    # The averaged wheels track the midpoint of their hubs; move it to the reference point.
    mid = _track(_hub0(proto, lever), disp_n)
    return Trajectory(proto.t_s, point_to_reference(mid, yaw, lever), yaw)
