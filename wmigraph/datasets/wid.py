"""Adapter for the WID car recordings (``../shared/data/wid-car``; see its README).

Per trial folder: Xsens DOT exports ``CAR.csv.gz`` (chassis), ``IMU1..4.csv.gz`` (hub DOTs) and
``IMU1..4_radial.csv.gz`` (off-centre DOTs), and ``GNSS.csv.gz`` from the reference unit.

Conversions made here and nowhere else: DOT deg/s -> rad/s; GNSS geodetic -> local ENU with
``pymap3d`` (origin at the first fix); GNSS rows are 100 Hz (time = row / 100), positions update at
about 5 Hz and are taken at the row where each new value first appears, then interpolated onto a
regular 5 Hz grid.

Time synchronisation is estimated from each recording's own data (the README's offsets are only
used by the tests, to check the method):

- clock B (CAR, IMU3*, IMU4*): cross-correlation of the CAR yaw rate (its z axis is up) with the
  reference unit's ``Gyro_Z``, refined to sub-sample precision; quality = peak correlation and the
  agreement of the two halves of the trial;
- clock A (IMU1*, IMU2*): clock B plus the group difference, from cross-correlating wheel rolling
  rates across the groups (front/front, rear/rear, and the crossed pairs; band-passed FFT
  correlation for the coarse lag, the Pearson correlation on the overlap for the fine one);
  quality = the pairs' spread and their lowest correlation. A trial with no wheel DOT on clock B
  (only the right wheels) uses a hub's rolling speed against the GNSS speed instead.

Ground-truth heading: the RTK track's direction where the car moves at ``HEADING_SPEED_MPS`` or more;
at rest and at low speed (the start, stops) the track has no reliable direction, so the reference
unit's own ``Gyro_Z`` (its standstill bias removed) carries the heading from the nearest such epoch
(backwards for the start). Back-filling the first moving direction instead put the initial heading,
which every method starts from, 3-11 deg off on the four trials.

A trial whose clock B is not established (correlation or agreement below the thresholds) is refused;
clock-A DOTs whose offset is not established are left out (``meta["dropped_imus"]``, with the reason),
and so is a wheel DOT file that cannot be read.
A trial without some wheel DOT files (the source has incomplete trials) loads without them and lists
them in ``meta["missing_files"]``; ``CAR`` and ``GNSS`` are required.
Dropped or corrupt DOT samples (PacketCounter gaps, repeated timestamps, non-finite values) are
detected and reported in ``meta["defects"]``; gaps up to ``MAX_GAP_SAMPLES`` are interpolated,
longer ones kept as gaps in the stream (a jump in its time; the methods leave that IMU out there).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pymap3d

from wmigraph.errors import DataError
from wmigraph.gaps import MAX_INTERPOLATED_SAMPLES, fill_short_holes
from wmigraph.inertial import cumulative_trapezoid
from wmigraph.presets import load_preset
from wmigraph.recording import GnssFixes, GroundTruth, ImuStream, Mounting, Recording, VehicleGeometry, graph_settings
from wmigraph.signals import centred_moving_average, pearson_lag
from wmigraph.trajectory import heading_from_track

DOT_RATE_HZ = 120.0
DOT_DT_US = 1e6 / DOT_RATE_HZ
GNSS_ROW_HZ = 100.0
GT_RATE_HZ = 5.0
MAX_GAP_SAMPLES = MAX_INTERPOLATED_SAMPLES  # 50 ms: interpolate; longer: kept as a gap
MIN_SYNC_CORRELATION = 0.9
MAX_HALF_DISAGREEMENT_S = 0.03
MAX_PAIR_SPREAD_S = 0.1
MIN_PAIR_CORRELATION = 0.99  # of the rolling rates across the clocks (measured 0.9990-0.9999)
#: Rolling speed against GNSS speed: 0.9996-0.9997 on the clean-GNSS trials (02, 08; offsets within
#: 7 / 18 ms of the README's), 0.988 on 04 (85 ms off: its GNSS is noisy), 0.75 on 06.
MIN_SPEED_CORRELATION = 0.995
SEARCH_S = 20.0
#: The fine (Pearson) search around the coarse lag: dropouts bridged in both streams can pull the
#: coarse FFT peak by >0.1 s (trial 08 with 2 s cut from every DOT: 127 ms); Pearson on the overlap,
#: with the gaps left out, has no such pull.
FINE_SEARCH_S = 0.3
HEADING_SPEED_MPS = 2.0  # the RTK track's direction is the heading above this

#: DOT file -> (IMU name, wheel, clock). Hub DOTs are the wheel IMUs; radial DOTs keep their own names.
FILES = {
    "CAR": ("chassis", "chassis", "B"),
    "IMU1": ("front_right", "front_right", "A"),
    "IMU2": ("rear_right", "rear_right", "A"),
    "IMU3": ("front_left", "front_left", "B"),
    "IMU4": ("rear_left", "rear_left", "B"),
    "IMU1_radial": ("front_right_radial", "front_right", "A"),
    "IMU2_radial": ("rear_right_radial", "rear_right", "A"),
    "IMU3_radial": ("front_left_radial", "front_left", "B"),
    "IMU4_radial": ("rear_left_radial", "rear_left", "B"),
}
DOT_COLUMNS = ["PacketCounter", "SampleTimeFine", "Acc_X", "Acc_Y", "Acc_Z", "Gyr_X", "Gyr_Y", "Gyr_Z"]
GNSS_COLUMNS = ["Lat_GNSS", "Long_GNSS", "Height_GNSS", "Gyro_Z"]


def read_dot(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """One DOT export -> (time [s] on the DOT clock, acc [m/s^2], gyr [rad/s], defects report).

    Handles the ``sep=`` line, trailing commas, extra columns, NaN/Infinity, the zero first row.
    """
    if not path.is_file():
        raise DataError(path, None, "missing file")
    try:
        df = pd.read_csv(path, skiprows=1, skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, EOFError, OSError) as exc:
        raise DataError(path, None, f"not a readable DOT export ({type(exc).__name__})") from None
    df = df.loc[:, [c for c in df.columns if not str(c).startswith("Unnamed")]]
    for col in DOT_COLUMNS:
        if col not in df.columns:
            raise DataError(path, col, "missing column")
        df[col] = pd.to_numeric(df[col], errors="coerce")
    if len(df) < 10 * DOT_RATE_HZ:
        raise DataError(path, None, f"only {len(df)} samples")
    # Row 0 of every DOT export has zero Acc/Gyr (README defect 1).
    if np.all(df.loc[0, DOT_COLUMNS[2:]].to_numpy(float) == 0.0):
        df = df.iloc[1:]
    counter = df["PacketCounter"].to_numpy(float)
    stf = df["SampleTimeFine"].to_numpy(float)
    if np.isnan(counter).any() or np.isnan(stf).any():
        raise DataError(path, "PacketCounter/SampleTimeFine", "non-numeric values")
    stf = np.unwrap(stf, period=2.0**32)  # the unsigned 32-bit microsecond counter wraps after 71.6 min
    acc = df[DOT_COLUMNS[2:5]].to_numpy(float)
    gyr = np.deg2rad(df[DOT_COLUMNS[5:8]].to_numpy(float))
    # Defects: non-finite values, repeated timestamps (and the sample before a repeat, whose value is
    # corrupt in the one known case), time gaps.
    bad = ~(np.isfinite(acc).all(axis=1) & np.isfinite(gyr).all(axis=1))
    repeat = np.concatenate([[False], np.diff(stf) <= 0])
    bad |= repeat | np.concatenate([repeat[1:], [False]])
    # The DOT clock ticks 8333 (sometimes 8334) us per sample: use the file's own step, not 1e6/120.
    steps = np.diff(stf)
    dt_us = float(np.median(steps[steps > 0]))
    if abs(dt_us - DOT_DT_US) > 0.05 * DOT_DT_US:
        raise DataError(
            path, "SampleTimeFine", f"sample interval {dt_us:.0f} us, expected about {DOT_DT_US:.0f} us (120 Hz)"
        )
    slot = np.round((stf - stf[0]) / dt_us).astype(int)
    keep = ~bad
    slot_k, acc_k, gyr_k = slot[keep], acc[keep], gyr[keep]
    if np.any(np.diff(slot_k) <= 0):
        raise DataError(path, "SampleTimeFine", "timestamps go backwards")
    if len(slot_k) < 10 * DOT_RATE_HZ:
        raise DataError(path, None, f"only {len(slot_k)} usable samples")
    gaps = np.diff(slot_k) - 1
    worst = int(gaps.max()) if gaps.size else 0
    # Holes of a few samples are interpolated; longer ones stay gaps in the stream (wmigraph.gaps).
    t, (acc_f, gyr_f), filled, long_gaps = fill_short_holes(
        slot_k, (stf[0] + slot_k * dt_us) / 1e6, [acc_k, gyr_k], MAX_GAP_SAMPLES
    )
    counter_jumps = int(np.sum(np.diff(counter) != 1))
    report = {
        "bad_samples": int(bad.sum()),
        "interpolated_samples": filled,
        "largest_gap_samples": worst,
        "packet_counter_jumps": counter_jumps,
        "gaps": len(long_gaps),
        "gap_total_s": round(sum(n for _, n in long_gaps) / DOT_RATE_HZ, 3),
    }
    return t, acc_f, gyr_f, report


def read_gnss(path: Path):
    """GNSS.csv -> (row times [s], ENU of each new fix [m] with its time, Gyro_Z [rad/s] per row, origin)."""
    if not path.is_file():
        raise DataError(path, None, "missing file")
    df = pd.read_csv(path)
    for col in GNSS_COLUMNS:
        if col not in df.columns:
            raise DataError(path, col, "missing column")
    lat, lon, h = (df[c].to_numpy(float) for c in GNSS_COLUMNS[:3])
    if not (np.isfinite(lat).all() and np.isfinite(lon).all() and np.isfinite(h).all()):
        raise DataError(path, "Lat_GNSS/Long_GNSS/Height_GNSS", "non-finite values")
    t_rows = np.arange(len(df)) / GNSS_ROW_HZ  # Timestamp / 10 = row / 100; the column has float noise
    new = np.concatenate([[True], (np.diff(lat) != 0) | (np.diff(lon) != 0) | (np.diff(h) != 0)])
    e, n, u = pymap3d.geodetic2enu(lat[new], lon[new], h[new], lat[0], lon[0], h[0])
    gyro_z = np.deg2rad(df["Gyro_Z"].to_numpy(float))
    return t_rows, t_rows[new], np.column_stack([e, n, u]), gyro_z, (float(lat[0]), float(lon[0]), float(h[0]))


def _xcorr_lag(a: np.ndarray, b: np.ndarray, dt: float, max_lag_s: float) -> tuple[float, float]:
    """Lag L [s] maximising corr(a(t), b(t + L)) for signals on one grid; sub-sample by parabola."""
    a = (a - a.mean()) / (a.std() + 1e-12)
    b = (b - b.mean()) / (b.std() + 1e-12)
    n = len(a) + len(b)
    size = 1 << (n - 1).bit_length()
    c = np.fft.irfft(np.fft.rfft(b, size) * np.conj(np.fft.rfft(a, size)), size)
    max_lag = int(max_lag_s / dt)
    lags = np.concatenate([np.arange(0, max_lag + 1), np.arange(-max_lag, 0)])
    vals = np.concatenate([c[: max_lag + 1], c[-max_lag:]]) / min(len(a), len(b))
    k = int(np.argmax(vals))
    lag = float(lags[k])
    # Parabolic refinement around the peak (vals[-1] is lag -1: the array wraps like the lags).
    if abs(lags[k]) < max_lag:
        left, right = vals[k - 1], vals[(k + 1) % len(vals)]
        denom = left - 2 * vals[k] + right
        if denom < 0:
            lag += 0.5 * (left - right) / denom
    return lag * dt, float(vals[k])


def _overlap_corr(t_a, a, t_b, b) -> float:
    """Pearson correlation of two signals where both exist, ``a`` resampled at ``b``'s times."""
    inside = (t_b >= t_a[0]) & (t_b <= t_a[-1])
    return float(np.corrcoef(np.interp(t_b[inside], t_a, a), b[inside])[0, 1])


def _on_grid(t, x, grid):
    return np.interp(grid, t, x, left=0.0, right=0.0)


def estimate_clock_b(t_car, yaw_rate_car, t_gnss, gyro_z):
    """OFFSET_B [s] with t_gnss = t_dot + OFFSET_B; correlation; disagreement of the two halves."""
    dt = 1.0 / GNSS_ROW_HZ
    # Both low-passed to 4 Hz (0.25 s centred average): the yaw-rate content, not the sensor noise.
    yaw_rate_car = centred_moving_average(yaw_rate_car, int(0.25 * DOT_RATE_HZ))
    gyro_z = centred_moving_average(gyro_z, int(0.25 * GNSS_ROW_HZ))
    coarse = t_gnss[0] - t_car[0]  # start both at their first sample, then search +-SEARCH_S
    grid = t_gnss
    car = _on_grid(t_car + coarse, yaw_rate_car, grid)
    lag, _ = _xcorr_lag(car, gyro_z, dt, SEARCH_S)
    offset = coarse + lag
    corr = _overlap_corr(t_car + offset, yaw_rate_car, t_gnss, gyro_z)
    # Fine: re-correlate at the found offset within +-0.2 s on each half and in whole.
    halves = []
    mid = len(grid) // 2
    for sl in (slice(0, mid), slice(mid, None)):
        seg = _on_grid(t_car + offset, yaw_rate_car, grid[sl])
        lag, _ = _xcorr_lag(seg, gyro_z[sl], dt, 0.2)
        halves.append(offset + lag)
    return offset, corr, float(abs(halves[0] - halves[1]))


def estimate_group_difference(streams_a: dict, streams_b: dict, offset_b: float):
    """OFFSET_A - OFFSET_B [s] from cross-correlating rolling rates across the clock groups."""
    dt = 1.0 / DOT_RATE_HZ
    pairs = [
        ("front_right", "front_left"),
        ("rear_right", "rear_left"),
        ("front_right", "rear_left"),
        ("rear_right", "front_left"),
    ]
    estimates = []
    for a_name, b_name in pairs:
        if a_name not in streams_a or b_name not in streams_b:
            continue
        (ta, raw_a), (tb, raw_b) = streams_a[a_name], streams_b[b_name]
        fast_a, fast_b = (
            centred_moving_average(raw_a, int(0.1 * DOT_RATE_HZ)),
            centred_moving_average(raw_b, int(0.1 * DOT_RATE_HZ)),
        )
        # Coarse: band-passed rolling rates (0.1 s average minus 2 s average), the speed changes,
        # whose FFT correlation has a sharp peak to find within +-SEARCH_S.
        ra = fast_a - centred_moving_average(raw_a, int(2.0 * DOT_RATE_HZ))
        rb = fast_b - centred_moving_average(raw_b, int(2.0 * DOT_RATE_HZ))
        tb_g = tb + offset_b
        coarse = tb_g[0] - ta[0]
        grid = np.arange(tb_g[0], tb_g[-1], dt)
        sig_a = _on_grid(ta + coarse, ra, grid)
        sig_b = _on_grid(tb_g, rb, grid)
        lag, _ = _xcorr_lag(sig_a, sig_b, dt, SEARCH_S)
        # Fine: the rolling rates themselves (0.1 s average), Pearson-correlated near the coarse lag.
        estimates.append(pearson_lag(ta, fast_a, tb_g, fast_b, coarse + lag, half_width_s=FINE_SEARCH_S))
    if not estimates:
        raise DataError("wid", "imus", "no wheel pair across the two clocks to synchronise clock A")
    offsets = np.array([e[0] for e in estimates])
    return float(np.median(offsets)), float(np.ptp(offsets)), float(min(e[1] for e in estimates)), offsets.tolist()


def estimate_clock_a_from_speed(hubs_a: dict, t_fix, enu_m, radius_m: float):
    """OFFSET_A [s] for a trial without wheel DOTs on clock B: a clock-A hub DOT's rolling speed
    against the GNSS speed (central differences of the fixes, on GNSS time). The rear hub's when
    there is one: the car is front-wheel drive, and the README measures the front wheels' spin
    leading the rear's by 11-32 ms (drive slip). Coarse: band-passed FFT correlation (+-SEARCH_S);
    fine: Pearson on the overlap. Returns (offset, spread of the DOTs' estimates, correlation of
    the one used, per-DOT offsets)."""
    dt = 1.0 / DOT_RATE_HZ
    speed = np.linalg.norm(np.gradient(enu_m[:, :2], t_fix, axis=0), axis=1)
    grid = np.arange(t_fix[0], t_fix[-1], dt)
    v = np.interp(grid, t_fix, speed)
    band_v = v - centred_moving_average(v, int(4.0 * DOT_RATE_HZ))
    estimates = {}
    for stem, (t, gyr) in hubs_a.items():
        roll = centred_moving_average(np.abs(gyr[:, 2]) * radius_m, int(0.2 * DOT_RATE_HZ))
        band = roll - centred_moving_average(roll, int(4.0 * DOT_RATE_HZ))
        coarse = grid[0] - t[0]
        lag, _ = _xcorr_lag(_on_grid(t + coarse, band, grid), band_v, dt, SEARCH_S)
        estimates[stem] = pearson_lag(t, roll, t_fix, speed, coarse + lag, half_width_s=FINE_SEARCH_S)
    use = "IMU2" if "IMU2" in estimates else next(iter(estimates))
    offsets = np.array([e[0] for e in estimates.values()])
    return estimates[use][0], float(np.ptp(offsets)), estimates[use][1], offsets.tolist()


def load_trial(
    folder: str | Path, use_radial: bool = False, test: bool = False, antenna_x_m: float | None = None
) -> Recording:
    """One WID trial folder -> a synchronised :class:`Recording` in the ENU frame (GNSS time). The
    reference point is the GNSS antenna (the ground truth is its track): every IMU's lever arm is
    measured from it, the antenna ``antenna_x_m`` ahead of the car's centre (default: the vehicle
    preset's ``rtk_lever_arm_m``; ``wmigraph.heading.fit_ahead_of_turn_point_m`` fits it on
    training trials: ``evaluation/wid_antenna.py``)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(folder, None, "no such trial folder")
    vehicle = load_preset("vehicles", "skoda_roomster")
    if antenna_x_m is None:
        antenna_x_m = float(vehicle["mounting"]["rtk_lever_arm_m"][0])
    if not np.isfinite(antenna_x_m):
        raise DataError(folder, "antenna_x_m", f"must be a finite distance [m], got {antenna_x_m!r}")
    from_antenna = np.array([antenna_x_m, 0.0, 0.0])
    g = vehicle["geometry"]
    geometry = VehicleGeometry(float(g["wheel_radius_m"]), float(g["wheelbase_m"]), float(g["track_m"]))
    t_rows, t_fix, enu, gyro_z, origin = read_gnss(folder / "GNSS.csv.gz")
    raw, defects, missing, dropped = {}, {}, [], {}
    for stem, (name, wheel, clock) in FILES.items():
        if stem.endswith("_radial") and not use_radial:
            continue
        path = folder / f"{stem}.csv.gz"
        if stem != "CAR" and not path.is_file():  # an incomplete trial: go on without that wheel DOT
            missing.append(path.name)
            continue
        try:
            t, acc, gyr, report = read_dot(path)
        except DataError as exc:
            if stem == "CAR":  # the chassis DOT carries clock B: nothing is usable without it
                raise
            dropped[name] = str(exc)  # a wheel DOT that cannot be used: go on without it (marked)
            continue
        raw[stem] = (name, wheel, clock, t, acc, gyr)
        if report["bad_samples"] or report["interpolated_samples"] or report["packet_counter_jumps"]:
            defects[stem] = report
    car = raw["CAR"]
    offset_b, corr_b, halves_b = estimate_clock_b(car[3], car[5][:, 2], t_rows, gyro_z)
    if corr_b < MIN_SYNC_CORRELATION or halves_b > MAX_HALF_DISAGREEMENT_S:
        raise DataError(
            folder / "CAR.csv.gz",
            "Gyr_Z",
            f"clock B sync not established (correlation {corr_b:.3f}, halves disagree by {halves_b * 1e3:.0f} ms)",
        )
    roll = {c: {} for c in "AB"}
    for stem in ("IMU1", "IMU2", "IMU3", "IMU4"):
        if stem in raw:
            name, wheel, clock, t, acc, gyr = raw[stem]
            roll[clock][wheel] = (t, np.abs(gyr[:, 2]))  # z is the spin axis; magnitude: sides differ in sign
    offset_a = spread_a = corr_a = sync_a = None
    pair_offsets = []
    clock_a = [stem for stem in raw if raw[stem][2] == "A"]
    problem = None
    if clock_a and not roll["A"]:
        problem = "clock A sync needs a hub DOT (IMU1 or IMU2) on that clock"
    elif clock_a:  # clock A's DOTs are there: synchronise them
        if roll["B"]:
            offset_a, spread_a, corr_a, pair_offsets = estimate_group_difference(roll["A"], roll["B"], offset_b)
            min_corr, sync_a = MIN_PAIR_CORRELATION, "wheel pairs across the clocks"
        else:  # no wheel DOT on clock B: the hubs' rolling speed against the GNSS speed
            hubs = {s: (raw[s][3], raw[s][5]) for s in ("IMU1", "IMU2") if s in raw}
            offset_a, spread_a, corr_a, pair_offsets = estimate_clock_a_from_speed(
                hubs, t_fix, enu, geometry.wheel_radius_m
            )
            min_corr, sync_a = MIN_SPEED_CORRELATION, "rolling speed against the GNSS speed"
        if spread_a > MAX_PAIR_SPREAD_S or corr_a < min_corr:
            problem = (
                f"clock A sync not established from {sync_a} (estimates spread {spread_a * 1e3:.0f} ms, "
                f"correlation {corr_a:.3f})"
            )
    if problem:  # the clock-A DOTs cannot be placed in time: go on without them (marked)
        for stem in clock_a:
            dropped[raw.pop(stem)[0]] = f"{folder / (stem + '.csv.gz')}: {problem}"
        offset_a = None
    offsets = {"A": offset_a, "B": offset_b}
    imus = {}
    for stem, (name, wheel, clock, t, acc, gyr) in raw.items():
        if wheel == "chassis":
            mount = Mounting(
                "chassis",
                tuple(float(v) for v in -from_antenna),
                None,
                0.0,
                tuple(np.deg2rad(vehicle["mounting"]["chassis_imu_rpy_deg"])),
            )
        else:
            lever = tuple(float(v) for v in geometry.hub_lever_arm_m(wheel) - from_antenna)
            radial, axis = _radial_offset(acc, gyr)
            mount = Mounting(wheel, lever, (0.0, 0.0, 1.0), radial, (0.0, 0.0, 0.0), axis)
        imus[name] = ImuStream(name, t + offsets[clock], acc, gyr, mount, DOT_RATE_HZ)
    # Regular 5 Hz ground truth from the fixes (each at the row where it first appeared).
    # Only epochs every (synchronised) IMU covers: a method cannot be asked where it has no data.
    t_first = max(t_fix[0], max(s.t_s[0] for s in imus.values()))
    t_last = min(t_fix[-1], min(s.t_s[-1] for s in imus.values()))
    t_gt = np.arange(np.ceil(t_first * GT_RATE_HZ), np.floor(t_last * GT_RATE_HZ) + 1) / GT_RATE_HZ
    pos = np.column_stack([np.interp(t_gt, t_fix, enu[:, i]) for i in range(3)])
    gt = GroundTruth(t_gt, pos, reference_heading(t_gt, pos[:, :2], t_rows, gyro_z, folder / "GNSS.csv.gz"))
    # The same fixes as GNSS input (what the outage protocol hands out); the file has no accuracy
    # column, so the sigmas are unknown (NaN: a graph estimates them from the track, which on the
    # noisy trials 04 and 06 is metres in places, centimetres elsewhere); the antenna is the
    # reference point.
    n_fix = len(t_fix)
    gnss = GnssFixes(t_fix.copy(), enu.copy(), np.full(n_fix, np.nan), np.full(n_fix, np.nan), np.zeros(3))
    return Recording(
        name=f"wid_{folder.name}",
        imus=imus,
        geometry=geometry,
        ground_truth=gt,
        split="test" if test else "train",
        meta={
            "source": "WID (ansfl/WID Datasets)",
            "trial": folder.name,
            "geodetic_origin": origin,
            "sync": {
                "offset_clock_b_s": offset_b,
                "offset_clock_a_s": offset_a,
                "clock_b_correlation": corr_b,
                "clock_b_halves_disagreement_s": halves_b,
                "clock_a_pair_offsets_s": pair_offsets,
                "clock_a_pair_spread_s": spread_a,
                "clock_a_min_correlation": corr_a,
                "clock_a_from": sync_a,
            },
            "defects": defects,
            "missing_files": missing,
            "dropped_imus": dropped,
            "gnss_fixes": int(len(t_fix)),
            "antenna_x_m": float(antenna_x_m),
            **graph_settings(vehicle),
        },
        gnss=gnss,
    )


def reference_heading(t_gt, xy, t_rows, gyro_z_radps, path) -> np.ndarray:
    """Heading [rad] at the GT epochs: the track's direction where it is fast enough, carried by the
    reference unit's yaw rate through slow parts (see the module docstring)."""
    yaw = heading_from_track(t_gt, xy, min_speed_mps=0.5)[0]
    speed = np.linalg.norm(np.gradient(xy, t_gt, axis=0), axis=1)
    good = np.flatnonzero(speed >= HEADING_SPEED_MPS)
    if not len(good):
        raise DataError(
            path, "Lat_GNSS/Long_GNSS", f"the track never reaches {HEADING_SPEED_MPS} m/s: no heading reference"
        )
    moving = t_gt[np.argmax(speed > 0.2)]
    rest = t_rows < max(moving - 1.0, t_rows[0] + 1.0)
    rate = gyro_z_radps - gyro_z_radps[rest].mean()
    turned = np.interp(t_gt, t_rows, cumulative_trapezoid(t_rows, rate))
    # Each slow epoch from the last fast one before it (the first fast one for the start).
    anchor = good[np.clip(np.searchsorted(good, np.arange(len(t_gt)), side="right") - 1, 0, None)]
    slow = speed < HEADING_SPEED_MPS
    out = yaw.copy()
    out[slow] = yaw[anchor[slow]] + turned[slow] - turned[anchor[slow]]
    return np.unwrap(out)


def _radial_offset(acc, gyr):
    """Distance [m] and sensor-frame direction (hub -> sensor) of a wheel DOT from the spin axis (z):
    the in-plane specific force is gravity (which averages out over turns) plus the constant
    centripetal -w^2 r u; least squares for the vector r u."""
    w2 = gyr[:, 2] ** 2
    fast = w2 > 25.0  # above 5 rad/s, where the centripetal term dominates
    if fast.sum() < 100:
        return 0.0, None
    ru = -(acc[fast, :2] * w2[fast, None]).sum(axis=0) / np.sum(w2[fast] ** 2)
    r = float(np.linalg.norm(ru))
    return r, (float(ru[0] / r), float(ru[1] / r), 0.0)


def list_trials(root: str | Path) -> list[Path]:
    root = Path(root)
    if (root / "GNSS.csv.gz").is_file():
        return [root]
    trials = sorted(p for p in root.iterdir() if p.is_dir() and (p / "GNSS.csv.gz").is_file()) if root.is_dir() else []
    if not trials:
        raise DataError(root, None, "no WID trial folders (with GNSS.csv.gz) found")
    return trials


def load_trials(root: str | Path, test_trials=()) -> list[Recording]:
    return [
        load_trial(p, test=p.name in test_trials or p.name.replace("trial", "") in test_trials)
        for p in list_trials(root)
    ]
