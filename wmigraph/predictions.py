"""A network's per-interval predictions on a recording: the layer between the models and the
factors (the graph and the end-to-end methods both read it).

Windows do not overlap (stride = window, as the paper's 5 Hz position update from 1 s windows); the
first window starts at the first epoch whose window fits in the data. The heading-invariant net's
variances are clamped (a net that says 0, NaN or inf about a step must not become an infinitely
stiff or a NaN factor) and then calibrated with the checkpoint's :class:`VarianceCalibration`
(fitted on its validation recordings) where it has one. A net trained without the hub's lever-arm
swing (``swing_removed``) has it added back here from the chassis gyro's turn over each step, so
that every reader gets the hub's displacement.
"""

from __future__ import annotations

import numpy as np
import torch

from wmigraph.calibration import VarianceCalibration
from wmigraph.errors import DataError
from wmigraph.heading import chassis_yaw_at
from wmigraph.recording import Recording
from wmigraph.rest import rests_of
from wmigraph.windows import hub_lever_x_m, lever_swing_w_m, make_windows

#: Predicted per-step variances are kept within these [m^2] before calibration. 1 mm is finer than
#: any network here has been on held-out data; 1 m is more than any step moves.
VAR_FLOOR_M2 = 1e-6
VAR_CAP_M2 = 1.0


def clamp_variance_m2(var_m2: np.ndarray) -> tuple[np.ndarray, int]:
    """(windows, steps, 2) variances clamped to [VAR_FLOOR_M2, VAR_CAP_M2] (NaN -> the cap), and how
    many windows needed it."""
    bad = ~np.isfinite(var_m2) | (var_m2 < VAR_FLOOR_M2) | (var_m2 > VAR_CAP_M2)
    out = np.clip(np.nan_to_num(var_m2, nan=VAR_CAP_M2, posinf=VAR_CAP_M2), VAR_FLOOR_M2, VAR_CAP_M2)
    return out, int(bad.reshape(len(var_m2), -1).any(axis=1).sum())


def calibration_of(ckpt: dict) -> VarianceCalibration | None:
    """The checkpoint's variance calibration, None for one without (trained before it existed, or
    an ensemble whose members validated on different recordings)."""
    raw = ckpt.get("calibration")
    return VarianceCalibration.from_dict(raw) if raw else None


def window_predictions(
    model,
    ckpt: dict,
    rec: Recording,
    imu_name: str,
    stride: int | None = None,
    causal_bias: bool = False,
    reference_noise: bool = True,
):
    """(windows, mean (W, steps, 2) [m], clamped raw variance (W, steps, 2) [m^2] or None, clamped
    window count) of ``model`` on ``imu_name``'s windows (stride: the window, unless given;
    ``causal_bias``, ``reference_noise``: see :func:`wmigraph.windows.make_windows`). The mean is
    the hub's displacement: with the lever's swing (:func:`swing_of_windows`) for a net trained
    without it."""
    if imu_name not in rec.imus:
        raise DataError(rec.name, "imus", f"{ckpt['model_type']} needs the {imu_name} IMU it was trained on")
    cfg = ckpt["train_config"]
    ws = make_windows(
        rec,
        imu_name,
        cfg["window"],
        stride or cfg["window"],
        bias_calibration_s=cfg.get("bias_calibration_s"),
        causal_bias=causal_bias,
        reference_noise=reference_noise,
    )
    mean, var, clamped = predict_windows(model, ws.acc_mps2, ws.gyr_radps)
    if cfg.get("swing_removed"):
        mean = mean + swing_of_windows(rec, imu_name, ws.epoch, mean.shape[1], causal_bias)
    return ws, mean, var, clamped


def swing_of_windows(rec: Recording, imu_name: str, epoch: np.ndarray, steps: int, causal_bias: bool = False):
    """(W, steps, 2) the lever-arm swing (:func:`wmigraph.windows.lever_swing_w_m`) of ``imu_name``'s
    hub over each step of the windows starting at ground-truth epochs ``epoch``, from the chassis
    gyro's turn (what a run knows; ``causal_bias``: the biases an online run knows)."""
    t = rec.ground_truth.t_s
    yaw = chassis_yaw_at(rec, t, 0.0, causal=causal_bias)
    ep = np.asarray(epoch, int)[:, None] + np.arange(steps + 1)
    return lever_swing_w_m(np.diff(yaw[ep], axis=1), hub_lever_x_m(rec, imu_name))


def predict_windows(model, acc_mps2: np.ndarray, gyr_radps: np.ndarray):
    """(mean (W, steps, 2) [m], clamped raw variance (W, steps, 2) [m^2] or None, clamped window
    count) of ``model`` on W windows of float32 inputs (:func:`wmigraph.windows.sensor_windows`)."""
    with torch.inference_mode():
        out = model(torch.from_numpy(acc_mps2), torch.from_numpy(gyr_radps))
    if not isinstance(out, tuple):
        return out.numpy().astype(np.float64), None, 0
    var, clamped = clamp_variance_m2(np.exp(out[1].numpy().astype(np.float64)))
    return out[0].numpy().astype(np.float64), var, clamped


def step_predictions(
    rec: Recording, imu_name: str, model, ckpt, n_epochs: int, with_arrival: bool = False, causal_bias: bool = False
):
    """Per-epoch-interval predictions (n_epochs - 1, 2) from non-overlapping windows (0 elsewhere),
    and for the heading-invariant net the per-interval variances [m^2] (calibrated where the
    checkpoint has a calibration; else None). With ``with_arrival`` also the epoch at which each
    interval's window ends (-1 where none covers it)."""
    ws, mean, v, clamped = window_predictions(
        model, ckpt, rec, imu_name, causal_bias=causal_bias, reference_noise=False
    )
    steps = mean.shape[1]
    disp = np.zeros((n_epochs - 1, 2))
    var = np.full((n_epochs - 1, 2), np.nan) if v is not None else None
    idx = ws.epoch[:, None] + np.arange(steps)
    disp[idx] = mean
    if var is not None:
        cal = calibration_of(ckpt)
        var[idx] = cal.apply(v, mean) if cal is not None else v
        rec.derived.setdefault("clamped_windows", {})[(imu_name, ckpt["model_type"])] = clamped
    # Physics before trust: over an interval inside a detected rest the wheel does not move,
    # whatever the net says (vibration of an idling vehicle is not in its training data).
    disp[rests_of(rec).interval_mask(rec.ground_truth.t_s[:n_epochs])] = 0.0
    if with_arrival:
        arrival = np.full(n_epochs - 1, -1)
        arrival[idx] = (ws.epoch + steps)[:, None]
        return disp, var, arrival
    return disp, var
