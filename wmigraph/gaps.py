"""Defective IMU samples and dropouts: repaired where a few samples are missing, kept as gaps where
more are, so that a recording with a dropout in one stream is still used (house rule: mark, don't
refuse, what is still usable).

A stream's gap is a stretch of time without samples, longer than ``MAX_INTERPOLATED_SAMPLES``
sample intervals; shorter holes are filled by linear interpolation. An :class:`ImuStream` with a
gap simply has a jump in its ``t_s`` (``gaps_of`` lists them); every method asks
:func:`covered` whether a stream has data over an interval before it uses it there.
"""

from __future__ import annotations

import numpy as np

from wmigraph.recording import ImuStream

#: Holes up to this many missing samples are interpolated (50 ms at 120 Hz); longer ones are gaps.
MAX_INTERPOLATED_SAMPLES = 6
#: Full-scale range of the MEMS IMUs these datasets use (Xsens DOT: 2000 deg/s, 16 g): a sample at
#: it, repeated, is clipped.
GYRO_RANGE_RADPS = np.deg2rad(2000.0)
ACC_RANGE_MPS2 = 16 * 9.80665
#: Samples identical on all six axes for this many in a row are a stuck sensor, not data.
STUCK_RUN_SAMPLES = 5
#: A stream with less than this much data left after repair is dropped (marked) from its recording.
MIN_USABLE_S = 2.0


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index runs [a, b) where ``mask`` is True."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def bad_sample_mask(t_s: np.ndarray, acc_mps2: np.ndarray, gyr_radps: np.ndarray) -> tuple[np.ndarray, dict]:
    """(N,) True for samples not to use, and the count per cause: non-finite values or time,
    a time not after every earlier one (duplicated or backwards timestamps), clipped (at the
    sensor's range, two or more in a row), stuck (all axes repeated)."""
    finite = np.isfinite(t_s) & np.isfinite(acc_mps2).all(axis=1) & np.isfinite(gyr_radps).all(axis=1)
    t = np.where(np.isfinite(t_s), t_s, -np.inf)
    earlier_max = np.maximum.accumulate(np.concatenate([[-np.inf], t[:-1]]))
    not_after = finite & (t <= earlier_max)
    clip = (np.abs(gyr_radps) >= 0.999 * GYRO_RANGE_RADPS).any(axis=1) | (
        np.abs(acc_mps2) >= 0.999 * ACC_RANGE_MPS2
    ).any(axis=1)
    clipped = np.zeros(len(t_s), bool)
    for a, b in true_runs(clip):
        if b - a >= 2:
            clipped[a:b] = True
    x = np.column_stack([acc_mps2, gyr_radps])
    with np.errstate(invalid="ignore"):  # inf - inf: those rows are non-finite already
        same = np.concatenate([[False], (np.diff(x, axis=0) == 0).all(axis=1)])
    stuck = np.zeros(len(t_s), bool)
    for a, b in true_runs(same):
        if b - a + 1 >= STUCK_RUN_SAMPLES:
            stuck[a - 1 : b] = True
    bad = ~finite | not_after | clipped | stuck
    return bad, {
        "non_finite": int((~finite).sum()),
        "time_not_increasing": int(not_after.sum()),
        "clipped": int(clipped.sum()),
        "stuck": int((stuck & finite).sum()),
    }


def fill_short_holes(
    slot: np.ndarray, t_s: np.ndarray, values: list[np.ndarray], max_fill: int = MAX_INTERPOLATED_SAMPLES
):
    """Kept samples at integer sample ``slot``s (strictly increasing): holes of up to ``max_fill``
    missing slots filled by linear interpolation (time too); longer holes stay. Returns (times,
    values, filled count, gaps as (first missing slot, count) pairs)."""
    steps = np.diff(slot)
    fill = np.flatnonzero((steps > 1) & (steps <= max_fill + 1))
    gaps = [(int(slot[i] + 1), int(steps[i] - 1)) for i in np.flatnonzero(steps > max_fill + 1)]
    full = np.concatenate([slot] + [np.arange(slot[i] + 1, slot[i + 1]) for i in fill]) if len(fill) else slot
    full = np.sort(full)
    t = np.interp(full, slot, t_s)
    out = [np.column_stack([np.interp(full, slot, v[:, i]) for i in range(v.shape[1])]) for v in values]
    return t, out, int(len(full) - len(slot)), gaps


def slots_from_times(t_s: np.ndarray, rate_hz: float) -> np.ndarray:
    """Integer sample index of each (increasing) time, from the rounded steps between them (robust
    to clock drift over hours, which rounding t / dt would not be)."""
    return np.concatenate([[0], np.cumsum(np.maximum(1, np.round(np.diff(t_s) * rate_hz)).astype(np.int64))])


def gap_intervals(t_s: np.ndarray, dt_s: float) -> np.ndarray:
    """(G, 2) [s]: the last sample before and the first after each gap of samples at ``t_s``
    nominally ``dt_s`` apart (a hole longer than ``MAX_INTERPOLATED_SAMPLES`` samples)."""
    at = np.flatnonzero(np.diff(t_s) > (MAX_INTERPOLATED_SAMPLES + 1.5) * dt_s)
    return np.column_stack([t_s[at], t_s[at + 1]]) if len(at) else np.zeros((0, 2))


def gaps_of(imu: ImuStream) -> np.ndarray:
    """(G, 2) [s]: the last sample before and the first after each gap of ``imu``."""
    return gap_intervals(imu.t_s, 1.0 / imu.rate_hz)


def covered(imu: ImuStream, t0_s, t1_s) -> np.ndarray:
    """True where ``imu`` has data over the whole of [t0, t1] (element-wise): inside its span, no
    gap overlapping."""
    t0, t1 = np.broadcast_arrays(np.asarray(t0_s, float), np.asarray(t1_s, float))
    slack = 1.5 / imu.rate_hz
    ok = (t0 >= imu.t_s[0] - slack) & (t1 <= imu.t_s[-1] + slack)
    for a, b in gaps_of(imu):
        ok &= (t1 <= a) | (t0 >= b)
    return ok


def mean_where_covered(values: np.ndarray, has: np.ndarray) -> np.ndarray:
    """Mean over axis 0 (one row per stream) of the streams that have data (``has``, same shape);
    where none has, the plain mean (the streams bridged across their gaps)."""
    n = has.sum(axis=0)
    return np.where(n > 0, np.sum(np.where(has, values, 0.0), axis=0) / np.maximum(n, 1), values.mean(axis=0))


def gap_summary(imu: ImuStream) -> dict:
    g = gaps_of(imu)
    lengths = g[:, 1] - g[:, 0] if len(g) else np.zeros(0)
    return {
        "gaps": int(len(g)),
        "gap_total_s": round(float(lengths.sum()), 3),
        "largest_gap_s": round(float(lengths.max()), 3) if len(g) else 0.0,
        "gaps_s": [[round(float(a), 3), round(float(b), 3)] for a, b in g],
    }
