"""Levenberg-Marquardt in windows: the two-chain graph of a recording too long for one batch solve
in memory, with the batch's answer.

Forward, window i spans epochs [s_i, s_i + W); what came before it enters as one Gaussian prior on
the separator, the variables of earlier epochs that the window's factors still touch (the last
states of both chains, the vehicle vector, hubs that late network steps reach back to): the earlier
factors marginalised onto it (GTSAM partial elimination, COLAMD order), linear about the previous
window's estimate, so nothing is counted twice. The next window starts O (the overlap) before this
one ends, so each seam is linearised where the estimate already had data on both sides. The last
window then has all the data its epochs depend on.

Backward, each earlier window's estimate is corrected by what came after it. The elimination that
made the next window's prior also made p(window | separator), a Gaussian Bayes net linear about
the window's forward estimate; the graph is a chain (later epochs reach the window only through its
separator), so given the separator's final value, back-substitution in that Bayes net is the
window's Gauss-Newton step to the whole batch's answer, without building or solving the window
again. With covariances the window's factors are built once more (no solve) for its marginals,
with the marginal of everything after it. Memory: one window's graph, and per window its Bayes net
and estimate.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import gtsam
import numpy as np

from wmigraph.errors import WmigraphError
from wmigraph.graph.builder import KEYS, VEHICLE, GraphInputs
from wmigraph.graph.smoother import (
    SmootherResult,
    _check_finite,
    _explain,
    _reference,
    fill_hub_covariances,
    optimise_lm,
)


class WindowedSmoother:
    """``solve()``: the whole recording, window by window (``window_s`` long, ``overlap_s`` shared),
    forward with the marginal of what came before, then backward with that of what comes after."""

    def __init__(
        self,
        inputs: GraphInputs,
        window_s: float,
        overlap_s: float,
        covariance: bool = True,
        covariance_every: int = 1,
    ):
        if inputs.heading_state:
            # The GNSS graph's heading passes rebuild every factor about the previous pass's yaw
            # correction: not done per window yet.
            raise WmigraphError(f"{inputs.rec.name}: the windowed smoother does not take GNSS's heading state")
        dt = float(np.median(np.diff(inputs.t))) if inputs.K > 1 else 0.2
        self.W = max(2, int(round(window_s / dt)))
        self.O = min(self.W - 1, max(1, int(round(overlap_s / dt))))
        self.inputs, self.cfg = inputs, inputs.cfg
        self.covariance, self.covariance_every = covariance, int(covariance_every)

    def solve(self) -> SmootherResult:
        self._spill = tempfile.TemporaryDirectory(prefix="wmigraph-windows-")
        try:
            return self._solve()
        finally:
            self._spill.cleanup()

    def _solve(self) -> SmootherResult:
        inp, K = self.inputs, self.inputs.K
        self._stats = {
            "windows": 0,
            "iterations": 0,
            "build_s": 0.0,
            "solve_s": 0.0,
            "marginalise_s": 0.0,
            "back_substitute_s": 0.0,
            "spill_s": 0.0,
            "spill_mb": 0.0,
        }
        self._hubs = {role: np.full((K, 3), np.nan) for role in KEYS}
        self._cov_xy = np.full((K, 2, 2), np.nan)
        self._hub_cov = {role: np.full((K, 2, 2), np.nan) for role in KEYS}
        self._series = None
        # Forward: each window on the marginal of everything before it; what the backward pass
        # needs of each is kept (its estimate, separator and Bayes net; its span, prior and first
        # guesses to build its factors again for covariances), not its factors.
        windows, prior, prev, s = [], (gtsam.NonlinearFactorGraph(), gtsam.Values()), None, 0
        while True:
            e = min(K, s + self.W)
            keep = e if e == K else e - self.O
            graph, values, epoch_graphs, guesses = self._window(s, e, prior, prev)
            est = self._optimise(graph, values, f"window {s}-{e - 1}")
            if e == K:
                break
            old, separator = split_keys(prior[0], epoch_graphs, keep - s)
            where = f"window {s}-{e - 1}"
            nxt, bayes_net = self._onto([prior[0]] + epoch_graphs[: keep - s], separator, est, where, True)
            # On disk until the backward pass: a 10-minute window's Bayes net is about 75 MB, and twelve
            # of them in memory took the 120-minute run from 1.6 to 2.6 GB.
            t0 = time.perf_counter()
            conditionals = Path(self._spill.name) / f"window_{len(windows)}.npz"
            _store_conditionals(bayes_net, conditionals)
            del bayes_net
            self._stats["spill_s"] += time.perf_counter() - t0
            self._stats["spill_mb"] += conditionals.stat().st_size / 1e6
            windows.append((s, keep, prior, prev, est.extract(sorted(old)), separator, conditionals))
            # The next window's guesses continue from this one's estimate at its last kept epoch.
            last = guesses[keep - s - 1]
            prev = {role: (np.asarray(est.atPoint3(KEYS[role][3](keep - 1))), last[role][1]) for role in KEYS}
            if "vehicle" in last:
                prev["vehicle"] = np.asarray(est.atVector(VEHICLE(keep - 1)))
            del graph, values, epoch_graphs, est
            prior, s = nxt, keep
        # The last window has every datum its epochs depend on: final. Backward, each earlier
        # window's Bayes net given its separator's final value (a chain: later windows reach it
        # only through the variables they share with it); with covariances, its factors once more
        # with the marginal of everything after it.
        self._record(graph, est, s, K)
        future = None
        if windows and self.covariance:
            future = self._onto(epoch_graphs, sorted(prior[1].keys()), est, f"window {s}-{K - 1}")
        del graph, values, epoch_graphs
        later = est
        for i in range(len(windows) - 1, -1, -1):
            s, keep, prior_i, prev_i, est_i, separator, conditionals = windows[i]
            windows[i] = None  # its Bayes net and estimate are no longer needed
            t0 = time.perf_counter()
            # The separator's correction from the window after, the rest of the window's by
            # back-substitution (both about the window's forward estimate).
            keys = gtsam.KeyVector(separator)
            given = est_i.extract(keys).localCoordinates(later.extract(keys))
            delta = gtsam.VectorValues()
            for key, value in _back_substitute(conditionals, {k: given.at(k) for k in separator}).items():
                delta.insert(key, value)
            est = est_i.retract(delta)
            self._stats["back_substitute_s"] += time.perf_counter() - t0
            graph = None
            if self.covariance:
                graph, _, epoch_graphs, _ = self._window(s, keep, prior_i, prev_i)
                graph.push_back(future[0])
                if i:
                    where = f"window {s}-{keep - 1}"
                    future = self._onto(epoch_graphs + [future[0]], sorted(prior_i[1].keys()), est, where)
                del epoch_graphs
            self._record(graph, est, s, keep)
            del graph
            later = est
        for arr in self._hubs.values():
            _check_finite(arr, f"{inp.rec.name}: graph_batch")
        xy, yaw = _reference(inp, self._hubs["front"], self._hubs["rear"])
        series = self._series
        vehicle = None if series is None else series[-1]
        return SmootherResult(inp.t, self._hubs, xy, yaw, self._cov_xy, self._hub_cov, vehicle, self._stats, series)

    def _window(self, s: int, e: int, prior, prev):
        """Epochs s .. e - 1's factors after ``prior``: (graph, initial values, each epoch's graph,
        each epoch's guesses)."""
        inp = self.inputs
        t0 = time.perf_counter()
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values(prior[1])  # guessed at its linearisation point
        graph.push_back(prior[0])
        epoch_graphs, guesses, p = [], [], prev
        for k in range(s, e):
            g, v, p = inp.factors(inp.epoch(k), p)
            graph.push_back(g)
            values.insert(v)
            epoch_graphs.append(g)
            guesses.append(p)
        self._stats["build_s"] += time.perf_counter() - t0
        return graph, values, epoch_graphs, guesses

    def _optimise(self, graph, values, what: str):
        t0 = time.perf_counter()
        est, iterations = optimise_lm(graph, values, self.cfg, f"{self.inputs.rec.name}: graph_batch {what}")
        self._stats["solve_s"] += time.perf_counter() - t0
        self._stats["iterations"] += iterations
        self._stats["windows"] += 1
        return est

    def _record(self, graph, est, s: int, keep: int) -> None:
        """Epochs s .. keep - 1 of ``est`` (and their covariance from ``graph``) into the result."""
        K = self.inputs.K
        for role in KEYS:
            key = KEYS[role][3]
            self._hubs[role][s:keep] = [est.atPoint3(key(k)) for k in range(s, keep)]
        if est.exists(VEHICLE(s)):
            if self._series is None:
                self._series = np.full((K, len(est.atVector(VEHICLE(s)))), np.nan)
            self._series[s:keep] = [est.atVector(VEHICLE(k)) for k in range(s, keep)]
        if self.covariance:
            every = self.covariance_every
            epochs = [k for k in range(s, keep) if k % every == 0 or k == K - 1]
            fill_hub_covariances(
                graph, est, epochs, every == 1, self.inputs.rec.name, self._stats, self._cov_xy, self._hub_cov
            )

    def _onto(self, graphs: list, keep: list, est, where: str, bayes_net: bool = False):
        """``graphs``' factors marginalised onto the variables ``keep`` (GTSAM partial elimination,
        COLAMD order), linear about ``est``: (a graph of ``LinearContainerFactor``s, that point);
        with ``bayes_net``, also the eliminated variables' Bayes net given ``keep`` (sequential
        elimination: a ``GaussianBayesNet`` back-substitutes given the variables it lacks)."""
        t0 = time.perf_counter()
        g = gtsam.NonlinearFactorGraph()
        for x in graphs:
            g.push_back(x)
        lin = g.linearize(est)
        eliminate = lin.eliminatePartialSequential if bayes_net else lin.eliminatePartialMultifrontal
        try:
            conditionals, remaining = eliminate(sorted(set(g.keyVector()) - set(keep)))
        except RuntimeError as exc:
            raise _explain(exc, f"{self.inputs.rec.name}: graph_batch {where} marginal") from None
        lin_point = est.extract(sorted(keep))
        factors = [f for f in (remaining.at(i) for i in range(remaining.size())) if f is not None]
        if factors:
            marginal = gtsam.GaussianFactorGraph()
            for f in factors:
                marginal.push_back(f)
            # The same information as its conditionals, stacked into one factor, whose minimum is 0:
            # the factors elimination leaves also carry the eliminated part's residual, a constant
            # that grows window by window (15,845 of a fourth 5-minute window's 16,420) and would
            # make the next window's LM tolerance, relative to its cost, as loose as that. (The
            # conditionals as separate factors made the next window's Bayes net 20 % larger.)
            try:
                factors = [gtsam.JacobianFactor(gtsam.GaussianFactorGraph(marginal.eliminateSequential()))]
            except RuntimeError:
                pass  # a marginal without full rank keeps the factors as they are (and their constant)
        out = gtsam.NonlinearFactorGraph()
        for f in factors:
            out.add(gtsam.LinearContainerFactor(f, lin_point))
        self._stats["marginalise_s"] += time.perf_counter() - t0
        return ((out, lin_point), conditionals) if bayes_net else (out, lin_point)


def split_keys(prior_graph, epoch_graphs: list, kept: int) -> tuple[set, list]:
    """A window's variables to eliminate (those of its prior and of its first ``kept`` epochs'
    factors) and, among them, its separator (sorted): the ones the later epochs' factors touch too."""
    old = set(prior_graph.keyVector())
    for g in epoch_graphs[:kept]:
        old.update(g.keyVector())
    later = set()
    for g in epoch_graphs[kept:]:
        later.update(g.keyVector())
    return old, sorted(old & later)


def _store_conditionals(bayes_net, path: Path) -> None:
    """A sequentially eliminated Bayes net (one frontal variable per conditional, R x + S y = d)
    in ``path`` as a few flat arrays, solved for x ahead: x = u - W y with u = R^-1 d, W = R^-1 S
    (u and W of all conditionals of one shape at once: per-call overhead, not arithmetic, is what
    36,000 small conditionals per window cost; a 10-minute window's store took 0.98 s one at a
    time, 0.72 s so, the same arrays)."""
    keys, parents, R, S, d = [], [], [], [], []
    for i in range(bayes_net.size()):
        c = bayes_net.at(i)
        ks = c.keys()
        keys.append(ks[0])
        parents.append(ks[1:])
        R.append(c.R())
        S.append(c.S())
        d.append(c.d())
    dims = np.array([(len(d_), len(ps) and s_.shape[1]) for d_, s_, ps in zip(d, S, parents, strict=True)], np.int64)
    dims = dims.reshape(-1, 2)
    size = dims[:, 0] * (1 + dims[:, 1])  # u (n), then W (n x m)
    offsets = np.concatenate([[0], np.cumsum(size)])
    values = np.empty(int(offsets[-1]))
    shapes, shape_of = np.unique(dims, axis=0, return_inverse=True)
    for g, (n, m) in enumerate(shapes.tolist()):
        idx = np.flatnonzero(shape_of.ravel() == g)
        inv = np.linalg.inv(np.stack([R[i] for i in idx]))
        block = np.matmul(inv, np.stack([d[i] for i in idx])[:, :, None]).reshape(len(idx), n)
        if m:
            W = np.matmul(inv, np.stack([S[i] for i in idx])).reshape(len(idx), n * m)
            block = np.concatenate([block, W], axis=1)
        values[offsets[idx][:, None] + np.arange(n * (1 + m))] = block
    parent_offsets = np.concatenate([[0], np.cumsum([len(ps) for ps in parents])])
    np.savez(
        path,
        keys=np.array(keys, dtype=np.uint64),
        values=values,
        offsets=offsets,
        dims=dims,
        parent_keys=np.array([p for ps in parents for p in ps], dtype=np.uint64),
        parent_offsets=parent_offsets.astype(np.int64),
    )


def _back_substitute(path: Path, given: dict) -> dict:
    """The stored Bayes net solved given its missing variables ``given`` {key: vector}: each
    variable from its conditional, parents first (the reverse of elimination order)."""
    with np.load(path) as z:
        keys, values, offsets, dims = z["keys"].tolist(), z["values"], z["offsets"], z["dims"].tolist()
        parent_keys, parent_offsets = z["parent_keys"].tolist(), z["parent_offsets"].tolist()
    x = dict(given)
    for i in range(len(keys) - 1, -1, -1):
        n, m = dims[i]
        o = offsets[i]
        u = values[o : o + n]
        if m:
            W = values[o + n : o + n + n * m].reshape(n, m)
            y = np.concatenate([x[p] for p in parent_keys[parent_offsets[i] : parent_offsets[i + 1]]])
            x[keys[i]] = u - W @ y
        else:
            x[keys[i]] = u.copy()
    return x
