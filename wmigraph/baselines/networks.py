"""End-to-end network trajectories: WMINet and WMINet+WC (paper eq. 17: sum the predicted nav-frame
displacements), and the heading-invariant WMINet integrated with the chassis-gyro heading.

Test windows do not overlap (stride = window, as the paper's 5 Hz position update from 1 s
windows); the first window starts at the first epoch whose window fits in the data.
"""

from __future__ import annotations

import numpy as np
import torch

from wmigraph.baselines import Protocol
from wmigraph.baselines.odometry import chassis_yaw_at
from wmigraph.errors import DataError, WmigraphError
from wmigraph.recording import Recording
from wmigraph.rest import rests_of
from wmigraph.trajectory import Trajectory, heading_of_travel, pair_to_reference, point_to_reference
from wmigraph.windows import make_windows


def _model(models: dict, kind: str):
    if kind not in models:
        raise WmigraphError(f"method needs a {kind} checkpoint in the models folder")
    return models[kind]


#: Predicted per-step variances are kept within these [m^2]: a net that says 0 (or NaN, or inf)
#: about a 0.2 s step must not become an infinitely stiff (or a NaN) factor. 1 mm is finer than any
#: network here has been on held-out data; 1 m is more than any step moves.
VAR_FLOOR_M2 = 1e-6
VAR_CAP_M2 = 1.0


def clamp_variance_m2(var_m2: np.ndarray) -> tuple[np.ndarray, int]:
    """(windows, steps, 2) variances clamped to [VAR_FLOOR_M2, VAR_CAP_M2] (NaN -> the cap), and how
    many windows needed it."""
    bad = ~np.isfinite(var_m2) | (var_m2 < VAR_FLOOR_M2) | (var_m2 > VAR_CAP_M2)
    out = np.clip(np.nan_to_num(var_m2, nan=VAR_CAP_M2, posinf=VAR_CAP_M2), VAR_FLOOR_M2, VAR_CAP_M2)
    return out, int(bad.reshape(len(var_m2), -1).any(axis=1).sum())


def step_predictions(rec: Recording, imu_name: str, model, ckpt, n_epochs: int, with_arrival: bool = False):
    """Per-epoch-interval predictions (n_epochs - 1, 2) from non-overlapping windows (0 elsewhere),
    and for the heading-invariant net the per-interval variances [m^2] (else None). With
    ``with_arrival`` also the epoch at which each interval's window ends (-1 where none covers it)."""
    if imu_name not in rec.imus:
        raise DataError(rec.name, "imus", f"{ckpt['model_type']} needs the {imu_name} IMU it was trained on")
    cfg = ckpt["train_config"]
    ws = make_windows(rec, imu_name, cfg["window"], cfg["window"], bias_calibration_s=cfg.get("bias_calibration_s"))
    with torch.inference_mode():
        out = model(torch.from_numpy(ws.acc_mps2), torch.from_numpy(ws.gyr_radps))
    mean, log_var = (out[0].numpy(), out[1].numpy()) if isinstance(out, tuple) else (out.numpy(), None)
    steps = mean.shape[1]
    disp = np.zeros((n_epochs - 1, 2))
    var = np.full((n_epochs - 1, 2), np.nan) if log_var is not None else None
    idx = ws.epoch[:, None] + np.arange(steps)
    disp[idx] = mean
    if var is not None:
        v, clamped = clamp_variance_m2(np.exp(log_var.astype(np.float64)))
        var[idx] = v
        rec.derived.setdefault("clamped_windows", {})[(imu_name, ckpt["model_type"])] = clamped
    # Physics before trust: over an interval inside a detected rest the wheel does not move,
    # whatever the net says (vibration of an idling vehicle is not in its training data).
    disp[rests_of(rec).interval_mask(rec.ground_truth.t_s[:n_epochs])] = 0.0
    if with_arrival:
        arrival = np.full(n_epochs - 1, -1)
        arrival[idx] = (ws.epoch + steps)[:, None]
        return disp, var, arrival
    return disp, var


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
    tracks = [_track(_hub0(proto, lv), step_predictions(rec, n, model, ckpt, len(proto.t_s))[0]) for n, lv in zip(names, levers)]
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
