"""Preprocessing: IMU windows aligned to ground-truth epochs, with per-wheel displacement targets.

A window is ``window`` IMU samples (default 120 = 1 s at 120 Hz) starting at a ground-truth epoch;
its targets are the wheel's displacements over the ``window // samples_per_epoch`` epoch intervals it
covers (five 0.2 s steps). Targets are given in the navigation frame (ENU, what WMINet regresses)
and in the wheel's own frame at the start of each interval (forward along the rolling direction,
lateral along the axle, positive left), which is what the heading-invariant network regresses.
Right wheels' samples are turned to read as a left wheel's (:func:`as_left_wheel`).

A hub ahead of or behind the middle of the wheelbase swings sideways when the body turns (a car's
front wheels 13-15 cm a 0.2 s step in a U-turn): :func:`lever_swing_w_m`. One network serves front
and rear wheels and cannot tell which it is on, so a net may be trained on the targets without it
(``swing_w_m``) and have it added back from the chassis gyro's turn (:mod:`wmigraph.predictions`).

The targets are only as good as the reference they come from: each step also carries the
reference's own noise variance (:func:`reference_step_var_m2`), so that a calibration or a
consistency check does not charge the network with the reference's errors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmigraph.errors import DataError
from wmigraph.gnss_noise import white_sigma_m
from wmigraph.recording import Recording
from wmigraph.rest import gyro_bias_radps
from wmigraph.trajectory import point_to_reference


@dataclass
class WindowSet:
    """Windows of one or more IMUs.

    acc_mps2, gyr_radps: (N, window, 3) sensor-frame samples. disp_n_m: (N, steps, 2) nav-frame
    displacement targets. disp_w_m: (N, steps, 2) wheel-frame (forward, lateral) targets.
    start_xy_n_m: (N, 2) position at the window's first epoch. yaw0_rad: (N, steps) yaw at the start
    of each step. epoch: (N,) index of the first epoch. recording, imu: (N,) names. ref_var_m2:
    (N, steps) the reference's own noise variance of each step's target, per horizontal axis [m^2]
    (:func:`reference_step_var_m2`). swing_w_m: (N, steps, 2) the part of ``disp_w_m`` that is the
    hub's along-body lever arm swinging with the body's turn (:func:`lever_swing_w_m`, ground-truth
    yaw).
    """

    acc_mps2: np.ndarray
    gyr_radps: np.ndarray
    disp_n_m: np.ndarray
    disp_w_m: np.ndarray
    start_xy_n_m: np.ndarray
    yaw0_rad: np.ndarray
    epoch: np.ndarray
    recording: np.ndarray
    imu: np.ndarray
    ref_var_m2: np.ndarray
    swing_w_m: np.ndarray

    def __len__(self) -> int:
        return int(self.acc_mps2.shape[0])

    @staticmethod
    def concat(sets: list["WindowSet"]) -> "WindowSet":
        return WindowSet(*(np.concatenate([getattr(s, f) for s in sets]) for f in WindowSet.__dataclass_fields__))

    def subset(self, mask) -> "WindowSet":
        return WindowSet(*(getattr(self, f)[mask] for f in WindowSet.__dataclass_fields__))


def as_left_wheel(imu) -> np.ndarray:
    """Sensor-frame rotation that makes a right wheel's IMU read as a left wheel's: pi about an
    axis across the spin axis, so the spin axis points to the body's left and forward rolling is
    positive about it (a proper rotation: the gyro turns with it). Windows of right wheels are
    given to the networks so; a network trained on left wheels then serves both sides."""
    u = imu.mounting.radial_direction_s()
    return 2.0 * np.outer(u, u) - np.eye(3)


def lever_swing_w_m(dyaw_rad: np.ndarray, lever_x_m: float) -> np.ndarray:
    """(..., 2) the wheel-frame (forward, lateral) displacement [m] over a step in which the body
    turns by ``dyaw_rad`` (...) of a point ``lever_x_m`` ahead of a point on the body's axis, beyond
    what that point moves: ``(Rz(dyaw) - I) (x, 0)``. The hub's sideways offset turns with the body
    too; that part stays in the targets (each side's own spin measures it, and the right wheels'
    samples read as a left wheel's)."""
    d = np.asarray(dyaw_rad, float)
    return np.stack([(np.cos(d) - 1.0) * lever_x_m, np.sin(d) * lever_x_m], -1)


def hub_lever_x_m(rec: Recording, imu_name: str) -> float:
    """The hub's x [m] from the middle of the wheelbase (+ half of it on the front axle, - on the
    rear; 0 for an IMU on no wheel): the lever :func:`lever_swing_w_m` swings, fixed by the vehicle,
    not by where a recording's reference point happens to be (WID's moves with its antenna). The
    middle, not the point a car turns about (its rear axle): on the WID car's validation trials
    the nets without the swing about the middle helped the graph more (evaluation/logs/
    learned_factors.md, 2026-12-22)."""
    mount = rec.imu(imu_name).mounting
    if not mount.is_wheel:
        return 0.0
    return (0.5 if mount.location.startswith("front") else -0.5) * float(rec.geometry.wheelbase_m)


def track_xy_n_m(rec: Recording, imu_name: str) -> np.ndarray:
    """Ground-truth track (M, 2) of an IMU's mount point: the hub columns when known, else the
    reference point moved by the body-frame lever arm rotated by the ground-truth yaw."""
    gt = rec.ground_truth
    if gt is None:
        raise DataError(rec.name, "gt.csv", "missing: windows need ground truth")
    mount = rec.imu(imu_name).mounting
    if mount.location in gt.hub_xy_n_m:
        return gt.hub_xy_n_m[mount.location]
    return point_to_reference(gt.pos_n_m[:, :2], gt.yaw_rad, -np.asarray(mount.lever_arm_m, float))


def reference_step_var_m2(t_s: np.ndarray, track_xy_n_m: np.ndarray) -> np.ndarray:
    """(M - 1,) the noise variance [m^2], per horizontal axis, of the reference's displacement over
    each interval of the track (M, 2) at epochs ``t_s``: the sum of its two ends' white noise
    (:func:`wmigraph.gnss_noise.white_sigma_m`, each fix's residual from the cubic through its
    neighbours). The noise of a reference is rarely stated (WID's GNSS.csv gives none) and varies
    along it (1-77 cm on the noisy WID trials): measured from the track itself. Time-correlated
    noise is counted by the part that changes between fixes, which is what a step's difference
    sees (the simulator's 1.5 cm Gauss-Markov RTK over 1 s: 6 mm a fix, 8.5 mm a step, where the
    model gives 9 mm). 0 where the track is too short to tell (as if the reference were exact)."""
    xy = np.asarray(track_xy_n_m, float)
    h, _ = white_sigma_m(t_s, np.column_stack([xy, np.zeros(len(xy))]))
    h2 = np.nan_to_num(h, nan=0.0) ** 2
    return h2[:-1] + h2[1:]


def reference_noise_m(rec: Recording) -> float:
    """RMS [m] over a recording of its reference's step noise per horizontal axis
    (:func:`reference_step_var_m2` on the reference-point track): how precise its targets are."""
    gt = rec.ground_truth
    if gt is None:
        raise DataError(rec.name, "gt.csv", "missing: the reference's noise needs ground truth")
    return float(np.sqrt(np.mean(reference_step_var_m2(gt.t_s, gt.pos_n_m[:, :2]))))


def epoch_window_starts(imu, t_s: np.ndarray, window: int, steps: int, epoch_stride: int):
    """Windows of ``window`` samples starting at every ``epoch_stride``-th of the epochs ``t_s`` (each
    covering ``steps`` intervals): (epoch indices, first sample indices) of those that fit in the
    stream, start within one sample of their epoch (the sample at or just after it) and hold no gap."""
    first = np.searchsorted(imu.t_s, t_s - 0.5 / imu.rate_hz)
    j = np.arange(0, len(t_s) - steps, epoch_stride)
    ok = (first[j] + window <= len(imu)) & (
        np.abs(imu.t_s[np.minimum(first[j], len(imu) - 1)] - t_s[j]) < 1.0 / imu.rate_hz
    )
    # A window across a gap in the stream (wmigraph.gaps) would span more time than its samples: dropped.
    last = np.minimum(first[j] + window - 1, len(imu) - 1)
    ok &= imu.t_s[last] - imu.t_s[np.minimum(first[j], len(imu) - 1)] < (window - 0.5) / imu.rate_hz
    return j[ok], first[j[ok]]


def sensor_windows(imu, first: np.ndarray, window: int, gyr_bias_radps: np.ndarray | None = None):
    """The networks' inputs: (W, window, 3) float32 specific force [m/s^2] and rate [rad/s] of the
    windows starting at samples ``first``, sensor frame, less the gyro bias at each sample when given
    ((N, 3), the stream's), a right wheel's turned to read as a left wheel's (:func:`as_left_wheel`)."""
    idx = np.asarray(first)[:, None] + np.arange(window)
    acc, gyr = imu.acc_mps2[idx], imu.gyr_radps[idx]
    if gyr_bias_radps is not None:
        gyr = gyr - gyr_bias_radps[idx]
    if imu.mounting.is_wheel and imu.mounting.side < 0:
        R = as_left_wheel(imu)
        acc, gyr = acc @ R.T, gyr @ R.T
    return acc.astype(np.float32), gyr.astype(np.float32)


def make_windows(
    rec: Recording,
    imu_name: str,
    window: int = 120,
    stride: int = 24,
    bias_calibration_s: float | None = None,
    causal_bias: bool = False,
    reference_noise: bool = True,
) -> WindowSet:
    """Windows of one IMU, each starting at a ground-truth epoch.

    ``window`` and ``stride`` are in IMU samples and must be whole numbers of ground-truth intervals
    (24 samples at 120 Hz IMU / 5 Hz ground truth). ``causal_bias``: calibrate with the biases an
    online run knows (:func:`wmigraph.rest.gyro_bias_radps`). ``reference_noise`` False: the
    targets' noise is not measured (``ref_var_m2`` NaN), for callers that do not use it (the
    graph's predictions, which read no target; the training tensors, which the loss reads without
    it).
    """
    imu = rec.imu(imu_name)
    gt = rec.ground_truth
    if gt is None:
        raise DataError(rec.name, "gt.csv", "missing: windows need ground truth")
    samples_per_epoch = int(round(imu.rate_hz * float(np.median(np.diff(gt.t_s)))))
    if samples_per_epoch < 1 or stride % samples_per_epoch or window % samples_per_epoch:
        raise DataError(
            rec.name,
            imu_name,
            f"window ({window}) and stride ({stride}) must be multiples of the {samples_per_epoch} IMU samples per ground-truth interval",
        )
    track = track_xy_n_m(rec, imu_name)
    steps = window // samples_per_epoch
    epoch_stride = stride // samples_per_epoch
    j, first = epoch_window_starts(imu, gt.t_s, window, steps, epoch_stride)
    if not len(j):
        raise DataError(rec.name, imu_name, "no complete window overlaps the ground truth")
    # A truthy bias_calibration_s: calibrate (biases from the recording's detected rests).
    acc, gyr = sensor_windows(
        imu, first, window, gyro_bias_radps(rec, imu, causal_bias) if bias_calibration_s else None
    )
    ep = j[:, None] + np.arange(steps + 1)
    pos = track[ep]  # (N, steps+1, 2)
    ref_var = reference_step_var_m2(gt.t_s, track)[ep[:, :-1]] if reference_noise else np.full(ep[:, :-1].shape, np.nan)
    disp_n = np.diff(pos, axis=1)
    yaw0 = gt.yaw_rad[ep[:, :-1]]
    dyaw = np.diff(gt.yaw_rad[ep], axis=1)
    dyaw = (dyaw + np.pi) % (2.0 * np.pi) - np.pi  # a step turns less than half a turn
    swing = lever_swing_w_m(dyaw, hub_lever_x_m(rec, imu_name))
    c, s = np.cos(yaw0), np.sin(yaw0)
    disp_w = np.stack([c * disp_n[..., 0] + s * disp_n[..., 1], -s * disp_n[..., 0] + c * disp_n[..., 1]], -1)
    n = len(j)
    return WindowSet(
        acc_mps2=acc,
        gyr_radps=gyr,
        disp_n_m=disp_n.astype(np.float32),
        disp_w_m=disp_w.astype(np.float32),
        start_xy_n_m=pos[:, 0].astype(np.float64),
        yaw0_rad=yaw0,
        epoch=j,
        recording=np.full(n, rec.name),
        imu=np.full(n, imu_name),
        ref_var_m2=ref_var.astype(np.float32),
        swing_w_m=swing.astype(np.float32),
    )
