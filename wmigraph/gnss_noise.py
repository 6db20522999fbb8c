"""A GNSS track's own noise, for fixes whose file gives no accuracy (``sigma_h_m`` NaN).

A receiver that reports no sigma (the WID car's GNSS.csv, a ``NavSatFix`` with an unknown
covariance) still shows its white noise in the track: over a few fixes a vehicle's path is a cubic
in time (the car's snap moves a cubic through 9 fixes at 5 Hz by well under a millimetre), so how
far each fix sits from the cubic through its neighbours is the receiver's. Each fix's
standardised residual (``e / sqrt(1 - h)``, h its leverage: unbiased for white noise whatever the
spacing) is pooled over ``POOL_S`` into a per-fix sigma, so that an episode of noisy fixes (the WID
trials 04 and 06: metres where the others are centimetres) gets its own. Only the white part is
observable this way; what a graph makes of it (its Gauss-Markov share) is the graph's business.
"""

from __future__ import annotations

import numpy as np

#: Neighbours on each side of a fix (centred), or before it (causal: 2 x this). A cubic through 9
#: fixes leaves 5 degrees of freedom.
NEIGHBOURS = 4
#: A window spanning more than this many times the track's median span for as many fixes holds
#: a dropout: it gives no residual (the path over it is no cubic). The median is over the whole
#: track's times, the one thing a causal figure takes from later fixes (their times, not positions).
MAX_SPAN_FACTOR = 2.0
#: Pooling span [s]: as long as a multipath episode lasts (the simulator draws 1-5 s), so that an
#: episode gets its own sigma and one bad fix does not lend its size to a whole recording.
POOL_S = 5.0


def _standardised_residuals(t_s: np.ndarray, pos_m: np.ndarray, causal: bool) -> np.ndarray:
    """(N, D) each fix's residual from the cubic through its window over sqrt(1 - leverage); NaN
    where the window does not fit in the recording or holds a dropout (MAX_SPAN_FACTOR)."""
    n, d = pos_m.shape
    m = NEIGHBOURS
    offsets = np.arange(-2 * m, 1) if causal else np.arange(-m, m + 1)
    at = int(np.flatnonzero(offsets == 0)[0])  # the fix's place in its window
    out = np.full((n, d), np.nan)
    centres = np.arange(-offsets[0], n - offsets[-1])
    if len(centres) == 0:
        return out
    idx = centres[:, None] + offsets[None, :]  # (W, w)
    tw = t_s[idx]
    span = tw[:, -1] - tw[:, 0]
    ok = span <= MAX_SPAN_FACTOR * np.median(span)
    centres, idx, tw, span = centres[ok], idx[ok], tw[ok], span[ok]
    if len(centres) == 0:
        return out
    tau = (tw - t_s[centres][:, None]) / np.maximum(span, 1e-9)[:, None]  # scaled: a well-conditioned basis
    A = np.stack([np.ones_like(tau), tau, tau**2, tau**3], axis=-1)  # (W, w, 4)
    Q, _ = np.linalg.qr(A)  # (W, w, 4)
    y = pos_m[idx]  # (W, w, D)
    fitted = Q @ np.einsum("wkj,wkd->wjd", Q, y)  # Q Q^T y
    h = np.einsum("wj,wj->w", Q[:, at, :], Q[:, at, :])
    res = (y[:, at, :] - fitted[:, at, :]) / np.sqrt(np.maximum(1.0 - h, 1e-6))[:, None]
    out[centres] = res
    return out


def _pooled_rms(t_s: np.ndarray, r2: np.ndarray, causal: bool) -> np.ndarray:
    """(N,) sqrt of the mean of r2 (NaN ignored) over each fix's pooling span; NaN where none."""
    valid = np.isfinite(r2)
    cs = np.concatenate([[0.0], np.cumsum(np.where(valid, r2, 0.0))])
    cn = np.concatenate([[0], np.cumsum(valid)])
    if causal:
        lo = np.searchsorted(t_s, t_s - POOL_S, side="left")
        hi = np.arange(1, len(t_s) + 1)
    else:
        lo = np.searchsorted(t_s, t_s - POOL_S / 2, side="left")
        hi = np.searchsorted(t_s, t_s + POOL_S / 2, side="right")
    count = cn[hi] - cn[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.sqrt((cs[hi] - cs[lo]) / np.maximum(count, 1)), np.nan)


def _fill(sigma: np.ndarray, causal: bool) -> np.ndarray:
    """Fixes with no estimate in their span (the first of a recording, either side of a dropout):
    the last estimate before them, or the first after where none is before (causal: the first
    fixes of a recording look that far ahead, at most 2 x NEIGHBOURS fixes); all NaN stays NaN."""
    ok = np.flatnonzero(np.isfinite(sigma))
    if len(ok) == 0:
        return sigma
    prev = np.searchsorted(ok, np.arange(len(sigma)), side="right") - 1
    filled = np.where(prev >= 0, sigma[ok[np.maximum(prev, 0)]], sigma[ok[0]])
    if not causal:  # the nearer of the two neighbours' estimates
        nxt = np.minimum(prev + 1, len(ok) - 1)
        t_idx = np.arange(len(sigma))
        take_next = (prev < 0) | ((ok[nxt] - t_idx) < (t_idx - ok[np.maximum(prev, 0)]))
        filled = np.where(take_next, sigma[ok[nxt]], filled)
    return np.where(np.isfinite(sigma), sigma, filled)


def white_sigma_m(t_s, pos_n_m, causal: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per fix, the white noise of the track [m]: (horizontal, per axis; vertical), each (N,).

    t_s: (N,) fix times [s], increasing; pos_n_m: (N, 3) ENU [m]. ``causal``: fix i's figure uses
    fixes up to i only (an online graph's), else the fixes around it. All NaN when the track has
    fewer fixes than one window."""
    t = np.asarray(t_s, float)
    p = np.asarray(pos_n_m, float)
    r = _standardised_residuals(t, p, causal)
    h = _fill(_pooled_rms(t, 0.5 * (r[:, 0] ** 2 + r[:, 1] ** 2), causal), causal)
    v = _fill(_pooled_rms(t, r[:, 2] ** 2, causal), causal)
    return h, v
