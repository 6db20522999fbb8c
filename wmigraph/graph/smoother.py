"""Solvers for the two-chain graph of :mod:`wmigraph.graph.builder`: batch Levenberg-Marquardt (in
windows past ``GraphConfig.batch_max_s``: :mod:`wmigraph.graph.windowed`) and iSAM2 with one update
per epoch (optionally fixed-lag).

Both return a :class:`SmootherResult`: the hub tracks of both wheels, the reference point derived
from them and the known lever arms, and per-epoch marginal covariances. A solve that fails or leaves
a non-finite estimate raises :class:`GraphSolveError` naming the epoch and factor families involved.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass

import gtsam
import numpy as np

from wmigraph.errors import WmigraphError
from wmigraph.graph.builder import KEYS, VEHICLE, EpochInputs, GraphConfig, GraphInputs
from wmigraph.graph.gnss_factors import LEVER_X
from wmigraph.protocol import Protocol
from wmigraph.recording import Recording
from wmigraph.trajectory import pair_to_reference

#: Key character -> (what it is, factor families that touch it), for error messages.
_KEY_ROLES = {
    "x": ("front pose", "priors/imu/heading"),
    "y": ("rear pose", "priors/imu/heading"),
    "v": ("front velocity", "imu/physics"),
    "u": ("rear velocity", "imu/physics"),
    "b": ("front IMU bias", "priors/imu"),
    "c": ("rear IMU bias", "priors/imu"),
    "p": ("front hub", "nn/wc/physics/imu"),
    "q": ("rear hub", "nn/wc/physics/imu"),
    "h": ("front hub offset", "imu"),
    "g": ("rear hub offset", "imu"),
    "w": ("vehicle radius scale / slip (/ yaw correction, chassis z bias)", "physics/gnss"),
    "a": ("GNSS antenna at an epoch", "gnss"),
    "n": ("GNSS antenna at a fix", "gnss"),
    "m": ("GNSS antenna as the receiver sees it", "gnss"),
    "r": ("GNSS receiver error", "gnss"),
    "j": ("front intermediate pose", "imu"),
    "l": ("front intermediate velocity", "imu"),
    "e": ("rear intermediate pose", "imu"),
    "f": ("rear intermediate velocity", "imu"),
}


#: Batch with the heading state: at most this many passes before the last, until the yaw
#: correction moves less than HEADING_PASS_TOL_RAD.
HEADING_PASSES = 4
HEADING_PASS_TOL_RAD = np.deg2rad(0.1)
#: The online vehicle vector's covariance is read every this many epochs (60 s at 5 Hz).
VEHICLE_COV_EVERY = 300
#: The final estimate: forced full relinearisations until the hubs move less than 0.1 mm.
FINAL_RELINEARIZATIONS = 10
FINAL_CONVERGED_M = 1e-4


class GraphSolveError(WmigraphError):
    pass


def _check_constrained(graph, values, where: str, roles: dict = _KEY_ROLES) -> None:
    """A variable no factor touches would come back as its initial guess: refuse it. ``roles``: key
    character -> (what it is, factor families), for the message."""
    free = set(values.keys()) - set(graph.keyVector())
    if free:
        sym = gtsam.Symbol(min(free, key=lambda k: gtsam.Symbol(k).index()))
        ch, idx = chr(sym.chr()), sym.index()
        what, fams = roles.get(ch, ("variable", "?"))
        raise GraphSolveError(
            f"{where}: indeterminate system at epoch {idx} ({what} {ch}{idx}: no factor constrains it; "
            f"factor families: {fams})"
        )


def _explain(exc: Exception, where: str, roles: dict = _KEY_ROLES) -> GraphSolveError:
    msg = " ".join(line.strip() for line in str(exc).splitlines() if line.strip())
    m = re.search(r"Symbol: ([a-z])(\d+)", msg)
    if m:
        what, fams = roles.get(m.group(1), ("variable", "?"))
        return GraphSolveError(
            f"{where}: indeterminate system at epoch {m.group(2)} ({what} {m.group(1)}{m.group(2)}; "
            f"factor families: {fams}): {msg[:200]}"
        )
    return GraphSolveError(f"{where}: solve failed: {msg[:200] if msg else type(exc).__name__}")


@dataclass
class SmootherResult:
    """t_s: (K,) epochs. hubs_n_m: {role: (K, 3)}. xy_n_m / yaw_rad: the reference point and heading.
    cov_xy_m2: (K, 2, 2) reference-point covariance. hub_cov_m2: {role: (K, 2, 2)}. vehicle: the
    estimated [radius scale, over-spin per rad/s] (None without the physics family)."""

    t_s: np.ndarray
    hubs_n_m: dict
    xy_n_m: np.ndarray
    yaw_rad: np.ndarray
    cov_xy_m2: np.ndarray
    hub_cov_m2: dict
    vehicle: np.ndarray | None
    stats: dict
    #: (K, dim) the vehicle vector at every epoch (batch only): [radius scale, over-spin] and, with
    #: GNSS, [yaw correction [rad], residual chassis gyro z bias [rad/s], its z scale error].
    vehicle_series: np.ndarray | None = None


def _reference(inputs: GraphInputs, front, rear):
    levers = [ch.lever for ch in inputs.chains]
    return pair_to_reference(front[:, :2], rear[:, :2], levers[0], levers[1])


def _check_finite(arr, where):
    bad = ~np.isfinite(arr).all(axis=tuple(range(1, arr.ndim)))
    if bad.any():
        raise GraphSolveError(f"{where}: non-finite estimate from epoch {int(np.flatnonzero(bad)[0])}")


def latency_percentiles_ms(latency_s, prefix: str = "isam2") -> dict:
    """``{prefix}_p50_ms`` and ``{prefix}_p99_ms`` of per-update latencies given in seconds."""
    lat_ms = np.asarray(latency_s, float) * 1e3
    return {f"{prefix}_p50_ms": float(np.percentile(lat_ms, 50)), f"{prefix}_p99_ms": float(np.percentile(lat_ms, 99))}


def lm_params(
    max_iterations: int, relative_error_tol: float, diagonal_damping: bool = False
) -> gtsam.LevenbergMarquardtParams:
    """Levenberg-Marquardt settings shared by the two-chain and the chassis smoothers."""
    params = gtsam.LevenbergMarquardtParams()
    if diagonal_damping:
        params.setDiagonalDamping(True)
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(relative_error_tol)
    return params


def optimise_lm(graph, initial, cfg: GraphConfig, where: str, unverified: bool = False):
    """Levenberg-Marquardt with ``cfg``'s settings on the two-chain graph, after refusing a variable
    no factor touches: (estimate, iterations); a failed solve is a :class:`GraphSolveError` naming
    ``where``.

    ``unverified``: stop as soon as an iteration lowers the cost by less than the square root of
    the relative tolerance, instead of iterating once more to see the gain fall under it. Near the
    minimum Gauss-Newton converges quadratically, so the next gain would be about the square of
    this one, under the tolerance: that last iteration (a whole linearisation and solve) moves
    nothing. For an estimate a Gauss-Newton step corrects afterwards anyway (a window the windowed
    smoother back-substitutes)."""
    _check_constrained(graph, initial, where)
    params = lm_params(cfg.lm_max_iterations, cfg.lm_relative_error_tol, cfg.lm_diagonal_damping)
    try:
        opt = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
        if not unverified:
            return opt.optimize(), opt.iterations()
        gain_tol, error = np.sqrt(params.getRelativeErrorTol()), opt.error()
        while opt.iterations() < params.getMaxIterations() and opt.lambda_() < params.getlambdaUpperBound():
            opt.iterate()
            gain, error = (error - opt.error()) / max(error, 1e-300), opt.error()
            if gain < gain_tol:
                break
        return opt.values(), opt.iterations()
    except RuntimeError as exc:
        raise _explain(exc, where) from None


class BatchSmoother:
    """Whole-recording graph, Levenberg-Marquardt."""

    def __init__(
        self,
        rec: Recording,
        proto: Protocol,
        models: dict,
        cfg: GraphConfig | None = None,
        covariance: bool = True,
        covariance_every: int = 1,
    ):
        """``covariance_every`` > 1: the reference point's covariance at every n-th epoch only (and
        the last; NaN elsewhere), and a failed marginal leaves NaN instead of raising (a sample for
        the consistency check, not an output)."""
        self.inputs = GraphInputs(rec, proto, models, cfg)
        self.cfg, self.covariance, self.covariance_every = self.inputs.cfg, covariance, int(covariance_every)

    def build(self):
        """(graph, initial values); epochs built in order, each guessed from the previous guess."""
        graph, values, prev = gtsam.NonlinearFactorGraph(), gtsam.Values(), None
        for k in range(self.inputs.K):
            g, v, prev = self.inputs.factors(self.inputs.epoch(k), prev)
            graph.push_back(g)
            values.insert(v)
        return graph, values

    def solve(self) -> SmootherResult:
        inp = self.inputs
        if not inp.heading_state and inp.K > 1 and inp.t[-1] - inp.t[0] > self.cfg.batch_max_s:
            from wmigraph.graph.windowed import WindowedSmoother  # it builds on this module

            return WindowedSmoother(
                inp, self.cfg.window_s, self.cfg.window_overlap_s, self.covariance, self.covariance_every
            ).solve()
        t0 = time.perf_counter()
        self.graph, self.initial = self.build()
        self._build_s = time.perf_counter() - t0
        if not self.inputs.heading_state:
            return self.solve_built()
        # Every direction is the gyro heading + the yaw correction's previous estimate (the rolling
        # factors are first order about it): solve, move the reference to the estimate, rebuild,
        # until it moves less than HEADING_PASS_TOL_RAD (the first pass starts from the gyro's).
        covariance, self.covariance = self.covariance, False
        passes = []
        for _ in range(HEADING_PASSES):
            res = self.solve_built()
            new = res.vehicle_series[:, 2].copy()
            old = self.inputs.dpsi_ref if self.inputs.dpsi_ref is not None else np.zeros_like(new)
            passes.append((res.stats["iterations"], float(np.abs(new - old).max())))
            self.inputs.dpsi_ref = new
            t0 = time.perf_counter()
            self.graph, _ = self.build()
            self._build_s += time.perf_counter() - t0
            self.initial = self.estimate
            if passes[-1][1] < HEADING_PASS_TOL_RAD:
                break
        self.covariance = covariance
        res = self.solve_built()
        res.stats["heading_passes"] = passes
        return res

    def solve_built(self) -> SmootherResult:
        """Levenberg-Marquardt on ``self.graph`` from ``self.initial`` (both set by :meth:`build`)."""
        name = self.inputs.rec.name
        t0 = time.perf_counter()
        est, iterations = optimise_lm(self.graph, self.initial, self.cfg, f"{name}: graph_batch")
        self.estimate = est
        stats = {
            "build_s": getattr(self, "_build_s", float("nan")),
            "solve_s": time.perf_counter() - t0,
            "iterations": iterations,
            "error_initial": self.graph.error(self.initial),
            "error_final": self.graph.error(est),
            "factors": self.graph.size(),
        }
        return self._result(est, stats, name)

    def _result(self, est, stats, name):
        inp = self.inputs
        hubs = {role: np.array([est.atPoint3(KEYS[role][3](k)) for k in range(inp.K)]) for role in KEYS}
        for arr in hubs.values():
            _check_finite(arr, f"{name}: graph_batch")
        xy, yaw = _reference(inp, hubs["front"], hubs["rear"])
        K = inp.K
        cov_xy = np.full((K, 2, 2), np.nan)
        hub_cov = {role: np.full((K, 2, 2), np.nan) for role in KEYS}
        if self.covariance:
            t0 = time.perf_counter()
            epochs = sorted(set(range(0, K, self.covariance_every)) | {K - 1})
            fill_hub_covariances(self.graph, est, epochs, self.covariance_every == 1, name, stats, cov_xy, hub_cov)
            stats["covariance_s"] = time.perf_counter() - t0
        series = np.array([est.atVector(VEHICLE(k)) for k in range(K)]) if est.exists(VEHICLE(K - 1)) else None
        vehicle = None if series is None else series[-1]
        return SmootherResult(inp.t, hubs, xy, yaw, cov_xy, hub_cov, vehicle, stats, series)


def fill_hub_covariances(graph, est, epochs, required: bool, name: str, stats: dict, cov_xy, hub_cov) -> None:
    """The two hubs' joint covariance at ``epochs`` into ``hub_cov`` {role: (K, 2, 2)} and the
    reference point's into ``cov_xy`` (K, 2, 2). Cholesky, else QR; where neither works, an error
    when ``required``, else left NaN with the reason in ``stats`` (a sample for the consistency check)."""
    try:
        joints = _hub_joints_cholesky(graph, est, epochs)
    except RuntimeError as exc:
        try:  # QR elimination: what Cholesky calls indeterminate here may be well posed
            joints = _hub_joints_qr(graph, est, epochs)
        except (RuntimeError, np.linalg.LinAlgError):
            if required:
                raise _explain(exc, f"{name}: graph_batch marginals") from None
            joints = []
            stats["covariance_error"] = str(_explain(exc, f"{name}: graph_batch marginals"))
    for k, J in zip(epochs, joints):
        hub_cov["front"][k], hub_cov["rear"][k] = J[:2, :2], J[3:5, 3:5]
        # Reference = mean of the two hubs (minus rotated lever arms; heading error ignored).
        cov_xy[k] = 0.25 * (J[:2, :2] + J[3:5, 3:5] + J[:2, 3:5] + J[3:5, :2])


def _hub_pair(k):
    return KEYS["front"][3](k), KEYS["rear"][3](k)


def _hub_joints_cholesky(graph, est, epochs) -> list[np.ndarray]:
    """(6, 6) joint covariance of the two hubs at each epoch (GTSAM Marginals, Cholesky)."""
    marg = gtsam.Marginals(graph, est)
    return [marg.jointMarginalCovariance(gtsam.KeyVector(list(_hub_pair(k)))).fullMatrix() for k in epochs]


def qr_bayes_tree(graph, estimate):
    """``graph`` linearised at ``estimate`` and eliminated by QR (COLAMD ordering): GTSAM's
    Cholesky-based Marginals calls some of these well-posed systems indeterminate (stiff ties, or
    gyro-stiff rotations, beside loose measurements)."""
    lin = graph.linearize(estimate)
    return lin.eliminateMultifrontal(gtsam.Ordering.ColamdGaussianFactorGraph(lin), gtsam.EliminateQR)


def qr_marginal(tree, key) -> np.ndarray:
    """One key's marginal covariance from a :func:`qr_bayes_tree`."""
    return np.linalg.inv(tree.marginalFactor(key, gtsam.EliminateQR).information())


def _hub_joints_qr(graph, est, epochs) -> list[np.ndarray]:
    """The same by QR elimination (the Bayes tree's joint of the two hub keys)."""
    tree = qr_bayes_tree(graph, est)
    out = []
    for k in epochs:
        kf, kr = _hub_pair(k)
        order = gtsam.Ordering()
        order.push_back(kf)
        order.push_back(kr)
        H, _ = tree.joint(kf, kr, gtsam.EliminateQR).hessian(order)
        out.append(np.linalg.inv(H))
    return out


def marginal_covariances(graph, estimate, keys) -> list[np.ndarray]:
    """Marginal covariances of a few keys (:func:`qr_bayes_tree`)."""
    try:
        tree = qr_bayes_tree(graph, estimate)
        return [qr_marginal(tree, key) for key in keys]
    except (RuntimeError, np.linalg.LinAlgError) as exc:
        raise _explain(exc, "marginal covariance") from None


@dataclass
class Estimate:
    """The incremental smoother's answer after an epoch: the newest epoch's reference point
    (x, y) [m], heading [rad], its covariance (2, 2) [m^2] (upper bound: hubs' correlation ignored)."""

    k: int
    t_s: float
    xy_n_m: np.ndarray
    yaw_rad: float
    cov_xy_m2: np.ndarray


def _threshold_map(rotation_rad: float, vehicle_dim: int = 2):
    """iSAM2 relinearisation thresholds per variable type. Only rotations (and biases) shape the
    nonlinear factors' Jacobians: positions and velocities enter them (almost) linearly, so they
    relinearise only past 1 m / 0.1 m/s, and the vehicle scale/slip (all-linear factors) never.
    A uniform 0.01 made each new radius estimate, which shifts every far position by a centimetre,
    relinearise the whole graph: 0.6 s updates."""
    pose = np.array([rotation_rad] * 3 + [1.0] * 3)  # Pose3 tangent: rotation first
    dims = {
        "x": pose,
        "y": pose,
        "j": pose,
        "e": pose,
        "b": np.full(6, rotation_rad),
        "c": np.full(6, rotation_rad),
        "v": np.full(3, 0.1),
        "u": np.full(3, 0.1),
        "l": np.full(3, 0.1),
        "f": np.full(3, 0.1),
        "p": np.full(3, 1.0),
        "q": np.full(3, 1.0),
        "h": np.full(3, 1.0),
        "g": np.full(3, 1.0),
        "w": np.full(vehicle_dim, 1e9),
        "n": np.full(2, 1.0),
        "r": np.full(2, 1.0),
        "a": np.full(2, 1.0),
        "d": np.full(2, 1.0),  # the hubs' antenna (with the antenna's offset estimated)
        "k": np.full(1, 1e9),  # that offset: all-linear factors
        "m": np.full(2, 1.0),
    }
    m = gtsam.ISAM2ThresholdMap()
    for ch, th in dims.items():
        m.insert((ch, th))
    return m


def isam2_params(
    rotation_threshold_rad: float,
    relinearize_skip: int,
    partial_check: bool,
    wildfire_threshold: float,
    qr: bool = False,
    vehicle_dim: int = 2,
) -> gtsam.ISAM2Params:
    """iSAM2 settings shared by the two-chain and the chassis smoothers: per-type relinearisation
    thresholds (:func:`_threshold_map`), relinearisation every ``relinearize_skip`` updates, the
    partial relinearisation check, back-substitution down to ``wildfire_threshold``, QR or Cholesky."""
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(_threshold_map(rotation_threshold_rad, vehicle_dim))
    params.relinearizeSkip = relinearize_skip
    if qr:
        params.setFactorization("QR")
    params.enablePartialRelinearizationCheck = partial_check
    params.setOptimizationParams(gtsam.ISAM2GaussNewtonParams(wildfire_threshold))
    return params


class IncrementalSmoother:
    """iSAM2, one update per epoch: ``push(inputs.epoch(k))`` every 0.2 s as data arrives.

    ``cfg.fixed_lag_s`` set: an ``IncrementalFixedLagSmoother`` that marginalises states older than the
    lag (bounded cost; the final estimate is then no longer the full smoother's).
    """

    def __init__(self, inputs: GraphInputs, covariance: bool = True, covariance_every: int = 1):
        self.inputs, self.cfg, self.covariance = inputs, inputs.cfg, covariance
        self.covariance_every = int(covariance_every)
        params = isam2_params(
            self.cfg.isam2_relinearize_threshold,
            self.cfg.isam2_relinearize_skip,
            self.cfg.isam2_partial_relinearization_check,
            self.cfg.isam2_wildfire_threshold,
            self.cfg.isam2_qr if self.cfg.isam2_qr is not None else self.cfg.fixed_lag_s is not None,
            inputs.vehicle_dim,
        )
        self.lag = self.cfg.fixed_lag_s
        if self.lag is not None:
            # Network steps arrive up to one window late and must still find their states.
            self.lag = max(float(self.lag), 2.0)
            self.isam = gtsam.IncrementalFixedLagSmoother(self.lag, params)
        else:
            self.isam = gtsam.ISAM2(params)
        self.prev = None
        self.k = -1
        self.latency_s: list[float] = []
        self.running: list[Estimate] = []
        #: The vehicle vector as it was estimated online, per epoch, and its covariance every
        #: VEHICLE_COV_EVERY epochs.
        self.vehicle_running: list[np.ndarray] = []
        self.vehicle_cov_running: dict[int, np.ndarray] = {}
        self.lever_running: dict[int, tuple[float, float]] = {}  # epoch -> antenna x offset [m], its variance
        # Fixed lag: each epoch's last estimate before it is marginalised, {k: {role: hub (3,)}}.
        self.lagged: dict[int, dict] = {}
        self._oldest = 0

    def _hub_key(self, role, k):
        return KEYS[role][3](k)

    def push(self, inp: EpochInputs) -> Estimate:
        if inp.k != self.k + 1:
            raise WmigraphError(f"IncrementalSmoother.push: expected epoch {self.k + 1}, got {inp.k}")
        t0 = time.perf_counter()
        g, vals, guess = self.inputs.factors(inp, self.prev)
        _check_constrained(g, vals, f"{self.inputs.rec.name}: graph_isam2 epoch {inp.k}")
        try:
            if self.lag is not None:
                stamps = gtsam.FixedLagSmootherKeyTimestampMap()
                for key in vals.keys():
                    stamps.insert((key, inp.t_s))
                self.isam.update(g, vals, stamps)
            else:
                self.isam.update(g, vals)
            hubs = {role: np.asarray(self.isam.calculateEstimatePoint3(self._hub_key(role, inp.k))) for role in KEYS}
        except RuntimeError as exc:
            raise _explain(exc, f"{self.inputs.rec.name}: graph_isam2 epoch {inp.k}") from None
        if self.lag is not None:
            self._remember_window(inp.k)
        self.latency_s.append(time.perf_counter() - t0)  # all of an update, the lag's bookkeeping included
        for role, hub in hubs.items():
            if not np.isfinite(hub).all():
                raise GraphSolveError(f"{self.inputs.rec.name}: graph_isam2: non-finite estimate at epoch {inp.k}")
        self.prev = {role: (hubs[role], guess[role][1]) for role in KEYS}
        if "vehicle" in guess:
            self.prev["vehicle"] = np.asarray(self.isam.calculateEstimateVector(VEHICLE(inp.k)))
            self.vehicle_running.append(self.prev["vehicle"])
            if inp.k % VEHICLE_COV_EVERY == 0:
                self.vehicle_cov_running[inp.k] = np.asarray(self.isam.marginalCovariance(VEHICLE(inp.k)))
                if self.has_lever_x():
                    self.lever_running[inp.k] = self.lever_x()
        self.k = inp.k
        xy, yaw = _reference(self.inputs, hubs["front"][None], hubs["rear"][None])
        cov = np.full((2, 2), np.nan)
        if self.covariance and inp.k % self.covariance_every == 0:
            covs = [self._marginal(self._hub_key(role, inp.k)) for role in KEYS]
            cov = 0.5 * (covs[0] + covs[1])
        est = Estimate(inp.k, inp.t_s, xy[0], float(yaw[0]), cov)
        self.running.append(est)
        return est

    def has_lever_x(self) -> bool:
        """Whether the graph estimates the antenna's x offset (``gnss_lever_x_sigma_m``; no lag)."""
        return self.lag is None and self.isam.valueExists(LEVER_X)

    def lever_x(self) -> tuple[float, float]:
        """The antenna's estimated x offset [m] and its variance [m^2], as they stand now."""
        value = float(self.isam.calculateEstimateVector(LEVER_X)[0])
        return value, float(np.asarray(self.isam.marginalCovariance(LEVER_X))[0, 0])

    def _remember_window(self, k: int) -> None:
        """Record the window's estimates (small: the lag's epochs) so that epochs the fixed-lag
        smoother marginalises keep their smoothed value."""
        est = self.isam.calculateEstimate()
        while self._oldest < k and not est.exists(self._hub_key("front", self._oldest)):
            self._oldest += 1
        for j in range(self._oldest, k + 1):
            self.lagged[j] = {role: np.asarray(est.atPoint3(self._hub_key(role, j))) for role in KEYS}

    def _marginal(self, key):
        return np.asarray(self.isam.marginalCovariance(key))[:2, :2]

    def final(self) -> SmootherResult:
        """The smoothed estimate of every epoch. Without a lag, first a few forced relinearisation
        checks (updates skip most for speed; a forced check still relinearises only the variables
        past the thresholds: on paper_test_01 the cost stays 7.6 % above LM's optimum while the
        trajectory is within 1.1 mm of LM's), then a full back-substitution. With a lag, an epoch
        the smoother has marginalised keeps its last estimate from inside the lag window."""
        if self.lag is None:
            force = gtsam.ISAM2UpdateParams()
            force.force_relinearize = True
            last = None
            for _ in range(FINAL_RELINEARIZATIONS):
                self.isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), force)
                # Full back-substitution: the updates' partial ("wildfire") one leaves ~1 mm.
                est = self.isam.calculateBestEstimate()
                hubs = np.array([est.atPoint3(self._hub_key("front", k)) for k in range(self.k + 1)])
                if last is not None and np.abs(hubs - last).max() < FINAL_CONVERGED_M:
                    break
                last = hubs
        else:
            est = self.isam.calculateEstimate()
        inp = self.inputs
        ks = np.arange(self.k + 1)

        def hub(role, k):
            key = self._hub_key(role, k)
            return est.atPoint3(key) if est.exists(key) else self.lagged[k][role]

        hubs = {role: np.array([hub(role, k) for k in ks]) for role in KEYS}
        xy, yaw = _reference(inp, hubs["front"], hubs["rear"])
        nan = np.full((len(ks), 2, 2), np.nan)
        vehicle = np.asarray(est.atVector(VEHICLE(self.k))) if est.exists(VEHICLE(self.k)) else None
        stats = latency_percentiles_ms(self.latency_s)
        return SmootherResult(inp.t[ks], hubs, xy, yaw, nan, {r: nan.copy() for r in KEYS}, vehicle, stats)

    def running_result(self) -> SmootherResult:
        """The estimate each epoch had when it arrived (what a robot saw online)."""
        xy = np.array([e.xy_n_m for e in self.running])
        yaw = np.array([e.yaw_rad for e in self.running])
        cov = np.array([e.cov_xy_m2 for e in self.running])
        return SmootherResult(np.array([e.t_s for e in self.running]), {}, xy, yaw, cov, {}, None, {})


def run_incremental(
    rec: Recording,
    proto: Protocol,
    models: dict,
    cfg: GraphConfig | None = None,
    covariance: bool = False,
    progress=None,
    covariance_every: int = 1,
) -> IncrementalSmoother:
    """Feed a whole recording epoch by epoch through an :class:`IncrementalSmoother`."""
    inputs = GraphInputs(rec, proto, models, cfg)
    sm = IncrementalSmoother(inputs, covariance=covariance, covariance_every=covariance_every)
    epochs = range(inputs.K)
    for k in progress(epochs) if progress else epochs:
        sm.push(inputs.epoch(k))
    return sm
