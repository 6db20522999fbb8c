"""Rest (standstill) intervals found in the IMU data itself, and the gyro biases they give.

A recording need not start at rest, and a rest can come anywhere (a parked car idling for a
minute, a stop at a junction). Every method takes its gyro biases from here: one implementation.

Detection, for a vehicle with wheel IMUs (times on the recording's common clock):

1. **Candidates, bias-free.** Each wheel IMU's accelerometer sees gravity in the wheel plane; while
   the wheel turns, that direction turns with it (at the spin rate), whatever the gyro bias. A
   moment is a candidate rest when, for every wheel IMU, the direction (0.25 s average, which
   also suppresses engine vibration) turns by less than ``GRAVITY_TURN_MAX_RADPS`` over a centred
   ``WINDOW_S`` window. A creeping car (0.07 m/s on a 0.29 m wheel: 14 deg/s) is far above it.
2. **Edges from the gyros.** In each candidate's core, each wheel's spin-axis gyro gives its bias
   and its noise; the rest is the run of samples around the core where every wheel's bias-free,
   0.1 s-averaged spin rate stays below 6 noise sigmas (at least ``SPIN_FLOOR_RADPS``), which moves
   the edges to within a few samples of the true start and stop of rolling.

A wheel IMU in a gap of its stream (:mod:`wmigraph.gaps`) is left out there; the others decide.
Without wheel IMUs the chassis IMUs alone decide: every axis of their body-frame mean has a spread over
``CHASSIS_WINDOW_S`` below ``CHASSIS_GYR_STD_RADPS`` / ``CHASSIS_ACC_STD_MPS2``.

Biases: every IMU's gyro is averaged over ``BIAS_BIN_S`` bins of each rest (less ``BIAS_EDGE_S`` at
each end), each with the variance of its mean; a Kalman (RTS) smoother of the bias as a random
walk, its density the most likely for these bins, joins them (a stationary bias comes out as the
bins' weighted mean, their noise averaged away; a wandering one is followed from stop to stop),
on top of a first-order warm-up curve where the BIC prefers one (:func:`smoothed_bias`).
With no rest in a recording the biases are zero and ``Rests.note`` says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmigraph.gaps import covered, true_runs
from wmigraph.inertial import mean_body_stream, same_clock
from wmigraph.recording import ImuStream, Recording

WINDOW_S = 1.0
GRAVITY_AVERAGE_S = 0.25
GRAVITY_TURN_MAX_RADPS = np.deg2rad(2.0)
SPIN_AVERAGE_S = 0.1
SPIN_SIGMAS = 6.0
SPIN_FLOOR_RADPS = 0.003
HOLE_S = 0.2  # quiet runs interrupted for less than this are one rest (a vibration spike)
REST_MIN_S = 1.0
BIAS_BIN_S = 4.0
BIAS_EDGE_S = 0.25
#: Warm-up time constants [s] the bias model tries (a first-order thermal response after power-on).
WARMUP_TAU_S = (30.0, 60.0, 120.0, 240.0, 480.0)
#: Random-walk densities [(rad/s)^2 / s] among which the bias smoother picks the most likely
#: (1e-14: 0.0004 deg/s in an hour, a bias that does not move; 1e-7: 0.13 deg/s in a minute, a warm-up).
DRIFT_Q_GRID = tuple(10.0 ** np.arange(-14.0, -6.5, 0.5))
PRIOR_BIAS_RADPS = np.deg2rad(5.0)  # diffuse start of the smoother (DOT turn-on biases: up to 4 deg/s)
#: Chassis IMUs alone: every axis's spread over 0.2 s below these (DOT noise at rest ~0.001 rad/s
#: and ~0.01 m/s^2; a moving car's vibration is far above; measured on the MoRPINet RC car).
CHASSIS_WINDOW_S = 0.2
CHASSIS_GYR_STD_RADPS = 0.005
CHASSIS_ACC_STD_MPS2 = 0.05
GRID_HZ = 100.0


@dataclass(frozen=True)
class Rests:
    """Rest intervals of one recording: ``intervals_s`` (R, 2) start and end times [s]; ``source``:
    what decided (``wheels``, ``chassis``, ``none``); ``note``: why there are none, when so."""

    intervals_s: np.ndarray
    source: str
    note: str = ""

    def mask(self, t_s: np.ndarray) -> np.ndarray:
        """True where ``t_s`` lies inside a rest."""
        t = np.asarray(t_s, float)
        out = np.zeros(t.shape, bool)
        for a, b in self.intervals_s:
            out |= (t >= a) & (t <= b)
        return out

    def interval_mask(self, t_s: np.ndarray) -> np.ndarray:
        """(len(t_s) - 1,) True where consecutive times ``t_s[j], t_s[j + 1]`` lie in one rest."""
        t = np.asarray(t_s, float)
        out = np.zeros(max(len(t) - 1, 0), bool)
        for a, b in self.intervals_s:
            inside = (t >= a) & (t <= b)
            out |= inside[:-1] & inside[1:]
        return out

    @property
    def total_s(self) -> float:
        return float(np.sum(self.intervals_s[:, 1] - self.intervals_s[:, 0])) if len(self.intervals_s) else 0.0

    def summary(self) -> dict:
        return {
            "count": int(len(self.intervals_s)),
            "total_s": round(self.total_s, 2),
            "source": self.source,
            **({"note": self.note} if self.note else {}),
            "intervals_s": [[round(float(a), 2), round(float(b), 2)] for a, b in self.intervals_s],
        }


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over an odd number of samples (edges: shorter windows)."""
    n = max(1, int(n) | 1)
    if x.ndim == 1:
        x = x[:, None]
        squeeze = True
    else:
        squeeze = False
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    h = n // 2
    i = np.arange(len(x))
    lo, hi = np.maximum(i - h, 0), np.minimum(i + h + 1, len(x))
    out = (c[hi] - c[lo]) / (hi - lo)[:, None]
    return out[:, 0] if squeeze else out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive index runs [a, b] where ``mask`` is True."""
    return [(a, b - 1) for a, b in true_runs(mask)]


def _close_holes(mask: np.ndarray, n: int) -> np.ndarray:
    out = mask.copy()
    for a, b in _runs(~mask):
        if b - a + 1 < n and a > 0 and b < len(mask) - 1:
            out[a : b + 1] = True
    return out


def _plane_basis(axis: np.ndarray) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(axis, e1)])


def gravity_turn_radps(imu: ImuStream, grid_s: np.ndarray) -> np.ndarray:
    """How fast gravity's direction turns in a wheel IMU's plane [rad/s], over a centred window, on
    ``grid_s`` (bias-free: the accelerometer only)."""
    f = imu.acc_mps2 @ _plane_basis(np.asarray(imu.mounting.spin_axis_sensor, float)).T
    f = _moving_average(f, round(GRAVITY_AVERAGE_S * imu.rate_hz))
    angle = np.unwrap(np.arctan2(f[:, 1], f[:, 0]))
    half = 0.5 * WINDOW_S
    ahead = np.interp(grid_s + half, imu.t_s, angle)
    behind = np.interp(grid_s - half, imu.t_s, angle)
    return np.abs(ahead - behind) / WINDOW_S


def _spin_radps(imu: ImuStream) -> np.ndarray:
    raw = imu.gyr_radps @ np.asarray(imu.mounting.spin_axis_sensor, float)
    return _moving_average(raw, round(SPIN_AVERAGE_S * imu.rate_hz))


def _span(rec: Recording) -> tuple[float, float]:
    return max(s.t_s[0] for s in rec.imus.values()), min(s.t_s[-1] for s in rec.imus.values())


def detect_rests(rec: Recording, grid_origin_s: float | None = None, span_s: tuple | None = None) -> Rests:
    """Every rest of ``rec`` (see the module docstring). ``grid_origin_s``: the decision grid's
    origin (default: the streams' common start); a streaming caller that sees a recording piece by
    piece passes the whole stream's so that every piece decides on the same grid points.
    ``span_s``: the times to decide (default: where every stream has data); a stream that ends
    before it has no say after its end, as over a gap."""
    t0, t1 = _span(rec) if span_s is None else span_s
    if t1 - t0 < REST_MIN_S:
        return Rests(np.zeros((0, 2)), "none", "the IMU streams overlap for less than a second")
    origin = t0 if grid_origin_s is None else float(grid_origin_s)
    grid = origin + np.arange(np.ceil((t0 - origin) * GRID_HZ - 1e-6), np.ceil((t1 - origin) * GRID_HZ - 1e-6)) * (
        1.0 / GRID_HZ
    )
    wheels = list(rec.wheel_imus.values())
    if wheels:
        # A wheel in a gap of its stream has no say there; where no wheel has data, no rest.
        half = 0.5 * WINDOW_S
        lo, hi = np.maximum(grid - half, t0), np.minimum(grid + half, t1)  # the window, inside the span
        has = [covered(imu, lo, hi) for imu in wheels]
        candidate = np.any(has, axis=0)
        for imu, h in zip(wheels, has):
            candidate &= (gravity_turn_radps(imu, grid) < GRAVITY_TURN_MAX_RADPS) | ~h
        spins = [np.interp(grid, imu.t_s, _spin_radps(imu)) for imu in wheels]
        intervals = []
        edge = round(0.5 * WINDOW_S * GRID_HZ)
        for a, b in _runs(candidate):
            # The core: the candidate without the window's half-width at each end (where the
            # window may already see the motion begin), when the candidate is long enough.
            ca, cb = (a + edge, b - edge) if b - a > 4 * edge else (a, b)
            quiet = np.any([h[ca : cb + 1].any() for h in has]) & np.any(has, axis=0)
            for s, h in zip(spins, has):
                if not h[ca : cb + 1].any():
                    continue
                core = s[ca : cb + 1][h[ca : cb + 1]]
                bias = np.median(core)
                sigma = 1.4826 * np.median(np.abs(core - bias))
                quiet &= (np.abs(s - bias) < max(SPIN_SIGMAS * sigma, SPIN_FLOOR_RADPS)) | ~h
            quiet = _close_holes(quiet, round(HOLE_S * GRID_HZ))
            quiet[ca : cb + 1] = True
            mid = (ca + cb) // 2
            for ra, rb in _runs(quiet):
                if ra <= mid <= rb:
                    intervals.append((grid[ra], grid[rb]))
                    break
        source = "wheels"
    else:
        chassis = [s for s in rec.imus.values() if not s.mounting.is_wheel]
        if not chassis:
            return Rests(np.zeros((0, 2)), "none", "no IMU to detect rests from")
        # The body-frame mean of the chassis IMUs on the first one's clock (their noise averages
        # down), as the chassis graph integrates it.
        imu = mean_body_stream(same_clock(chassis[0], chassis))
        n = round(CHASSIS_WINDOW_S * imu.rate_hz)
        quiet_s = np.ones(len(imu), bool)
        for x, lim in ((imu.gyr_radps, CHASSIS_GYR_STD_RADPS), (imu.acc_mps2, CHASSIS_ACC_STD_MPS2)):
            var = _moving_average(x**2, n) - _moving_average(x, n) ** 2
            quiet_s &= np.sqrt(np.maximum(var, 0.0)).max(axis=1) < lim
        quiet = np.interp(grid, imu.t_s, quiet_s.astype(float)) > 0.5
        intervals = [(grid[a], grid[b]) for a, b in _runs(quiet)]
        source = "chassis"
    merged: list[list[float]] = []
    for a, b in sorted(intervals):
        if merged and a <= merged[-1][1] + 1.0 / GRID_HZ:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    keep = np.array([iv for iv in merged if iv[1] - iv[0] >= REST_MIN_S], float).reshape(-1, 2)
    note = "" if len(keep) else "no rest found: gyro biases left uncalibrated (zero)"
    return Rests(keep, source if len(keep) else "none", note)


def rests_of(rec: Recording) -> Rests:
    """:func:`detect_rests`, once per recording (kept in ``rec.derived``)."""
    if "rests" not in rec.derived:
        rec.derived["rests"] = detect_rests(rec)
    return rec.derived["rests"]


def rest_bins(imu: ImuStream, a_s: float, b_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One rest's bins of ``imu``'s gyro: (centre times [s], mean rates [rad/s], variances of the
    means [(rad/s)^2]), ``BIAS_BIN_S`` long, the rest's edges left out."""
    # Not the edges: where rolling starts or ends, the detector is least sure (a few samples of
    # slow rolling in a bin bias its mean; a strapdown's de-spin angle is that sensitive).
    a, b = a_s + BIAS_EDGE_S, b_s - BIAS_EDGE_S
    n = max(1, int((b - a) // BIAS_BIN_S))
    edges = np.linspace(a, b, n + 1)
    times, values, variances = [], [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = (imu.t_s >= lo) & (imu.t_s <= hi)
        if inside.sum() >= 3:
            x = imu.gyr_radps[inside]
            times.append(0.5 * (lo + hi))
            values.append(x.mean(axis=0))
            variances.append(np.maximum(x.var(axis=0, ddof=1), 1e-14) / len(x))
    return np.array(times, float), np.array(values, float).reshape(-1, 3), np.array(variances, float).reshape(-1, 3)


def nodes_of_bins(bins: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bias nodes (times, biases, variances) of the rests' :func:`rest_bins`: each bin's mean
    rate, and how far apart neighbouring bins of one rest are (half their mean squared difference,
    pooled over the rests: an engine's vibration is not white noise, so the samples' variance / n
    would misstate it), or the samples' variance / n where no rest has two bins."""
    times = np.concatenate([b[0] for b in bins]) if bins else np.zeros(0)
    values = np.concatenate([b[1] for b in bins]) if bins else np.zeros((0, 3))
    variances = np.concatenate([b[2] for b in bins]) if bins else np.zeros((0, 3))
    diffs = [np.diff(b[1], axis=0) for b in bins if len(b[1]) >= 2]
    if diffs:
        pooled = 0.5 * np.mean(np.concatenate(diffs) ** 2, axis=0)
        variances = np.broadcast_to(np.maximum(pooled, 1e-16), values.shape).copy()
    return times, values, variances


def bias_nodes(imu: ImuStream, rests: Rests) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times [s], gyro biases [rad/s, sensor frame], their variances [(rad/s)^2]) at the centres
    of each rest's bins (:func:`rest_bins`, :func:`nodes_of_bins`)."""
    return nodes_of_bins([rest_bins(imu, a, b) for a, b in rests.intervals_s])


def _rw_smoother(t: np.ndarray, z: np.ndarray, r: np.ndarray, q: float):
    """Rauch-Tung-Striebel smoother of one bias axis as a random walk of density ``q``
    [(rad/s)^2 / s], measured at ``t`` as ``z`` with variances ``r``. Returns (smoothed bias at
    ``t``, log-likelihood of the measurements)."""
    n = len(t)
    xf, pf, xp, pp = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    x, P, loglik = z[0], PRIOR_BIAS_RADPS**2, 0.0
    for k in range(n):
        if k:
            P = P + q * (t[k] - t[k - 1])
        xp[k], pp[k] = x, P
        s = P + r[k]
        loglik -= 0.5 * (np.log(2.0 * np.pi * s) + (z[k] - x) ** 2 / s)
        gain = P / s
        x, P = x + gain * (z[k] - x), (1.0 - gain) * P
        xf[k], pf[k] = x, P
    xs = xf.copy()
    for k in range(n - 2, -1, -1):
        xs[k] = xf[k] + pf[k] / pp[k + 1] * (xs[k + 1] - xp[k + 1])
    return xs, loglik


def _best_rw(t, z, r):
    """The most likely random-walk density of ``DRIFT_Q_GRID``: (smoothed values, log-likelihood)."""
    return max((_rw_smoother(t, z, r, q) for q in DRIFT_Q_GRID), key=lambda f: f[1])


def smoothed_bias(t: np.ndarray, z: np.ndarray, r: np.ndarray, t0_s: float):
    """One axis's bias from the rests' bins (a function of time). Two models, the one with the
    lower BIC wins:

    - a random walk (RTS smoother, its density the most likely one of ``DRIFT_Q_GRID``): a
      stationary bias comes out as the bins' weighted mean, a wandering one follows the bins;
      linear between bins (a random walk's expected value), held outside them;
    - the same on top of a first-order warm-up ``c exp(-(t - t0) / tau)`` (``tau`` of
      ``WARMUP_TAU_S``; two more parameters): what a sensor warming up after power-on does, which
      the first rest's bins show and which then carries through the motion after it.
    """
    n = len(t)
    xs, ll = _best_rw(t, z, r)
    best = (np.log(n) * 1 - 2.0 * ll, None, xs)
    if n >= 4:
        for tau in WARMUP_TAU_S:
            shape = np.exp(-(t - t0_s) / tau)
            A = np.column_stack([np.ones(n), shape]) / np.sqrt(r)[:, None]
            c = np.linalg.lstsq(A, z / np.sqrt(r), rcond=None)[0][1]
            xs_w, ll_w = _best_rw(t, z - c * shape, r)
            bic = np.log(n) * 3 - 2.0 * ll_w
            if bic < best[0]:
                best = (bic, (c, tau), xs_w)
    _, warm, xs = best

    def bias(tq):
        tq = np.atleast_1d(np.asarray(tq, float))
        out = np.interp(tq, t, xs)
        if warm is not None:
            out = out + warm[0] * np.exp(-(tq - t0_s) / warm[1])
        return out

    return bias


def bias_function(t: np.ndarray, b: np.ndarray, var: np.ndarray, t0_s: float):
    """The gyro bias [rad/s, sensor frame] as a function of time (M times -> (M, 3)) from the
    nodes of :func:`bias_nodes` (:func:`smoothed_bias` per axis; zero without nodes). ``t0_s``: the
    stream's first sample (the warm-up's origin)."""
    if not len(t):
        return lambda tq: np.zeros((len(np.atleast_1d(tq)), 3))
    axes = [smoothed_bias(t, b[:, i], var[:, i], t0_s) for i in range(3)]
    return lambda tq: np.column_stack([f(tq) for f in axes])


def causal_bias_functions(bins: list, t0_s: float) -> list:
    """Per rest i (in time order), the :func:`bias_function` of rests 0..i's :func:`rest_bins`:
    what is known of the bias once rest i has been seen."""
    return [bias_function(*nodes_of_bins(bins[: i + 1]), t0_s) for i in range(len(bins))]


def piecewise_bias_radps(functions: list, starts_s, t_s: np.ndarray) -> np.ndarray:
    """(M, 3) bias [rad/s] at ``t_s`` where each time knows only the rests begun by then: from rest
    i's start (``starts_s[i]``) on, ``functions[i]`` (:func:`causal_bias_functions`); zero before the
    first rest. A time inside a rest uses that whole rest (an online run waits for its end)."""
    t_s = np.asarray(t_s, float)
    out = np.zeros((len(t_s), 3))
    edges = list(starts_s) + [np.inf]
    for i, f in enumerate(functions):
        m = (t_s >= edges[i]) & (t_s < edges[i + 1])
        if m.any():
            out[m] = f(t_s[m])
    return out


def gyro_bias_radps(rec: Recording, imu: ImuStream, causal: bool = False) -> np.ndarray:
    """(N, 3) gyro bias [rad/s, sensor frame] at each of ``imu``'s samples, from the rests
    (:func:`bias_function` of all of them). ``causal``: each sample's from the rests begun by its
    time only (:func:`piecewise_bias_radps`: what an online run can know)."""
    key = ("gyro_bias", imu.name, causal)
    if key not in rec.derived:
        rests = rests_of(rec)
        if causal:
            bins = [rest_bins(imu, a, b) for a, b in rests.intervals_s]
            fns = causal_bias_functions(bins, float(imu.t_s[0]))
            rec.derived[key] = piecewise_bias_radps(fns, rests.intervals_s[:, 0], imu.t_s)
        else:
            rec.derived[key] = bias_function(*bias_nodes(imu, rests), float(imu.t_s[0]))(imu.t_s)
    return rec.derived[key]


def gyro_bias_std_radps(
    rec: Recording, imu: ImuStream, t_s: float, drift_q: float, causal: bool = False
) -> np.ndarray | None:
    """(3,) standard deviation [rad/s, sensor axes] of the rests' gyro bias at ``t_s``: each bias
    node (:func:`bias_nodes`) measures it with its own variance plus the random walk ``drift_q``
    [(rad/s)^2 / s] accumulated between the node and ``t_s``, and the nodes' information adds.
    ``causal``: only the rests begun by ``t_s``. None when no rest informs it (the bias is then
    uncalibrated, and the caller's prior says how far off it may be)."""
    intervals = rests_of(rec).intervals_s  # (n, 2), n may be 0
    if causal:
        intervals = intervals[intervals[:, 0] <= t_s]
    t, _, var = nodes_of_bins([rest_bins(imu, a, b) for a, b in intervals])
    if not len(t):
        return None
    total = var + drift_q * np.abs(t - t_s)[:, None]
    return 1.0 / np.sqrt(np.sum(1.0 / total, axis=0))


def rest_specific_force_mps2(rec: Recording, imu: ImuStream, t_s: float) -> np.ndarray:
    """:func:`levelling_specific_force_mps2` with ``rec``'s rests."""
    return levelling_specific_force_mps2(rests_of(rec), imu, t_s)


def levelling_specific_force_mps2(rests: Rests, imu: ImuStream, t_s: float) -> np.ndarray:
    """Mean sensor-frame specific force [m/s^2] for levelling at ``t_s``: over the rest that holds
    ``t_s`` (the first ``BIAS_BIN_S`` from there on), else over the 5 samples nearest it (a moving
    start: gravity plus whatever acceleration there is)."""
    for a, b in rests.intervals_s:
        if a <= t_s <= b:
            inside = (imu.t_s >= t_s) & (imu.t_s <= min(b, t_s + BIAS_BIN_S))
            if inside.sum() >= 3:
                return imu.acc_mps2[inside].mean(axis=0)
    i = int(np.clip(np.searchsorted(imu.t_s, t_s), 2, max(len(imu) - 3, 2)))
    return imu.acc_mps2[i - 2 : i + 3].mean(axis=0)
