"""A streaming front end for a robot's loop: raw IMU samples in as they arrive, each epoch's estimate
out as soon as that epoch's data is complete.

:class:`~wmigraph.graph.smoother.IncrementalSmoother` takes :class:`EpochInputs` that
:class:`GraphInputs` computes from a whole recording at once. :class:`StreamingSmoother` computes
the same inputs from the samples so far, keeps only the recent samples its computations need, and
pushes each epoch into the same iSAM2 smoother (fixed-lag with ``GraphConfig.fixed_lag_s``: then
its memory stays bounded however long it runs).

What "complete" means for epoch k (times on the robot's clock):

- the IMU splines, the chassis heading's yaw rate (central difference) and the rolled distance
  (which uses it) need samples up to epoch k + 2 plus ``SPLINE_MARGIN_SAMPLES``;
- rests are decided by :func:`wmigraph.rest.detect_rests` on the recent samples: a rest is final
  once its end lies ``REST_MARGIN_S`` behind the newest data (the detector's centred windows and
  its 1 s minimum), and nothing after the start of a rest still in progress is used: epochs inside
  a rest wait for its end (the vehicle stands still meanwhile) and are then computed with the biases
  that rest gives. The latency of an estimate is therefore about ``REST_MARGIN_S`` + 0.4 s while
  moving.

Biases are causal (``GraphConfig.causal_biases``): each time's gyro bias comes from the rests begun
by then (:func:`wmigraph.rest.piecewise_bias_radps`). :class:`GraphInputs` does the same with that
flag, so an :class:`IncrementalSmoother` on a recorded run with it gets the same estimates (the test;
``evaluation/streaming_check.py``); without it a recording's biases are smoothed over all its rests,
which between two rests already knows the second.

Samples of each IMU must arrive in time order; non-finite or non-increasing ones are dropped (and
counted). A stream silent for ``STALL_S`` while the others go on is in a gap: the others carry
on without it, as over a recording's gap (:mod:`wmigraph.gaps`); the chassis IMU (the heading) is
always waited for: over its gap the estimates pause until it is back. Short holes are bridged by the
splines (a recording fills them by linear interpolation on loading: the two differ there).
Not supported: the GNSS-aided graph (its heading state is re-solved in passes).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, replace

import numpy as np

from wmigraph.errors import WmigraphError
from wmigraph.gaps import covered, mean_where_covered
from wmigraph.graph.builder import Chain, GraphConfig, GraphInputs, body_speed_mps, turn_rate_radps, wheel_pair
from wmigraph.graph.preintegration import Preintegrator, imu_params
from wmigraph.graph.smoother import Estimate, IncrementalSmoother, SmootherResult
from wmigraph.heading import chassis_imu
from wmigraph.inertial import R_b_s, cumulative_trapezoid, spin_rate_radps
from wmigraph.predictions import calibration_of, predict_windows
from wmigraph.recording import ImuStream, Recording
from wmigraph.rest import (
    Rests,
    bias_function,
    detect_rests,
    levelling_specific_force_mps2,
    nodes_of_bins,
    piecewise_bias_radps,
    rest_bins,
)
from wmigraph.windows import epoch_window_starts, hub_lever_x_m, lever_swing_w_m, sensor_windows

#: A rest is final once its end is this far behind the newest sample of every stream: the detector
#: looks half a 1 s window ahead, closes 0.2 s holes and keeps rests of at least 1 s.
REST_MARGIN_S = 2.5
#: Samples kept before a rest that may still be forming (the detector's windows need them).
REST_CONTEXT_S = 2.0
#: Samples either side of an interval that its local spline sees: the not-a-knot cubic spline of the
#: whole stream differs from the local one by ~0.27^n at n samples from the local ends (1e-14 here).
SPLINE_MARGIN_SAMPLES = 24
#: A stream without a sample for this long while another has newer ones is taken to be in a gap.
STALL_S = 0.5
#: An IMU of the rig that has sent nothing while the others have sent this much is an error.
NO_START_S = 5.0
#: With a rest in progress, the rests are looked at again every this much new data.
RECHECK_S = 0.2


class _Buffer:
    """One IMU's recent samples: appended one by one (lists), read as arrays, trimmed from the front."""

    def __init__(self, rig_stream: ImuStream):
        self.rig = rig_stream
        self.t, self.acc, self.gyr = np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
        self._pt: list = []
        self._pa: list = []
        self._pg: list = []
        self.last_t = -np.inf
        self.first_t: float | None = None
        self.dropped = 0

    def add(self, t_s: float, acc, gyr) -> None:
        if not (np.isfinite(t_s) and t_s > self.last_t and np.isfinite(acc).all() and np.isfinite(gyr).all()):
            self.dropped += 1
            return
        if self.first_t is None:
            self.first_t = float(t_s)
        self.last_t = float(t_s)
        self._pt.append(float(t_s))
        self._pa.append(acc)
        self._pg.append(gyr)

    def consolidate(self) -> None:
        if self._pt:
            self.t = np.concatenate([self.t, self._pt])
            self.acc = np.concatenate([self.acc, np.asarray(self._pa, float).reshape(-1, 3)])
            self.gyr = np.concatenate([self.gyr, np.asarray(self._pg, float).reshape(-1, 3)])
            self._pt, self._pa, self._pg = [], [], []

    def trim_before(self, t_s: float) -> None:
        i = max(int(np.searchsorted(self.t, t_s)) - 1, 0)
        if i:
            self.t, self.acc, self.gyr = self.t[i:], self.acc[i:], self.gyr[i:]

    def stream(self, i0: int = 0, i1: int | None = None) -> ImuStream:
        r = self.rig
        return ImuStream(r.name, self.t[i0:i1], self.acc[i0:i1], self.gyr[i0:i1], r.mounting, r.rate_hz)

    def around(self, t0_s: float, t1_s: float, margin: int) -> ImuStream:
        """The samples over [t0, t1] and ``margin`` more either side."""
        i0 = max(int(np.searchsorted(self.t, t0_s)) - margin, 0)
        i1 = int(np.searchsorted(self.t, t1_s, side="right")) + margin
        return self.stream(i0, i1)


def _running_integral(t_s: np.ndarray, rates: np.ndarray, last) -> np.ndarray:
    """(M, c) trapezoid integral of ``rates`` (M, c) at ``t_s``, continuing from ``last`` = (time,
    rates (c,), integral (c,)) of the sample before, or from 0 at the first sample (None)."""
    if last is None:
        return cumulative_trapezoid(t_s, rates)
    t0, r0, v0 = last
    return v0 + cumulative_trapezoid(np.concatenate([[t0], t_s]), np.vstack([r0, rates]))[1:]


def _held_to(s: ImuStream, t_s: float) -> ImuStream:
    """``s`` with its last sample repeated at ``t_s`` when it ends before (a gap not yet over): what
    the spline gives inside the gap is then held, not extrapolated (a recording's spline bridges a
    gap it knows the end of). Only for the spline: the gap test reads the samples themselves."""
    if not len(s) or s.t_s[-1] >= t_s:
        return s
    return ImuStream(
        s.name,
        np.append(s.t_s, t_s),
        np.vstack([s.acc_mps2, s.acc_mps2[-1]]),
        np.vstack([s.gyr_radps, s.gyr_radps[-1]]),
        s.mounting,
        s.rate_hz,
    )


class _Grow:
    """A growable float array of rows (amortised appends); ``view`` is the filled part."""

    def __init__(self, width: int | None = None):
        self._a = np.zeros((64,) if width is None else (64, width))
        self.n = 0

    def extend(self, rows) -> None:
        rows = np.asarray(rows, float)
        m = len(rows)
        if self.n + m > len(self._a):
            grown = np.zeros((max(2 * len(self._a), self.n + m),) + self._a.shape[1:])
            grown[: self.n] = self._a[: self.n]
            self._a = grown
        self._a[self.n : self.n + m] = rows
        self.n += m

    def trim_first(self, m: int) -> None:
        if m > 0:
            self._a = self._a[m:].copy()
            self.n -= m

    @property
    def view(self) -> np.ndarray:
        return self._a[: self.n]


@dataclass
class _Start:
    """What :meth:`GraphInputs.hub0` reads of the evaluation protocol."""

    xy0_n_m: np.ndarray
    yaw0_rad: float


class _StreamChain(Chain):
    """A chain whose signals come from the stream: bias from the rests so far, the spline rebuilt
    around each interval (``pre`` and ``imu`` set per epoch)."""

    def __init__(self, role: str, rig_stream: ImuStream, cfg: GraphConfig, front: "StreamingSmoother"):
        self._mount(role, rig_stream)
        self.name, self.front = rig_stream.name, front
        self.params = imu_params(cfg.gyro_noise_inflate, cfg.acc_noise_inflate)
        self.upsample = cfg.upsample
        self.acc_rest = None

    def bias_at(self, t) -> np.ndarray:
        return self.front._bias_at(self.name, t)


class StreamingSmoother:
    """The two-chain smoother fed sample by sample: ``add(imu, t, acc, gyr)`` as each sample
    arrives returns the estimates of the epochs it completed, ``finish()`` those the end of the
    data completes, ``final()`` the smoothed trajectory (:meth:`IncrementalSmoother.final`).

    ``rig``: a recording whose streams give the IMUs' names, mountings and rates, and its geometry
    and vehicle preset (``meta``); its samples, if any, are not read. ``xy0_n_m`` / ``yaw0_rad``:
    the start (the evaluation protocol's). Epochs: ``epoch_times_s`` when the schedule is known
    (a recorded run's), else every ``epoch_dt_s`` from ``t0_s`` (default: when every stream has
    started). Each interval's IMU sub-states follow its own wheel spin (:meth:`GraphInputs.substeps`).
    """

    def __init__(
        self,
        rig: Recording,
        models: dict,
        xy0_n_m,
        yaw0_rad: float,
        cfg: GraphConfig | None = None,
        epoch_times_s: np.ndarray | None = None,
        t0_s: float | None = None,
        epoch_dt_s: float = 0.2,
        covariance: bool = False,
        max_spin_radps: float | None = None,
    ):
        if max_spin_radps is not None:
            warnings.warn(
                "StreamingSmoother(max_spin_radps=...) is ignored: each interval gets the IMU sub-states "
                "its own wheel spin needs (GraphInputs.substeps); the argument will be removed",
                DeprecationWarning,
                stacklevel=2,
            )
        # Causal by construction: each time's biases from the rests begun by then (GraphConfig.causal_biases).
        cfg = replace(cfg or GraphConfig.for_recording(rig), causal_biases=True)
        if cfg.gnss:
            raise WmigraphError(
                "streaming smoother: the GNSS-aided graph is not supported (its heading state is solved in passes)"
            )
        self.rig, self.cfg = rig, cfg
        self.buffers = {name: _Buffer(s) for name, s in rig.imus.items()}
        self._schedule = None if epoch_times_s is None else np.asarray(epoch_times_s, float)
        self._t0, self._dt = t0_s, float(epoch_dt_s)
        # The epochs' spacing (a schedule's median): once, not per epoch (a schedule has hours of epochs).
        sched = self._schedule
        self._epoch_dt_s = float(np.median(np.diff(sched))) if sched is not None and len(sched) > 1 else self._dt
        self._chassis = chassis_imu(rig).name
        self._wheels = list(rig.wheel_imus)
        self._end_k: int | None = None
        inputs = _StreamInputs(self, rig, cfg, _Start(np.asarray(xy0_n_m, float), float(yaw0_rad)), models)
        self.inputs = inputs
        self.smoother = IncrementalSmoother(inputs, covariance=covariance)
        # Rests and biases so far.
        self.rests: list[tuple[float, float]] = []
        self._bins: dict[str, list] = {name: [] for name in rig.imus}
        self._bias_fns: dict[str, list] = {name: [] for name in rig.imus}  # rest.causal_bias_functions
        self._bias_cache: dict[str, tuple] = {}
        self._pending_rest: float | None = None
        self._t_final = -np.inf
        self._next_check = -np.inf
        # The chassis heading's running integral and the rolled distance, at chassis samples.
        self._yc = _Grow(2)  # (t, integral of the body z rate)
        self._yc_last = None  # (t, rate (1,)) of the last integrated sample
        self._dc = _Grow(4)  # (t, speed, distance, slip distance)
        self._dc_last = None  # (t, [speed, slip rate]) of the last sample in _dc
        self._y_start = None
        self.k = 0  # next epoch to emit
        self.epoch_latency_s: list[float] = []
        self.ended = False

    # ------------------------------------------------------------ input

    def add(self, imu: str, t_s: float, acc_mps2, gyr_radps) -> list[Estimate]:
        """One sample of ``imu`` (time [s], specific force [m/s^2] and rate [rad/s], sensor frame);
        returns the estimates of the epochs it completed (usually none; one every 0.2 s)."""
        if self.ended:
            raise WmigraphError("streaming smoother: add() after finish()")
        try:
            buf = self.buffers[imu]
        except KeyError:
            raise WmigraphError(
                f"streaming smoother: unknown IMU {imu!r}; the rig has {sorted(self.buffers)}"
            ) from None
        buf.add(float(t_s), acc_mps2, gyr_radps)
        if buf.last_t < self._next_check:
            return []
        now = self._now()
        if now is None or now < self._next_check:
            return []
        return self._advance(now, end=False)

    def finish(self) -> list[Estimate]:
        """The end of the data: the epochs it completes (every scheduled epoch the streams cover)."""
        if self.ended:
            return []
        self.ended = True
        now = self._now(end=True)
        if now is None:
            return []
        # The last epoch: the last the streams cover (as GraphInputs requires of a recording's epochs).
        slack = 1.5 / min(b.rig.rate_hz for b in self.buffers.values())
        k = self.k
        while self._epoch_t(k) is not None and self._epoch_t(k) <= now + slack:
            k += 1
        self._end_k = k - 1
        return self._advance(now, end=True)

    def final(self) -> SmootherResult:
        """The smoothed estimate of every emitted epoch."""
        return self.smoother.final()

    @property
    def running(self) -> list[Estimate]:
        return self.smoother.running

    def buffered_samples(self) -> int:
        """Samples held now over all streams (bounded: the memory test)."""
        return int(sum(len(b.t) + len(b._pt) for b in self.buffers.values()))

    # ------------------------------------------------------------ time bookkeeping

    def _epoch_t(self, k: int) -> float | None:
        if self._schedule is not None:
            return float(self._schedule[k]) if k < len(self._schedule) else None
        return self._t0 + k * self._dt if self._t0 is not None else None

    def _last_epoch(self) -> int | None:
        """The last epoch, where known: the schedule's, or where the data ended."""
        if self._end_k is not None:
            return self._end_k
        return None if self._schedule is None else len(self._schedule) - 1

    def _now(self, end: bool = False) -> float | None:
        """Every live stream has its samples up to this time (a stream silent for STALL_S while
        others go on is in a gap); None until every stream has started."""
        lasts = [b.last_t for b in self.buffers.values()]
        if not np.isfinite(lasts).all():
            started = [t for t in lasts if np.isfinite(t)]
            first = min((b.first_t for b in self.buffers.values() if b.first_t is not None), default=None)
            if started and (end or max(started) - first > NO_START_S):
                silent = sorted(n for n, b in self.buffers.items() if b.first_t is None)
                raise WmigraphError(
                    f"streaming smoother: no sample of {', '.join(silent)} after {max(started) - first:.1f} s of "
                    "the others' data: leave it out of the rig"
                )
            return None
        if self._t0 is None and self._schedule is None:
            self._t0 = max(b.first_t for b in self.buffers.values())
        newest = max(lasts)
        if end:
            return min(lasts)
        # The chassis gyro is the heading: it is waited for, never taken to be in a gap (a recording
        # integrates across its gap to the sample after it).
        live = [b.last_t for n, b in self.buffers.items() if n == self._chassis or b.last_t >= newest - STALL_S]
        return min(live)

    # ------------------------------------------------------------ rests and biases

    def _update_rests(self, now: float, end: bool) -> None:
        """Rests of the recent samples; those ending REST_MARGIN_S before ``now`` become final (their
        bins join the biases); ``_t_final``: the time up to which everything is decided."""
        streams = {n: b.stream() for n, b in self.buffers.items()}
        if min(len(s) for s in streams.values()) < 2:
            return
        origin = max(b.first_t for b in self.buffers.values())
        start = max(s.t_s[0] for s in streams.values())
        # A stalled stream (in a gap) has no say after its last sample, as over a recording's gap.
        det = detect_rests(
            Recording(self.rig.name, streams, self.rig.geometry), grid_origin_s=origin, span_s=(start, now)
        )
        final_end = self.rests[-1][1] if self.rests else -np.inf
        pending = None
        for a, b in det.intervals_s:
            if a <= final_end + 1e-9:
                continue  # final already (or that rest cut by the buffer's start)
            if a < start + 0.5 * REST_CONTEXT_S and start > origin + 1e-9:
                continue  # an artefact of the buffer's start, not a rest the whole stream would show
            if end or b < now - REST_MARGIN_S:
                self.rests.append((float(a), float(b)))
                for name, s in streams.items():
                    self._bins[name].append(rest_bins(s, a, b))
                    self._bias_fns[name].append(
                        bias_function(*nodes_of_bins(self._bins[name]), self.buffers[name].first_t)
                    )
                self._bias_cache.clear()
            else:
                pending = float(a)
                break
        self._pending_rest = pending
        t_final = now if end else now - REST_MARGIN_S
        if pending is not None:
            t_final = min(t_final, pending - REST_MARGIN_S)
        self._t_final = max(self._t_final, t_final)

    def _rests(self) -> Rests:
        return Rests(np.array(self.rests, float).reshape(-1, 2), "wheels" if self.rests else "none")

    def _bias_samples(self, name: str) -> np.ndarray:
        """The bias [rad/s] at the buffer's samples (as GraphInputs holds it at a stream's samples)."""
        buf = self.buffers[name]
        key = (len(buf.t), float(buf.t[0]) if len(buf.t) else 0.0)
        hit = self._bias_cache.get(name)
        if hit is None or hit[0] != key:
            starts = [a for a, _ in self.rests]
            hit = (key, piecewise_bias_radps(self._bias_fns[name], starts, buf.t))
            self._bias_cache[name] = hit
        return hit[1]

    def _bias_at(self, name: str, t) -> np.ndarray:
        buf, b = self.buffers[name], self._bias_samples(name)
        out = np.stack([np.interp(t, buf.t, b[:, i]) for i in range(3)], axis=-1)
        return out

    # ------------------------------------------------------------ the epochs

    def _advance(self, now: float, end: bool) -> list[Estimate]:
        for b in self.buffers.values():
            b.consolidate()
        self._update_rests(now, end)
        self._next_check = now + RECHECK_S if self._pending_rest is not None else -np.inf
        out = []
        rate = min(b.rig.rate_hz for b in self.buffers.values())
        look = (SPLINE_MARGIN_SAMPLES + 1) / rate
        while True:
            k, last = self.k, self._last_epoch()
            if last is not None and k > last:
                self._next_check = np.inf  # every epoch emitted
                break
            need = self._needs(k, end)
            if need is None:  # the chassis has no sample after epoch k yet (a gap not over)
                break
            ahead = self._epoch_t(need[0])
            if not end and ahead + look > self._t_final:
                if self._pending_rest is None:  # t_final trails the newest data by REST_MARGIN_S
                    self._next_check = ahead + look + REST_MARGIN_S
                break
            t0 = time.perf_counter()
            out.append(self._emit(k, end, *need))
            self.epoch_latency_s.append(time.perf_counter() - t0)
            self.k += 1
        self._trim()
        return out

    def _needs(self, k: int, end: bool) -> tuple[int, float] | None:
        """What epoch k's inputs read: (the last epoch whose heading they need, the chassis sample
        at or after epoch k). The rolled distance at k interpolates the chassis samples around it;
        the one after it needs the yaw rate of the epoch after it (a central difference: one epoch
        more). Without a gap: epoch k + 2 and the next sample. None: no chassis sample after k yet."""
        chassis, tk = self.buffers[self._chassis], self._epoch_t(k)
        i = int(np.searchsorted(chassis.t, tk))
        last = self._last_epoch()
        if i == len(chassis.t):
            return (last, np.inf) if end else None
        after = float(chassis.t[i])
        m = max(k + 2, self._epoch_index_at(after) + 1)
        return (m if last is None else min(m, last)), after

    def _epoch_index_at(self, t_s: float) -> int:
        """The first epoch at or after ``t_s``."""
        if self._schedule is not None:
            return int(np.searchsorted(self._schedule, t_s))
        return max(int(np.ceil((t_s - self._t0) / self._dt - 1e-9)), 0)

    def _emit(self, k: int, end: bool, top: int, after_s: float) -> Estimate:
        inp = self.inputs
        # The heading up to epoch ``top`` (_needs), its rate up to the one before.
        t_top = self._epoch_t(top)
        chassis = self.buffers[self._chassis]
        self._integrate_heading(
            np.inf if end else float(chassis.t[min(np.searchsorted(chassis.t, t_top), len(chassis.t) - 1)])
        )
        n_yaw = self._fill_yaw(top)
        self._fill_yaw_rate(n_yaw)
        inp.refresh()
        self._fill_distance(k, after_s)
        inp.refresh()
        if k == 0:
            rests = self._rests()
            for ch in inp.chains:
                ch.acc_rest = levelling_specific_force_mps2(rests, self.buffers[ch.name].stream(), inp.t[0])
        tk = float(inp.t[k])
        rests = self._rests()
        inp.at_rest_g.extend([bool(rests.mask(np.array([tk]))[0])])
        inp.same_rest_g.extend([k > 0 and bool(rests.interval_mask(np.array([inp.t[k - 1], tk]))[0])])
        for i, ch in enumerate(inp.chains):
            buf = self.buffers[ch.name]
            b = self._bias_samples(ch.name)
            spin = spin_rate_radps(buf.stream(), b)
            inp.spin_g[i].extend([np.interp(tk, buf.t, spin)])
            tp = float(inp.t[k - 1]) if k > 0 else tk
            ch.imu = buf.around(tp, tk, SPLINE_MARGIN_SAMPLES)
            ch.pre = Preintegrator(_held_to(ch.imu, tk + 1.0 / ch.imu.rate_hz), ch.params, ch.upsample)
        inp.refresh()
        if self.cfg.nn:
            self._network_steps(k)
        epoch = inp._block_inputs(k, k + 1)[0]
        for i in range(len(inp.chains)):
            inp._nn[i].pop(k, None)
        return self.smoother.push(epoch)

    def _integrate_heading(self, upto_s: float) -> None:
        """The chassis gyro's body z rate, less its bias, integrated over the new samples up to ``upto_s``."""
        buf = self.buffers[self._chassis]
        done = self._yc_last[0] if self._yc_last is not None else -np.inf
        i0 = int(np.searchsorted(buf.t, done, side="right"))
        i1 = int(np.searchsorted(buf.t, upto_s, side="right"))
        if i1 <= i0:
            return
        t = buf.t[i0:i1]
        bias = self._bias_samples(self._chassis)[i0:i1]
        rate = ((buf.gyr[i0:i1] - bias) @ R_b_s(buf.rig).T)[:, 2:]
        last = None if self._yc_last is None else (self._yc_last[0], self._yc_last[1], self._yc.view[-1, 1:])
        self._yc.extend(np.column_stack([t, _running_integral(t, rate, last)]))
        self._yc_last = (float(t[-1]), rate[-1])

    def _fill_yaw(self, top: int) -> int:
        """Epoch headings up to epoch ``top`` where the integral reaches (past the data's end: held,
        as np.interp holds); returns how many epochs have one."""
        inp = self.inputs
        yc = self._yc.view
        while inp.yaw_g.n <= top:
            m = inp.yaw_g.n
            tm = self._epoch_t(m)
            if not len(yc) or (tm > yc[-1, 0] and not self.ended):
                break
            if self._y_start is None:
                self._y_start = float(np.interp(tm, yc[:, 0], yc[:, 1]))
            inp.t_g.extend([tm])
            inp.yaw_g.extend([inp.proto.yaw0_rad + float(np.interp(tm, yc[:, 0], yc[:, 1])) - self._y_start])
        return inp.yaw_g.n

    def _fill_yaw_rate(self, n_yaw: int) -> None:
        """np.gradient of the epoch headings, one epoch at a time: central inside, one-sided at the
        ends (the last only once it is known to be the last)."""
        inp = self.inputs
        t, yaw = inp.t_g.view, inp.yaw_g.view
        last = self._last_epoch()
        while inp.yaw_rate_g.n < n_yaw:
            m = inp.yaw_rate_g.n
            if m + 1 < n_yaw:
                lo = max(m - 1, 0)
                g = np.gradient(yaw[lo : m + 2], t[lo : m + 2])[m - lo]
            elif last is not None and m == last and m > 0:
                g = (yaw[m] - yaw[m - 1]) / (t[m] - t[m - 1])
            else:
                break
            inp.yaw_rate_g.extend([g])

    def _fill_distance(self, k: int, after_s: float) -> None:
        """The centre's rolling speed, distance and slip distance at the chassis samples up to
        ``after_s``, the one at or after epoch k (their yaw rate is interpolated between epochs),
        then at epoch k."""
        inp = self.inputs
        chassis = self.buffers[self._chassis]
        n_rate = inp.yaw_rate_g.n
        last = self._last_epoch()
        # The last epoch: every sample (their yaw rate held at the last epoch's, as np.interp holds).
        upto = np.inf if last is not None and k >= last else after_s
        done = self._dc_last[0] if self._dc_last is not None else -np.inf
        i0 = int(np.searchsorted(chassis.t, done, side="right"))
        i1 = int(np.searchsorted(chassis.t, upto, side="right"))
        if i1 > i0:
            tc = chassis.t[i0:i1]
            yaw_rate = np.interp(tc, inp.t_g.view[:n_rate], inp.yaw_rate_g.view[:n_rate])
            r = self.rig.geometry.wheel_radius_m
            speeds, has = [], []
            for name in self._wheels:
                buf = self.buffers[name]
                if len(buf.t) < 1:
                    speeds.append(np.zeros(len(tc)))
                    has.append(np.zeros(len(tc), bool))
                    continue
                s = buf.stream()
                spin = np.interp(tc, buf.t, spin_rate_radps(s, self._bias_samples(name)))
                speeds.append(body_speed_mps(spin * r, yaw_rate, s.mounting.lever_arm_m, inp._steered_turn_x_m))
                has.append(covered(s, tc, tc))
            speed = mean_where_covered(np.array(speeds), np.array(has))
            turn = turn_rate_radps(yaw_rate, self.cfg.over_spin_smoothing_radps)
            rates = np.column_stack([speed, speed * turn])  # rolled and slip distance rates
            last = None if self._dc_last is None else (self._dc_last[0], self._dc_last[1], self._dc.view[-1, 2:])
            self._dc.extend(np.column_stack([tc, speed, _running_integral(tc, rates, last)]))
            self._dc_last = (float(tc[-1]), rates[-1])
        dc = self._dc.view
        tk = float(inp.t_g.view[k])
        inp.speed_g.extend([np.interp(tk, dc[:, 0], dc[:, 1])])
        inp.dist_g.extend([np.interp(tk, dc[:, 0], dc[:, 2])])
        inp.slip_g.extend([np.interp(tk, dc[:, 0], dc[:, 3])])

    def _network_steps(self, k: int) -> None:
        """The network windows that end at epoch k: predicted, calibrated, checked against rolling
        (GraphInputs._nn_steps), filed under epoch k (their arrival)."""
        inp = self.inputs
        model, ckpt = inp.model
        tcfg = ckpt["train_config"]
        window = int(tcfg["window"])
        for i, ch in enumerate(inp.chains):
            buf = self.buffers[ch.name]
            spe = int(round(buf.rig.rate_hz * self._epoch_dt_s))
            steps = window // spe
            j = k - steps
            if j < 0 or j % (window // spe):
                continue
            s = buf.stream()
            js, first = epoch_window_starts(s, inp.t[j : k + 1], window, steps, window // spe)
            if not len(js):
                continue
            bias = self._bias_samples(ch.name) if tcfg.get("bias_calibration_s") else None
            acc, gyr = sensor_windows(s, first, window, bias)
            mean, var, clamped = predict_windows(model, acc, gyr)
            if tcfg.get("swing_removed"):  # the hub's displacement, as window_predictions gives it
                mean = mean + lever_swing_w_m(np.diff(inp.yaw[j : k + 1]), hub_lever_x_m(self.rig, ch.name))[None]
            inp.clamped_windows += clamped
            if var is not None:
                cal = calibration_of(ckpt)
                var = cal.apply(var, mean) if cal is not None else var
            disp = mean[0].copy()
            disp[self._rests().interval_mask(inp.t[j : k + 1])] = 0.0
            ms = np.flatnonzero(np.isfinite(disp[:steps]).all(axis=1))
            found = inp._nn_steps(ch, j + ms, disp[ms], None if var is None else var[0, ms], *inp.inflation)
            inp.nn_total[i] += len(ms)
            inp.nn_gated[i] += sum(step is None for step in found)
            kept = [step for step in found if step is not None]
            if kept:
                inp._nn[i].setdefault(k, []).extend(kept)

    def _trim(self) -> None:
        """Drop the samples no later computation needs."""
        inp = self.inputs
        if not inp.t_g.n:
            return
        k = self.k
        keep = [float(inp.t[max(k - 1, 0)]) if k <= inp.t_g.n else float(inp.t[-1])]
        if self.cfg.nn:
            window = int(inp.model[1]["train_config"]["window"])
            keep.append(keep[0] - window / min(b.rig.rate_hz for b in self.buffers.values()) - 0.5)
        keep.append(self._t_final - REST_MARGIN_S - REST_CONTEXT_S)
        if self._pending_rest is not None:
            keep.append(self._pending_rest - REST_CONTEXT_S)
        if self._dc_last is not None:
            keep.append(self._dc_last[0] - 0.5)
        cut = min(keep) - (SPLINE_MARGIN_SAMPLES + 2) / min(b.rig.rate_hz for b in self.buffers.values())
        for b in self.buffers.values():
            b.trim_before(cut)
        for g in (self._yc, self._dc):
            v = g.view
            g.trim_first(max(int(np.searchsorted(v[:, 0], cut)) - 1, 0) if len(v) else 0)


class _StreamInputs(GraphInputs):
    """GraphInputs whose per-epoch signals grow as the stream's epochs are emitted (the factors and
    the per-epoch inputs are GraphInputs' own code)."""

    def __init__(self, front: StreamingSmoother, rig: Recording, cfg: GraphConfig, start: _Start, models):
        # Not GraphInputs.__init__: that one computes every signal of a whole recording.
        self.rec, self.cfg, self.proto = rig, cfg, start
        self.front = front
        self.wheels = wheel_pair(rig, cfg.wheels)
        self.chains = [
            _StreamChain(role, rig.imu(name), cfg, front) for role, name in zip(("front", "rear"), self.wheels)
        ]
        self.geometry = rig.geometry
        self.heading_state = False
        self.dpsi_ref = None
        self._fixes, self._epochs = {}, {}
        self.t_g, self.yaw_g, self.yaw_rate_g = _Grow(), _Grow(), _Grow()
        self.speed_g, self.dist_g, self.slip_g = _Grow(), _Grow(), _Grow()
        self.at_rest_g, self.same_rest_g = _Grow(), _Grow()
        self.spin_g = [_Grow() for _ in self.chains]
        self._nn = [dict() for _ in self.chains]
        self.nn_total, self.nn_gated = [0, 0], [0, 0]
        self.clamped_windows = 0
        if cfg.nn:
            if cfg.nn_model not in models:
                raise WmigraphError(f"graph needs a {cfg.nn_model} checkpoint in the models folder")
            self.model = models[cfg.nn_model]
            self.inflation = self._nn_inflation(self.model[1])
        self.refresh()

    def refresh(self) -> None:
        """The grown series as the arrays GraphInputs' code indexes (views, no copies)."""
        self.t, self.yaw, self.yaw_rate = self.t_g.view, self.yaw_g.view, self.yaw_rate_g.view
        self.speed, self.dist, self.slip_dist = self.speed_g.view, self.dist_g.view, self.slip_g.view
        # 0/1 floats: GraphInputs reads bool(at_rest[k]) (a bool copy here would copy every epoch's, every epoch).
        self.at_rest, self.same_rest = self.at_rest_g.view, self.same_rest_g.view
        self.spin = [g.view for g in self.spin_g]
        self.K = self.t_g.n

    def has_rest(self) -> bool:
        return any(a <= self.t[0] for a, _ in self.front.rests)


def samples_in_time_order(rec: Recording):
    """A recorded run's IMU samples one at a time, merged over its streams in time order (a replay
    as a robot would have received them): (IMU name, time [s], specific force (3,), rate (3,))."""
    names = list(rec.imus)
    t = np.concatenate([rec.imus[n].t_s for n in names])
    who = np.concatenate([np.full(len(rec.imus[n]), i) for i, n in enumerate(names)])
    idx = np.concatenate([np.arange(len(rec.imus[n])) for n in names])
    for j in np.argsort(t, kind="stable"):
        s = rec.imus[names[who[j]]]
        i = idx[j]
        yield s.name, float(s.t_s[i]), s.acc_mps2[i], s.gyr_radps[i]
