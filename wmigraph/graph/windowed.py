"""Levenberg-Marquardt in windows: the two-chain graph of a recording too long for one batch solve
in memory, with the batch's answer.

Forward, window i spans epochs [s_i, s_i + W); what came before it enters as one Gaussian prior on
the separator, the variables of earlier epochs that the window's factors still touch (the last
states of both chains, the vehicle vector, hubs that late network steps reach back to): the earlier
factors marginalised onto it (GTSAM partial elimination, COLAMD order), linear about the previous
window's estimate, so nothing is counted twice. The next window starts O (the overlap) before this
one ends, so each seam is linearised where the estimate already had data on both sides; it takes
the overlap's factors as this window built them, their variables at this window's estimate. The
last window then has all the data its epochs depend on.

Backward, each earlier window's estimate is corrected by what came after it. The elimination that
made the next window's prior also made p(window | separator), a Gaussian Bayes net linear about
the window's forward estimate; the graph is a chain (later epochs reach the window only through its
separator), so given the separator's final value, back-substitution in that Bayes net is the
window's Gauss-Newton step to the whole batch's answer, without building or solving the window
again. With covariances the window's factors are built once more (no solve) for its marginals,
with the marginal of everything after it. Since the back-substitution completes a Gauss-Newton
step anyway, a window before the last skips LM's verifying iteration (``optimise_lm``'s
``unverified``).

Memory: one window's graph, and per window its Bayes net (about 45 MB for 10 minutes) and the part
of its estimate the backward pass reads. The Bayes nets are held for GTSAM to back-substitute while
the process stays under ``GraphConfig.window_hold_below_mb``; past it they go to disk as arrays,
back-substituted here (about 1 s a window more: 36,000 small conditionals read one by one).
"""

from __future__ import annotations

import os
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
            "windows_spilled": 0,
        }
        self._hubs = {role: np.full((K, 3), np.nan) for role in KEYS}
        self._cov_xy = np.full((K, 2, 2), np.nan)
        self._hub_cov = {role: np.full((K, 2, 2), np.nan) for role in KEYS}
        self._series = None
        # Forward: each window on the marginal of everything before it; what the backward pass
        # needs of each is kept (its estimate, separator and Bayes net; its span, prior and first
        # guesses to build its factors again for covariances), not its factors.
        windows, prior, prev, s = [], (gtsam.NonlinearFactorGraph(), gtsam.Values()), None, 0
        shared = None  # the overlap's factors, new values and guesses, from the window before
        start = None  # the previous epoch's estimate before s: what building from s again needs
        while True:
            e = min(K, s + self.W)
            keep = e if e == K else e - self.O
            graph, values, epoch_graphs, guesses = self._window(s, e, prior, prev, shared)
            # A window before the last is corrected by back-substitution later: no verifying iteration.
            est = self._optimise(graph, values, f"window {s}-{e - 1}", unverified=e < K)
            if e == K:
                break
            old, separator = split_keys(prior[0], epoch_graphs, keep - s)
            where = f"window {s}-{e - 1}"
            nxt, conditionals = self._onto([prior[0]] + epoch_graphs[: keep - s], separator, est, where, True)
            if resident_mb() >= self.cfg.window_hold_below_mb:
                # On disk until the backward pass, as arrays (a 10-minute window's are about 45 MB).
                t0 = time.perf_counter()
                path = Path(self._spill.name) / f"window_{len(windows)}.npz"
                _store_conditionals(conditionals, path)
                conditionals = path
                self._stats["spill_s"] += time.perf_counter() - t0
                self._stats["spill_mb"] += path.stat().st_size / 1e6
                self._stats["windows_spilled"] += 1
            # Of its estimate, what the backward pass reads (without covariances: the epochs' hubs and
            # vehicle vectors, its separator and its prior's), not all 30,000 variables.
            kept = old if self.covariance else _recorded(old, s, keep) | set(separator) | set(prior[1].keys())
            windows.append((s, keep, prior, start, est.extract(sorted(kept)), separator, conditionals))
            # The next window starts with the overlap as this one built it, its variables at this
            # window's estimate, and its guesses continue from that estimate at this window's last
            # epoch. (An epoch's factors depend on the epoch before it through its data, the
            # previous heading, not through the guesses: built again from its start, as the
            # covariances' backward pass does, the window starts from its estimate at keep - 1.)
            shared = (
                epoch_graphs[keep - s :],
                est.extract(sorted(new_keys(epoch_graphs[keep - s :], separator))),
                guesses[keep - s :],
            )
            start = _previous(est, guesses[keep - s - 1], keep - 1)
            prev = _previous(est, guesses[-1], e - 1)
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
            if isinstance(conditionals, Path):
                delta = _back_substitute(conditionals, {k: given.at(k) for k in separator}, est_i.keys())
            else:
                delta = conditionals.optimize(given)  # GTSAM's back-substitution given the separator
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

    def _window(self, s: int, e: int, prior, prev, shared=None):
        """Epochs s .. e - 1's factors after ``prior``: (graph, initial values, each epoch's graph,
        each epoch's guesses). ``shared``: the first epochs' (graphs, values, guesses) as the window
        before built and estimated them; ``prev`` then follows them."""
        inp = self.inputs
        t0 = time.perf_counter()
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values(prior[1])  # guessed at its linearisation point
        graph.push_back(prior[0])
        epoch_graphs, guesses, p = [], [], prev
        if shared is not None:
            epoch_graphs, shared_values, guesses = list(shared[0]), shared[1], list(shared[2])
            for g in epoch_graphs:
                graph.push_back(g)
            values.insert(shared_values)
        for k in range(s + len(epoch_graphs), e):
            g, v, p = inp.factors(inp.epoch(k), p)
            graph.push_back(g)
            values.insert(v)
            epoch_graphs.append(g)
            guesses.append(p)
        self._stats["build_s"] += time.perf_counter() - t0
        return graph, values, epoch_graphs, guesses

    def _optimise(self, graph, values, what: str, unverified: bool):
        t0 = time.perf_counter()
        where = f"{self.inputs.rec.name}: graph_batch {what}"
        est, iterations = optimise_lm(graph, values, self.cfg, where, unverified)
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


def resident_mb() -> float:
    """This process's resident memory now [MB] (Linux's /proc); where there is none, 0: every
    Bayes net is then held."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError, AttributeError):
        return 0.0


def _recorded(variables: set, s: int, keep: int) -> set:
    """Of ``variables``, the hubs and vehicle vectors of epochs s .. keep - 1 (what the result holds)."""
    keys = {KEYS[role][3](k) for role in KEYS for k in range(s, keep)} | {VEHICLE(k) for k in range(s, keep)}
    return keys & variables


def _previous(est, guess: dict, k: int) -> dict:
    """What ``GraphInputs.factors`` takes as the epoch before k + 1: epoch k's hubs from ``est``
    with its guessed headings, and its vehicle vector from ``est`` where the graph has one."""
    prev = {role: (np.asarray(est.atPoint3(KEYS[role][3](k))), guess[role][1]) for role in KEYS}
    if "vehicle" in guess:
        prev["vehicle"] = np.asarray(est.atVector(VEHICLE(k)))
    return prev


def new_keys(epoch_graphs: list, separator: list) -> set:
    """The variables of a window's last epochs' factors (``epoch_graphs``) outside its separator:
    those the epochs themselves added (every earlier variable they touch is in the separator)."""
    keys = set()
    for g in epoch_graphs:
        keys.update(g.keyVector())
    return keys - set(separator)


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
    conds = [bayes_net.at(i) for i in range(bayes_net.size())]
    keys = [c.keys() for c in conds]
    R = [c.R() for c in conds]
    S = [c.S() for c in conds]
    d = [c.d() for c in conds]
    n = np.fromiter((len(x) for x in d), np.int64, len(d))
    m = np.fromiter((s_.shape[1] for s_ in S), np.int64, len(S))
    dims = np.stack([n, m], axis=1).reshape(-1, 2)
    size = n * (1 + m)  # u (n), then W (n x m)
    offsets = np.concatenate([[0], np.cumsum(size)])
    values = np.empty(int(offsets[-1]))
    shapes, shape_of = np.unique(dims, axis=0, return_inverse=True)
    for g, (ng, mg) in enumerate(shapes.tolist()):
        idx = np.flatnonzero(shape_of.ravel() == g)
        inv = np.linalg.inv(np.stack([R[i] for i in idx]))
        block = np.matmul(inv, np.stack([d[i] for i in idx])[:, :, None]).reshape(len(idx), ng)
        if mg:
            W = np.matmul(inv, np.stack([S[i] for i in idx])).reshape(len(idx), ng * mg)
            block = np.concatenate([block, W], axis=1)
        values[offsets[idx][:, None] + np.arange(ng * (1 + mg))] = block
    np.savez(
        path,
        keys=np.fromiter((k[0] for k in keys), np.uint64, len(keys)),
        values=values,
        offsets=offsets,
        dims=dims,
        parent_keys=np.fromiter((p for k in keys for p in k[1:]), np.uint64, int(sum(len(k) - 1 for k in keys))),
    )


def _ranges(starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """The concatenated ranges [start, start + length) (int64)."""
    lengths = np.asarray(lengths, np.int64)
    ends = np.cumsum(lengths)
    shift = np.repeat(np.asarray(starts, np.int64) - (ends - lengths), lengths)
    return shift + np.arange(len(shift))


def _back_substitute(path: Path, given: dict, wanted) -> gtsam.VectorValues:
    """The stored Bayes net solved given its missing variables ``given`` {key: vector}, the
    ``wanted`` variables' solution: each variable from its conditional, parents first (the reverse
    of elimination order), all of them in one flat vector whose parents' positions are found at
    once (a dictionary per variable was 17 us a conditional, most of the time)."""
    with np.load(path) as z:
        keys, values, offsets, dims = z["keys"], z["values"], z["offsets"], z["dims"]
        parent_keys = z["parent_keys"]
    gkeys = np.array(sorted(given), np.uint64)
    gdims = np.array([len(given[k]) for k in gkeys.tolist()], np.int64)
    all_keys = np.concatenate([keys, gkeys])
    all_dims = np.concatenate([dims[:, 0], gdims])
    start = np.concatenate([[0], np.cumsum(all_dims)])
    order = np.argsort(all_keys)
    sorted_keys = all_keys[order]
    var = order[np.searchsorted(sorted_keys, parent_keys)]
    pidx = _ranges(start[var], all_dims[var])
    # Each conditional's parents' dimensions add up to its W's columns.
    pstart = np.concatenate([[0], np.cumsum(dims[:, 1])]).tolist()
    x = np.empty(int(start[-1]))
    nf = len(keys)
    for j, k in enumerate(gkeys.tolist()):
        x[start[nf + j] : start[nf + j + 1]] = given[k]
    starts, offs = start.tolist(), offsets.tolist()
    for i, (n, m) in zip(range(nf - 1, -1, -1), dims[::-1].tolist(), strict=True):
        o, a = offs[i], starts[i]
        if m:
            W = values[o + n : o + n + n * m].reshape(n, m)
            x[a : a + n] = values[o : o + n] - W @ x[pidx[pstart[i] : pstart[i] + m]]
        else:
            x[a : a + n] = values[o : o + n]
    wanted = np.fromiter(wanted, np.uint64)
    at = np.minimum(np.searchsorted(sorted_keys, wanted), len(sorted_keys) - 1)
    if not np.array_equal(sorted_keys[at], wanted):
        raise KeyError(f"{path.name}: a wanted variable is neither in the Bayes net nor given")
    out = gtsam.VectorValues()
    for k, i in zip(wanted.tolist(), order[at].tolist(), strict=True):
        out.insert(k, x[starts[i] : starts[i + 1]])
    return out
