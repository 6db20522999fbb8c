"""Time-series helpers shared by the dataset adapters' clock synchronisation and the wheel IMU
clock alignment (:mod:`wmigraph.clocks`): a centred moving average, and the lag between two
signals by Pearson correlation."""

from __future__ import annotations

import numpy as np

from wmigraph.gaps import gap_intervals


def centred_moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over ``n`` samples, made odd (an even window would delay the signal by
    half a sample: 4 ms at 120 Hz, a bias in every offset estimated from it)."""
    n = int(n) | 1
    return np.convolve(x, np.ones(n) / n, mode="same")


def pearson_lag(t_a, a, t_b, b, lag0_s: float, half_width_s: float = 0.1, step_s: float = 0.001):
    """Lag L [s] near ``lag0_s`` maximising the Pearson correlation of a(t - L) with b(t) over their
    overlap (``a`` interpolated at b's times); sub-step by parabola. Returns (L, correlation).

    Why not the FFT correlation alone: for a slowly varying signal (a car's rolling rate) its peak
    is so broad that the shrinking overlap of the zero-padded (biased) estimate pulls it towards
    zero lag by tens of ms; Pearson on the overlap has no such pull.
    """
    lags = lag0_s + np.arange(-half_width_s, half_width_s + step_s / 2, step_s)
    inside = (t_b >= t_a[0] + lags[-1]) & (t_b <= t_a[-1] + lags[0])
    # Not where either stream has a gap (a dropout): interpolating across one is no data.
    for t, shift in ((t_a, lags), (t_b, np.zeros(1))):
        for g0, g1 in gap_intervals(t, float(np.median(np.diff(t)))):
            inside &= (t_b < g0 + shift.min()) | (t_b > g1 + shift.max())
    tb, bb = t_b[inside], b[inside]
    corr = np.array([np.corrcoef(np.interp(tb - lag, t_a, a), bb)[0, 1] for lag in lags])
    k = int(np.argmax(corr))
    lag = float(lags[k])
    if 0 < k < len(lags) - 1:
        denom = corr[k - 1] - 2 * corr[k] + corr[k + 1]
        if denom < 0:
            lag += 0.5 * step_s * (corr[k - 1] - corr[k + 1]) / denom
    return lag, float(corr[k])
