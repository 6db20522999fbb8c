"""Adapter for the MoRPINet RC-car recordings (``../shared/data/morpinet``; see its README).

Files: ``imu/IMU_<mission>_<k>.npy.gz`` (N, 6) at 120 Hz: specific force [m/s^2] and angular rate
[deg/s] in the DOT frame (x forward, y right, z down on the car); ``rtk/ned_<mission>.npy.gz``
(M, 3) North-East-Down [m] at 10 Hz, relative to the first epoch. Published alignment: IMU row 12 i
is simultaneous with RTK row i.

Conversions made here and nowhere else: deg/s -> rad/s; NED -> ENU (x = E, y = N, z = -D). The
DOTs' own frame stays the sensor frame; its orientation in the FLU body frame (roll 180 deg) is the
mounting. The IMU-to-RTK time offset is estimated per mission by cross-correlating the chassis yaw
rate with the yaw rate of the RTK track, and reported in ``meta["sync"]``.
"""

from __future__ import annotations

import gzip
import io
import re
from pathlib import Path

import numpy as np

from wmigraph.errors import DataError
from wmigraph.presets import load_preset
from wmigraph.recording import GnssFixes, GroundTruth, ImuStream, Mounting, Recording, VehicleGeometry
from wmigraph.trajectory import heading_from_track

IMU_RATE_HZ = 120.0
RTK_RATE_HZ = 10.0
RTK_SIGMA_M = 0.10
#: Missions held out for testing by default (split by mission): what the published configuration
#: does not train on (it trains on a, h, j, k, l, m, n, o, r; a is not in the shared data).
DEFAULT_TEST_MISSIONS = ("b", "c", "i")
MAX_OFFSET_S = 1.0
MIN_SYNC_CORRELATION = 0.7
_IMU_RE = re.compile(r"IMU_([a-z]+)_(\d)\.npy\.gz$")


def _load_npy(path: Path) -> np.ndarray:
    try:
        with gzip.open(path) as fh:
            arr = np.load(io.BytesIO(fh.read()), allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise DataError(path, None, f"not a readable gzip-compressed .npy file ({type(exc).__name__})") from None
    if not np.issubdtype(arr.dtype, np.floating):
        raise DataError(path, None, f"expected float data, got {arr.dtype}")
    return arr.astype(np.float64)


def estimate_offset_s(gyr_z_down_radps, t_gt, yaw_gt, moving):
    """IMU-to-RTK time offset [s] (add to IMU time) and the peak correlation."""
    t_imu = np.arange(len(gyr_z_down_radps)) / IMU_RATE_HZ
    rate_gt = np.gradient(yaw_gt, t_gt)
    rate_gt[~moving] = 0.0
    grid = np.arange(0.0, min(t_imu[-1], t_gt[-1]), 1.0 / RTK_RATE_HZ)
    ref = np.interp(grid, t_gt, rate_gt)
    # Average the 120 Hz gyro to the 10 Hz RTK bandwidth; 13 samples, odd, so it does not delay.
    kernel = np.ones(13) / 13.0
    smooth = np.convolve(-gyr_z_down_radps, kernel, mode="same")
    best = (0.0, -1.0)
    for lag in np.arange(-MAX_OFFSET_S, MAX_OFFSET_S + 1e-9, 1.0 / IMU_RATE_HZ):
        sig = np.interp(grid - lag, t_imu, smooth)
        if np.std(sig) < 1e-9 or np.std(ref) < 1e-9:
            continue
        c = float(np.corrcoef(sig, ref)[0, 1])
        if c > best[1]:
            best = (float(lag), c)
    return best


def load_mission(root: str | Path, mission: str, test_missions=DEFAULT_TEST_MISSIONS) -> Recording:
    root = Path(root)
    rtk_path = root / "rtk" / f"ned_{mission}.npy.gz"
    if not rtk_path.is_file():
        raise DataError(rtk_path, None, "missing file")
    ned = _load_npy(rtk_path)
    if ned.ndim != 2 or ned.shape[1] != 3 or not np.all(np.isfinite(ned)):
        raise DataError(rtk_path, None, f"expected finite (M, 3) North-East-Down positions, got shape {ned.shape}")
    vehicle = load_preset("vehicles", "storm_rc_car")
    g = vehicle["geometry"]
    imus = {}
    for path in sorted((root / "imu").glob(f"IMU_{mission}_*.npy.gz")):
        k = _IMU_RE.search(path.name).group(2)
        arr = _load_npy(path)
        if arr.ndim != 2 or arr.shape[1] != 6:
            raise DataError(path, None, f"expected (N, 6) samples, got shape {arr.shape}")
        bad = ~np.isfinite(arr).all(axis=1)
        if bad.any():
            raise DataError(path, "samples", f"non-finite value in row {int(np.flatnonzero(bad)[0])}")
        if arr.shape[0] != 12 * ned.shape[0]:
            raise DataError(
                path,
                None,
                f"{arr.shape[0]} samples for {ned.shape[0]} RTK epochs; the published alignment needs 12 per epoch",
            )
        gyr = np.deg2rad(arr[:, 3:])
        imus[f"chassis_{k}"] = ImuStream(
            name=f"chassis_{k}",
            t_s=np.arange(arr.shape[0]) / IMU_RATE_HZ,
            acc_mps2=arr[:, :3],
            gyr_radps=gyr,
            mounting=Mounting(
                "chassis", tuple(vehicle["mounting"]["chassis_imu_lever_arm_m"]), None, 0.0, (np.pi, 0.0, 0.0)
            ),
            rate_hz=IMU_RATE_HZ,
        )
    if not imus:
        raise DataError(root / "imu", f"IMU_{mission}_*.npy.gz", "no IMU files for this mission")
    t_gt = np.arange(ned.shape[0]) / RTK_RATE_HZ
    pos = np.column_stack([ned[:, 1], ned[:, 0], -ned[:, 2]])
    yaw, moving = heading_from_track(t_gt, pos[:, :2], min_speed_mps=0.1)
    first = next(iter(imus.values()))
    offset, corr = estimate_offset_s(first.gyr_radps[:, 2], t_gt, yaw, moving)
    method = "chassis yaw rate vs RTK track yaw rate"
    if corr < MIN_SYNC_CORRELATION:
        # Too little turning to time it (the straight-line missions): keep the published alignment.
        offset, method = 0.0, f"published alignment (yaw-rate correlation {corr:.2f} too low to estimate)"
    # The RTK is the time reference: IMU time = row / 120 + offset.
    for s in imus.values():
        s.t_s = s.t_s + offset
    return Recording(
        name=f"morpinet_{mission}",
        imus=imus,
        geometry=VehicleGeometry(float(g["wheel_radius_m"]), float(g["wheelbase_m"]), float(g["track_m"])),
        ground_truth=GroundTruth(t_gt, pos, yaw),
        split="test" if mission in test_missions else "train",
        meta={
            "source": "MoRPINet (ansfl/MoRPINet dataset/syncdata)",
            "mission": mission,
            "sync": {"imu_offset_s": offset, "correlation": corr, "method": method},
        },
        # The RTK fixes as GNSS input (the antenna is the reference point); its README: ~10 cm.
        gnss=GnssFixes(
            t_gt.copy(), pos.copy(), np.full(len(t_gt), RTK_SIGMA_M), np.full(len(t_gt), 2 * RTK_SIGMA_M), np.zeros(3)
        ),
    )


def list_missions(root: str | Path) -> list[str]:
    root = Path(root)
    if not (root / "rtk").is_dir() or not (root / "imu").is_dir():
        raise DataError(root, None, "not a MoRPINet dataset folder (needs imu/ and rtk/)")
    return sorted(p.name[len("ned_") : -len(".npy.gz")] for p in (root / "rtk").glob("ned_*.npy.gz"))


def load_missions(root: str | Path, missions=None, test_missions=DEFAULT_TEST_MISSIONS) -> list[Recording]:
    return [load_mission(root, m, test_missions) for m in (missions or list_missions(root))]


def dot_numbers(root: str | Path, mission: str) -> list[str]:
    """The DOT numbers ("1".."5") with a file for ``mission``."""
    return sorted(_IMU_RE.search(p.name).group(2) for p in (Path(root) / "imu").glob(f"IMU_{mission}_*.npy.gz"))


def load_dot(root: str | Path, mission: str, dot: str, test_missions=DEFAULT_TEST_MISSIONS) -> Recording:
    """One DOT of ``mission`` as its own recording (``morpinet_<mission>_dot<k>``), as the published
    tester evaluates each DOT; the mission's time offset (from DOT 1) is kept."""
    rec = load_mission(root, mission, test_missions)
    name = f"chassis_{dot}"
    if name not in rec.imus:
        raise DataError(Path(root) / "imu" / f"IMU_{mission}_{dot}.npy.gz", None, "missing file")
    return Recording(
        name=f"{rec.name}_dot{dot}",
        imus={name: rec.imus[name]},
        geometry=rec.geometry,
        ground_truth=rec.ground_truth,
        split=rec.split,
        meta={**rec.meta, "dot": int(dot)},
        gnss=rec.gnss,
    )
