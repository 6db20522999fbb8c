"""Wheel IMU clocks against the chassis IMU's: offset and drift, detected from the data.

Each IMU of these rigs stamps its samples on its own clock (Xsens DOTs: a few ms apart at start,
tens of ppm apart in rate). Over minutes that is nothing; over hours it is not: at 30 ppm a wheel
IMU's samples are 0.2 s off the chassis IMU's after two hours, and in a turn at 0.5 rad/s its
heading is then 6 deg off the chassis gyro heading that the graph ties it to (0.02 rad sigma):
the two chains fight, the smoother needs more iterations and drifts.

Both IMUs see the vehicle's yaw rate: the chassis gyro about its body z axis, a wheel IMU in the
plane across its spin axis (the spin itself removed; what is left, the yaw and roll rates, turns
with the wheel, so its norm). Cross-correlated in overlapping segments (low-passed below the spin
frequency; segments without turns, or with a weak peak, skipped), the lags are fitted with a line
in time (a clock offset and a drift; robust to the odd wrong peak), and the wheel stream is
re-stamped on the chassis clock where the fitted offset anywhere reaches
``MIN_CORRECTED_OFFSET_S``: the offset at which the heading mismatch, at 1 rad/s of yaw rate,
reaches the graph's heading sigma (below it the correction is noise). The fit is kept in
``meta["clock_alignment"]`` whether applied or not.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from wmigraph.errors import DataError
from wmigraph.heading import chassis_imu
from wmigraph.inertial import R_b_s
from wmigraph.recording import ImuStream, Recording
from wmigraph.signals import centred_moving_average, pearson_lag

#: Signals resampled at this rate [Hz] for the correlation.
RATE_HZ = 50.0
#: Segment length and step [s].
SEGMENT_S, STEP_S = 120.0, 60.0
#: Moving-average low-pass [s]: longer than a wheel revolution at walking speeds (spin modulation), shorter than a turn's onset.
SMOOTH_S = 0.5
#: Lags searched: this far either side [s], plus 100 ppm of the recording's length (clock drift).
MAX_LAG_S = 0.25
#: A segment counts with a normalised correlation peak at least this, and a yaw-rate std at least this [rad/s].
MIN_PEAK, MIN_TURN_RADPS = 0.8, 0.05
#: Lines fitted to fewer segments than this are not trusted.
MIN_SEGMENTS = 4
#: Applied where the fitted offset reaches this [s] (0.02 rad heading sigma / 1 rad/s of yaw rate).
MIN_CORRECTED_OFFSET_S = 0.02


@dataclasses.dataclass(frozen=True)
class ClockFit:
    """A wheel IMU's stamps t [s] map to the chassis clock as t + offset_s + 1e-6 drift_ppm (t - t0_s);
    ``segments``: how many 120 s segments the line rests on, ``residual_ms``: their RMS about it."""

    offset_s: float
    drift_ppm: float
    t0_s: float
    segments: int
    residual_ms: float

    def lag_s(self, t_s: np.ndarray) -> np.ndarray:
        return self.offset_s + 1e-6 * self.drift_ppm * (np.asarray(t_s) - self.t0_s)

    def to_dict(self) -> dict:
        return {k: float(v) if k != "segments" else int(v) for k, v in dataclasses.asdict(self).items()}


def _yaw_rate_signals(rec: Recording, wheel: ImuStream):
    """(grid times [s], chassis |yaw rate|, wheel |rate across its spin axis|), both low-passed."""
    ref = chassis_imu(rec)
    t0, t1 = max(ref.t_s[0], wheel.t_s[0]), min(ref.t_s[-1], wheel.t_s[-1])
    if t1 - t0 < SEGMENT_S:
        return None
    grid = np.arange(t0, t1, 1.0 / RATE_HZ)
    yaw = np.abs((ref.gyr_radps @ R_b_s(ref).T)[:, 2])
    axis = np.asarray(wheel.mounting.spin_axis_sensor, float)
    across = np.linalg.norm(wheel.gyr_radps - np.outer(wheel.gyr_radps @ axis, axis), axis=1)
    n = int(round(SMOOTH_S * RATE_HZ))
    return (
        grid,
        centred_moving_average(np.interp(grid, ref.t_s, yaw), n),
        centred_moving_average(np.interp(grid, wheel.t_s, across), n),
    )


def fit_clock(rec: Recording, wheel: ImuStream) -> ClockFit | None:
    """The wheel IMU's clock against the chassis IMU's, or None where too few segments agree."""
    sig = _yaw_rate_signals(rec, wheel)
    if sig is None:
        return None
    grid, c, w = sig
    dt = 1.0 / RATE_HZ
    half_width_s = np.ceil((MAX_LAG_S + 1e-4 * (grid[-1] - grid[0])) * RATE_HZ) * dt
    seg, step = int(SEGMENT_S * RATE_HZ), int(STEP_S * RATE_HZ)
    ts, lags = [], []
    for a in range(0, len(grid) - seg + 1, step):
        sl = slice(a, a + seg)
        if not (np.all(np.isfinite(c[sl])) and np.all(np.isfinite(w[sl]))) or c[sl].std() < MIN_TURN_RADPS:
            continue
        # pearson_lag's L: c(t - L) matches w(t), so the wheel's stamps are -L behind the chassis's.
        L, peak = pearson_lag(grid[sl], c[sl], grid[sl], w[sl], 0.0, half_width_s=half_width_s, step_s=dt)
        if peak >= MIN_PEAK and abs(L) < half_width_s - 0.25 * dt:  # a peak at the search's edge is no peak
            ts.append(grid[a + seg // 2])
            lags.append(-L)
    if len(ts) < MIN_SEGMENTS:
        return None
    ts, lags = np.array(ts), np.array(lags)
    t0 = float(grid[0])
    keep = np.ones(len(ts), bool)
    for _ in range(3):  # a line, refitted without the segments far from it (a wrong peak)
        A = np.column_stack([np.ones(keep.sum()), ts[keep] - t0])
        coef = np.linalg.lstsq(A, lags[keep], rcond=None)[0]
        res = lags - (coef[0] + coef[1] * (ts - t0))
        mad = np.median(np.abs(res[keep])) * 1.4826
        new = np.abs(res) <= max(3 * mad, 2.0 / RATE_HZ)
        if new.sum() < MIN_SEGMENTS or np.array_equal(new, keep):
            break
        keep = new
    rms = float(np.sqrt(np.mean(res[keep] ** 2)))
    return ClockFit(float(coef[0]), float(coef[1] * 1e6), t0, int(keep.sum()), 1e3 * rms)


def _restamped(s: ImuStream, lag_s: np.ndarray) -> ImuStream:
    """``s`` at its stamps + ``lag_s``. Moved, the stream ends up to the lag short of the span it
    had (what the recording's epochs were cut to); over that sliver (0.4 s after two hours at 60
    ppm) its first or last sample is repeated at the old stamps, so that every method still finds
    the span covered."""
    t = s.t_s + lag_s
    head, tail = s.t_s[s.t_s < t[0]], s.t_s[s.t_s > t[-1]]
    idx = np.concatenate([np.zeros(len(head), int), np.arange(len(t)), np.full(len(tail), len(t) - 1)])
    return ImuStream(s.name, np.concatenate([head, t, tail]), s.acc_mps2[idx], s.gyr_radps[idx], s.mounting, s.rate_hz)


def align_clocks(rec: Recording) -> Recording:
    """``rec`` with each wheel IMU re-stamped on the chassis clock where its fitted offset reaches
    ``MIN_CORRECTED_OFFSET_S`` (the fits in ``meta["clock_alignment"]``); ``rec`` itself where no
    stream moves. A recording without a chassis IMU is returned as it is."""
    try:
        chassis_imu(rec)
    except DataError:  # no chassis IMU: nothing to align against
        return rec
    report, imus = {}, dict(rec.imus)
    for name, s in rec.wheel_imus.items():
        try:
            fit = fit_clock(rec, s)
        except (ValueError, np.linalg.LinAlgError) as exc:  # a stream the fit cannot read: kept as it is
            report[name] = {"applied": False, "reason": f"no fit: {exc}"}
            continue
        if fit is None:
            report[name] = {"applied": False, "reason": "too few segments with turns agree"}
            continue
        lag = fit.lag_s(s.t_s)
        applied = bool(np.max(np.abs(lag)) >= MIN_CORRECTED_OFFSET_S)
        report[name] = {**fit.to_dict(), "largest_offset_s": float(np.max(np.abs(lag))), "applied": applied}
        if applied:
            imus[name] = _restamped(s, lag)
    meta = {**rec.meta, "clock_alignment": report}
    if all(imus[n] is rec.imus[n] for n in imus):
        return dataclasses.replace(rec, meta=meta)
    return dataclasses.replace(rec, imus=imus, meta=meta, derived={})
