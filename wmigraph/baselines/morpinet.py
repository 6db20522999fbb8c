"""MoRPINet (Etzion et al.): D-Net distance per window on a chassis IMU, heading from a Madgwick-type
AHRS, dead reckoning (WMINet paper eq. 9).

AHRS: the x-io Fusion AHRS of the ``imufusion`` package with its default settings (gain 0.5, no
magnetometer, no gyro offset correction), at the IMU's rate, fed body-frame (FLU) samples. Its
start-up phase (3 s of high gain, the heading held at zero) runs before the first sample, as the
published code runs it on a static period of the raw IMU file prepended to the synchronised data:
here the filter starts levelled from the first half second's specific force with its start-up
skipped, so it follows the gyro from the first sample whether or not the recording begins at rest
(none of the shared missions does: fed from their start, the held heading left the AHRS 34 and
48 deg off the gyro's own turn 10 s into missions m and o). Heading: the protocol's initial yaw
plus the AHRS yaw change; per window the circular mean of the AHRS yaw over the window's samples
(the published code's plain mean breaks at +-180 deg).
"""

from __future__ import annotations

import imufusion
import numpy as np
import torch
from scipy.spatial.transform import Rotation

from wmigraph.errors import WmigraphError
from wmigraph.frames import G_MPS2
from wmigraph.inertial import R_b_s, level_body_attitude
from wmigraph.protocol import Protocol
from wmigraph.recording import Recording, pick_imu
from wmigraph.trajectory import Trajectory, dead_reckon, point_to_reference
from wmigraph.windows import make_windows


def ahrs_yaw_rad(imu) -> np.ndarray:
    """Unwrapped AHRS yaw [rad] at every sample of ``imu`` (FLU body, yaw about z up)."""
    settings = imufusion.AhrsSettings()
    settings.sample_rate = float(imu.rate_hz)
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(settings)
    R = R_b_s(imu)
    gyr_dps = np.rad2deg(imu.gyr_radps @ R.T)
    acc_g = (imu.acc_mps2 @ R.T) / G_MPS2
    # The start-up done beforehand (module docstring): levelled on the first half second, which
    # need not be at rest (a moving start's acceleration tilts it by a few degrees; gain 0.5 corrects that).
    f0 = acc_g[imu.t_s < imu.t_s[0] + 0.5].mean(axis=0)  # (the loaders drop non-finite samples)
    q_xyzw = Rotation.from_matrix(level_body_attitude(f0, 0.0)).as_quat()
    ahrs.set_quaternion(q_xyzw[[3, 0, 1, 2]])
    ahrs.skip_startup()
    yaw = np.empty(len(imu))
    for k in range(len(imu)):
        ahrs.update_no_magnetometer(gyr_dps[k], acc_g[k])
        yaw[k] = imufusion.quaternion_to_euler(ahrs.get_quaternion())[2]
    return np.unwrap(np.deg2rad(yaw))


def circular_mean(angles_rad: np.ndarray, axis=-1) -> np.ndarray:
    return np.arctan2(np.sin(angles_rad).mean(axis=axis), np.cos(angles_rad).mean(axis=axis))


def morpinet(rec: Recording, proto: Protocol, models: dict) -> Trajectory:
    if "dnet" not in models:
        raise WmigraphError("morpinet needs a dnet checkpoint in the models folder")
    model, ckpt = models["dnet"]
    cfg = ckpt["train_config"]
    names = [n for n in cfg["imus"] if n in rec.imus] or [
        n for n in rec.imus if rec.imus[n].mounting.location == "chassis"
    ]
    imu = pick_imu(rec, tuple(names))
    window = cfg["window"]
    ws = make_windows(rec, imu.name, window=window, stride=window)  # test windows do not overlap
    with torch.inference_mode():
        dist = model(torch.from_numpy(np.concatenate([ws.acc_mps2, ws.gyr_radps], axis=-1))).numpy().astype(float)
    yaw_samples = ahrs_yaw_rad(imu)
    first = np.searchsorted(imu.t_s, proto.t_s[0] - 0.5 / imu.rate_hz)
    yaw_samples = yaw_samples - yaw_samples[min(first, len(imu) - 1)] + proto.yaw0_rad
    start = np.searchsorted(imu.t_s, proto.t_s[ws.epoch] - 0.5 / imu.rate_hz)
    heading = circular_mean(yaw_samples[start[:, None] + np.arange(window)])
    # Window k moves the vehicle from epoch e_k to e_k + steps; other epochs are interpolated.
    steps = window // int(round(imu.rate_hz * float(np.median(np.diff(proto.t_s)))))
    knots = np.concatenate([[ws.epoch[0]], ws.epoch + steps])
    pos = dead_reckon(proto.xy0_n_m, dist, heading)
    idx = np.arange(len(proto.t_s))
    xy = np.column_stack([np.interp(idx, knots, pos[:, i]) for i in (0, 1)])
    yaw = np.interp(proto.t_s, imu.t_s, yaw_samples)
    # D-Net tracks the chassis IMU's point, which starts at the reference point's start plus the
    # lever arm: shift the track there, then move it to the reference point.
    lever = imu.mounting.lever_arm_m
    imu_start = -point_to_reference(np.zeros((1, 2)), np.array([proto.yaw0_rad]), lever)[0]
    return Trajectory(proto.t_s, point_to_reference(xy + imu_start, yaw, lever), yaw)
