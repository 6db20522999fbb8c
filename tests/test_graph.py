"""The two-chain factor graph: factor algebra, exact toy recovery, ablation flags, solvers, CLI."""

import collections
import dataclasses

import gtsam
import numpy as np
import pandas as pd
import pytest
from conftest import SAMPLE
from gtsam.symbol_shorthand import P, Q, V

from wmigraph.errors import WmigraphError
from wmigraph.graph.builder import (
    FAMILIES,
    MAX_SUBSTEPS,
    VEHICLE,
    EpochInputs,
    GraphConfig,
    GraphInputs,
    _add_linear,
    substeps_for,
)
from wmigraph.graph.smoother import BatchSmoother, IncrementalSmoother, run_incremental
from wmigraph.graph.windowed import WindowedSmoother, split_keys
from wmigraph.metrics import path_length_m
from wmigraph.pipeline import load_models
from wmigraph.presets import load_preset
from wmigraph.rest import rests_of


@pytest.fixture(scope="module")
def models(tiny_models):
    return load_models(tiny_models, {"wminet_hi"})


def _numerical_jacobian(f, x, eps=1e-6):
    cols = []
    for i in range(len(x)):
        d = np.zeros(len(x))
        d[i] = eps
        cols.append((f(x + d) - f(x - d)) / (2 * eps))
    return np.column_stack(cols)


def test_linear_factor_error_and_jacobians_match_numerical():
    """The rolling factors are pre-whitened JacobianFactors: error = 0.5 r^T cov^-1 r with
    r = sum A_i x_i - b, and the linearised Jacobians equal numerical derivatives of the whitened error."""
    rng = np.random.default_rng(3)
    A1, A2, A3 = rng.normal(size=(2, 3)), rng.normal(size=(2, 3)), rng.normal(size=(2, 2))
    b = rng.normal(size=2)
    M = rng.normal(size=(2, 2))
    cov = M @ M.T + 0.1 * np.eye(2)
    g = gtsam.NonlinearFactorGraph()
    _add_linear(g, [(P(1), A1), (P(0), A2), (VEHICLE(0), A3)], b, cov)
    f = g.at(0)
    x = rng.normal(size=8)

    def values(z):
        v = gtsam.Values()
        v.insert(P(1), z[:3])
        v.insert(P(0), z[3:6])
        v.insert(VEHICLE(0), z[6:])
        return v

    r = A1 @ x[:3] + A2 @ x[3:6] + A3 @ x[6:] - b
    assert f.error(values(x)) == pytest.approx(0.5 * r @ np.linalg.solve(cov, r), rel=1e-10)
    lin = f.linearize(values(x))
    A, _ = lin.jacobian()
    L = np.linalg.cholesky(np.linalg.inv(cov)).T
    numeric = _numerical_jacobian(lambda z: L @ (A1 @ z[:3] + A2 @ z[3:6] + A3 @ z[6:] - b), x)
    assert np.abs(np.abs(A) - np.abs(numeric)).max() < 1e-6  # same up to the sign convention of b


def test_heading_factor_is_zero_on_the_chassis_heading(sample, models):
    """AttitudeFactorPose3 convention: a wheel pose built on the chassis heading has no error; one
    turned 2 degrees about nav z has an error of 2 degrees' worth."""
    rec, proto = sample
    inputs = GraphInputs(rec, proto, models, GraphConfig(nn=False))
    inp = inputs.epoch(10)
    prev = {ch.role: (np.zeros(3), inp.yaw_rad) for ch in inputs.chains}
    g, vals, _ = inputs.factors(inp, dict(prev, vehicle=np.array([1.0, 0.0])))
    att = [g.at(i) for i in range(g.size()) if isinstance(g.at(i), gtsam.AttitudeFactorPose3)]
    assert len(att) == 2
    for f in att:
        assert f.error(vals) < 1e-12
        turned = gtsam.Values(vals)
        key = f.keys()[0]
        pose = vals.atPose3(key)
        turned.update(key, gtsam.Pose3(gtsam.Rot3.Rz(np.deg2rad(2)).compose(pose.rotation()), pose.translation()))
        expected = 0.5 * (np.deg2rad(2) / inputs.cfg.heading_sigma_rad) ** 2
        assert f.error(turned) == pytest.approx(expected, rel=1e-3)


def _toy_inputs(cfg):
    """Two hubs of a rigid body driving an arc, with exact rolling distances and exact nav-frame
    network displacements (no IMU). The truth follows the rolling model's own discretisation."""
    K, dt, wheelbase = 40, 0.2, 0.3
    t = np.arange(K) * dt
    yaw = 0.3 + 0.4 * np.sin(0.5 * t)
    dist = 0.05 + 0.01 * np.cos(t)
    dist[0] = 0.0
    centre = np.zeros((K, 3))
    for k in range(1, K):
        mid = 0.5 * (yaw[k] + yaw[k - 1])
        centre[k] = centre[k - 1] + dist[k] * np.array([np.cos(mid), np.sin(mid), 0.0])
    levers = {"front": np.array([wheelbase / 2, 0.1, 0.0]), "rear": np.array([-wheelbase / 2, 0.1, 0.0])}

    def hub(role, k):
        c, s = np.cos(yaw[k]), np.sin(yaw[k])
        lx, ly, _ = levers[role]
        return centre[k] + np.array([c * lx - s * ly, s * lx + c * ly, 0.0])

    truth = {r: np.array([hub(r, k) for k in range(K)]) for r in levers}

    class ToyChain:
        def __init__(self, role):
            self.role, self.lever = role, levers[role]
            self.keys = {"front": (None, V, None, P, None), "rear": (None, V, None, Q, None)}[role]

    class ToyInputs(GraphInputs):
        def __init__(self):
            self.cfg, self.t, self.K = cfg, t, K
            self.chains = [ToyChain("front"), ToyChain("rear")]
            self.geometry = type("G", (), {"wheelbase_m": wheelbase})()

        def hub0(self, ch):
            return truth[ch.role][0].copy()

    def nn(role, k):
        from wmigraph.graph.builder import NNStep

        if k == 0:
            return []
        d = truth[role][k] - truth[role][k - 1]
        return [NNStep(k - 1, d[:2], np.eye(2) * 1e-4)]

    def epoch(k):
        chains = [
            type("CE", (), {"pims": [], "alpha_rad": 0.0, "gyr_s_radps": np.zeros(3), "nn": nn(r, k)})()
            for r in ("front", "rear")
        ]
        return EpochInputs(k, t[k], yaw[k], 0.0, dist[k] / dt, dist[k], 0.0, chains)

    return ToyInputs(), epoch, truth


@pytest.mark.parametrize("family", [None, "wc", "nn", "physics"])
def test_toy_two_chain_graph_recovers_the_truth(family):
    cfg = GraphConfig(imu=False, heading=False)
    if family:
        cfg = cfg.without(family)
    inputs, epoch, truth = _toy_inputs(cfg)
    graph, values, prev = gtsam.NonlinearFactorGraph(), gtsam.Values(), None
    rng = np.random.default_rng(0)
    for k in range(inputs.K):
        g, v, prev = inputs.factors(epoch(k), prev)
        graph.push_back(g)
        for key in v.keys():  # start away from the truth
            is_w = chr(gtsam.Symbol(key).chr()) == "w"
            x = v.atVector(key) if is_w else v.atPoint3(key)
            v.update(key, x + (np.array([0.02, 0.05]) if is_w else rng.normal(0, 0.01, len(x))))
        values.insert(v)
    est = gtsam.LevenbergMarquardtOptimizer(graph, values, gtsam.LevenbergMarquardtParams()).optimize()
    for role, key in (("front", P), ("rear", Q)):
        got = np.array([est.atPoint3(key(k)) for k in range(inputs.K)])
        assert np.abs(got[:, :2] - truth[role][:, :2]).max() < 1e-6, role
    if cfg.physics:
        assert np.allclose(est.atVector(VEHICLE(inputs.K - 1)), [1.0, 0.0], atol=1e-6)


def _factor_census(rec, proto, models, cfg):
    sm = BatchSmoother(rec, proto, models, cfg)
    graph, values = sm.build()
    kinds = collections.Counter(type(graph.at(i)).__name__ for i in range(graph.size()))
    chars = collections.Counter(chr(gtsam.Symbol(k).chr()) for k in values.keys())
    kinds["substeps"] = int(sm.inputs.substeps(np.arange(1, sm.inputs.K)).sum())  # ImuFactors per chain
    return kinds, chars


def test_ablation_flags_remove_their_factors(sample, models):
    rec, proto = sample
    full, full_keys = _factor_census(rec, proto, models, GraphConfig())
    K = len(proto.t_s)
    assert (
        full["ImuFactor"] == 2 * full["substeps"] and full["RangeFactor3"] == K and full["AttitudeFactorPose3"] == 2 * K
    )
    # Linear factors: the rolling hub step (K - 1 per chain), the rolling velocity (K per chain), the
    # hubs' level tie (K, the wheelbase family's).
    assert full["BetweenFactorPoint3"] > K and full["LinearContainerFactor"] == 2 * (K - 1) + 2 * K + K
    linear_left = {"wc": full["LinearContainerFactor"] - K, "physics": K}
    gone = {
        "wc": {"RangeFactor3"},
        "nn": {"BetweenFactorPoint3"},
        "heading": {"AttitudeFactorPose3"},
        "imu": {
            "ImuFactor",
            "BetweenFactorConstantBias",
            "ReferenceFrameFactorPoint3Pose3",
            "AttitudeFactorPose3",
            "BetweenFactorPose3",
        },
        "physics": {"BetweenFactorVector", "BetweenFactorPose3"},
        "gnss": set(),
    }  # off by default (tests/test_gnss.py counts its factors)
    # No rotation between consecutive epochs of one detected rest, on both chains.
    rests = rests_of(rec).intervals_s
    pairs = sum(int(np.sum((proto.t_s[1:] <= b) & (proto.t_s[:-1] >= a))) for a, b in rests)
    assert len(rests) == 2 and full["BetweenFactorPose3"] == 2 * pairs > 0
    for family in FAMILIES:
        if family == "priors":
            continue
        kinds, keys = _factor_census(rec, proto, models, GraphConfig().without(family))
        for name in gone[family]:
            assert kinds[name] == 0, (family, name)
        untouched = (
            set(full)
            - gone[family]
            - {
                "PriorFactorVector",
                "PriorFactorPose3",
                "PriorFactorPoint3",
                "PriorFactorConstantBias",
                "LinearContainerFactor",
                "substeps",
            }
        )
        for name in untouched:
            assert kinds[name] == full[name], (family, name)
        if family in linear_left:
            assert kinds["LinearContainerFactor"] == linear_left[family], family
        if family == "imu":
            assert set(keys) == {"p", "q", "w"}  # hubs and the vehicle scale/slip only
        if family == "physics":
            assert "w" not in keys


def test_substeps_follow_each_intervals_spin(sample, models):
    """An interval gets the IMU sub-states its own wheel spin needs, not the recording's fastest:
    with the rotation bound set below the sample's fastest interval, the fast intervals get two or
    more ImuFactors per chain and the slow ones one, and the graph holds exactly those."""
    rec, proto = sample
    inputs = GraphInputs(rec, proto, models)
    ks = np.arange(1, inputs.K)
    rot = np.max([np.maximum(np.abs(s[ks]), np.abs(s[ks - 1])) for s in inputs.spin], axis=0) * np.diff(inputs.t)
    bound = 0.5 * float(rot.max())
    cfg = GraphConfig(max_rotation_per_state_rad=bound)
    kinds, _ = _factor_census(rec, proto, models, cfg)
    bounded = GraphInputs(rec, proto, models, cfg)
    n = bounded.substeps(ks)
    assert np.array_equal(n, np.ceil(rot / bound).astype(int))
    spins = np.array([np.nan, 0.0, 20.0, 1e9, np.inf])  # unknown, still, 4 rad, faster than any bound
    assert substeps_for(GraphConfig(), spins, 0.2).tolist() == [1, 1, 2, MAX_SUBSTEPS, MAX_SUBSTEPS]
    assert n.min() == 1 and n.max() == 2 and kinds["ImuFactor"] == 2 * int(n.sum()) == 2 * kinds["substeps"]
    for k in (int(ks[np.argmax(n)]), int(ks[np.argmin(n)])):
        inp = bounded.epoch(k)
        assert len(inp.sub_t_s) == n[k - 1] - 1 and all(len(c.pims) == n[k - 1] for c in inp.chains)
        assert all(inputs.t[k - 1] < t < inputs.t[k] for t in inp.sub_t_s)


def test_isam2_final_equals_batch_and_running_is_causal(sample, models):
    rec, proto = sample
    batch = BatchSmoother(rec, proto, models).solve()
    sm = run_incremental(rec, proto, models)
    final, running = sm.final(), sm.running_result()
    assert np.sqrt(np.mean(np.sum((final.xy_n_m - batch.xy_n_m) ** 2, axis=1))) < 3e-3  # issue: 1 cm
    assert len(running.t_s) == len(proto.t_s) and np.isfinite(running.xy_n_m).all()
    assert np.all(np.isfinite(batch.cov_xy_m2)) and np.all(np.linalg.eigvalsh(batch.cov_xy_m2) > 0)
    with pytest.raises(Exception, match="expected epoch"):
        IncrementalSmoother(sm.inputs).push(sm.inputs.epoch(3))


def test_windowed_smoother_matches_the_whole_batch(sample, models, monkeypatch):
    """A recording past ``batch_max_s`` is smoothed in windows (forward on the earlier windows'
    marginal, backward by back-substitution given the later windows' answer): the same track as one
    batch solve within 1 cm (the issue's figure), with covariances, and the same track without
    them, each epoch's factors built once (a window starts with the overlap the one before built);
    a window as long as the recording is the batch itself."""
    rec, proto = sample
    batch = BatchSmoother(rec, proto, models, covariance_every=10).solve()
    span = float(proto.t_s[-1] - proto.t_s[0])
    cfg = GraphConfig.for_recording(
        rec, batch_max_s=0.0, window_s=span / 3, window_overlap_s=2.0, window_hold_below_mb=np.inf
    )
    # Every epoch built (forward, and again for the covariances) after its own previous epoch: the
    # heading it is handed is that epoch's.
    handed, factors = [], GraphInputs.factors

    def recording_factors(self, inp, prev):
        handed.append((prev["front"][1], self.yaw[inp.k - 1]) if inp.k else (None, None))
        return factors(self, inp, prev)

    monkeypatch.setattr(GraphInputs, "factors", recording_factors)
    res = BatchSmoother(rec, proto, models, cfg, covariance_every=10).solve()
    monkeypatch.undo()
    assert len(handed) > len(proto.t_s) and all(a == b for a, b in handed)
    assert res.stats["windows"] >= 3 and res.stats["back_substitute_s"] > 0  # 3+ windows, then backward
    d = np.linalg.norm(res.xy_n_m - batch.xy_n_m, axis=1)
    assert d.max() < 0.01, d.max()
    sampled = ~np.isnan(res.cov_xy_m2[:, 0, 0])
    assert np.array_equal(sampled, ~np.isnan(batch.cov_xy_m2[:, 0, 0]))
    assert np.all(np.linalg.eigvalsh(res.cov_xy_m2[sampled]) > 0)
    for i in (0, 1):  # the batch's covariance: the past's marginal and, backward, the future's
        ratio = np.sqrt(res.cov_xy_m2[sampled, i, i] / batch.cov_xy_m2[sampled, i, i])
        assert np.abs(ratio - 1).max() < 0.01, ratio
    built = []
    monkeypatch.setattr(GraphInputs, "factors", lambda self, inp, prev: built.append(inp.k) or factors(self, inp, prev))
    bare = BatchSmoother(rec, proto, models, cfg, covariance=False).solve()
    monkeypatch.undo()
    assert built == list(range(len(proto.t_s)))
    assert np.array_equal(bare.xy_n_m, res.xy_n_m)
    # The Bayes nets on disk as arrays (past the memory budget: here at once), back-substituted by
    # the smoother's own loop: the same track as GTSAM's back-substitution of the held ones.
    spilled = BatchSmoother(rec, proto, models, dataclasses.replace(cfg, window_hold_below_mb=0.0), covariance=False)
    spilled = spilled.solve()
    assert bare.stats["windows_spilled"] == 0 and spilled.stats["windows_spilled"] == spilled.stats["windows"] - 1
    assert np.abs(spilled.xy_n_m - bare.xy_n_m).max() < 1e-9
    whole = GraphConfig.for_recording(rec, batch_max_s=0.0, window_s=2 * span)
    one = BatchSmoother(rec, proto, models, whole, covariance=False).solve()
    assert one.stats["windows"] == 1 and np.abs(one.xy_n_m - batch.xy_n_m).max() < 1e-9


def test_the_hubs_heights_are_tied_to_first_order(sample, models):
    """The wheelbase's range holds the front hub's height above the rear's to second order only
    (mirror-image solutions on a long run); the level tie gives it first-order information: with it
    the smoothed height difference's marginal std is at most wheelbase x level_sigma_rad, without
    it (level_sigma_rad 0) several times that, and the tie is a linear factor, its error exactly
    0.5 (dz / sigma)^2."""
    rec, proto = sample
    K = len(proto.t_s)
    stds = {}
    for level in (0.1, 0.0):
        cfg = GraphConfig.for_recording(rec, level_sigma_rad=level)
        sm = BatchSmoother(rec, proto, models, cfg, covariance=False)
        sm.solve()
        cov = gtsam.Marginals(sm.graph, sm.estimate).jointMarginalCovariance([P(K - 1), Q(K - 1)]).fullMatrix()
        a = np.array([0, 0, 1, 0, 0, -1.0])  # z of the front hub - z of the rear hub
        stds[level] = float(np.sqrt(a @ cov @ a))
    sigma = rec.geometry.wheelbase_m * 0.1
    assert stds[0.1] <= sigma and stds[0.0] > 3 * stds[0.1], stds
    inputs = GraphInputs(rec, proto, models, GraphConfig.for_recording(rec))
    g, _, _ = inputs.factors(inputs.epoch(0), None)
    ties = [g.at(i) for i in range(g.size()) if isinstance(g.at(i), gtsam.LinearContainerFactor)]
    ties = [f for f in ties if set(f.keys()) == {P(0), Q(0)}]
    assert len(ties) == 1
    x = gtsam.Values()
    x.insert(P(0), np.array([0.3, -0.2, 0.012]))
    x.insert(Q(0), np.array([0.1, -0.2, 0.002]))
    assert ties[0].error(x) == pytest.approx(0.5 * (0.010 / sigma) ** 2, rel=1e-9)


def test_window_prior_is_the_marginal_without_its_constant(sample, models):
    """The prior a window hands the next is the marginal of what it eliminated: the information
    matrix and vector of the factors that elimination leaves on the separator, without their constant
    (the eliminated part's residual, which would loosen the next window's relative LM tolerance)."""
    rec, proto = sample
    span = float(proto.t_s[-1] - proto.t_s[0])
    ws = WindowedSmoother(GraphInputs(rec, proto, models, GraphConfig(batch_max_s=0.0)), span / 3, 2.0, False)
    ws._stats = collections.defaultdict(float)
    graph, values, epoch_graphs, _ = ws._window(0, ws.W, (gtsam.NonlinearFactorGraph(), gtsam.Values()), None)
    est = gtsam.LevenbergMarquardtOptimizer(graph, values, gtsam.LevenbergMarquardtParams()).optimize()
    keep = ws.W - ws.O
    old, separator = split_keys(gtsam.NonlinearFactorGraph(), epoch_graphs, keep)
    prior, lin_point = ws._onto(epoch_graphs[:keep], separator, est, "test")
    marginal = prior.linearize(lin_point)
    whole = gtsam.NonlinearFactorGraph()
    for g in epoch_graphs[:keep]:
        whole.push_back(g)
    _, left = whole.linearize(est).eliminatePartialMultifrontal(sorted(old - set(separator)))
    assert left.error(left.optimize()) > 1.0  # a constant to drop
    assert marginal.error(marginal.optimize()) < 1e-9
    order = gtsam.Ordering(separator)
    (H, eta), (H_left, eta_left) = marginal.hessian(order), left.hessian(order)
    np.testing.assert_allclose(H, H_left, rtol=0, atol=1e-9 * np.abs(H_left).max())
    np.testing.assert_allclose(eta, eta_left, rtol=0, atol=1e-9 * np.abs(eta_left).max())


def test_fixed_lag_runs_and_stays_close(sample, models):
    rec, proto = sample
    sm = run_incremental(rec, proto, models, GraphConfig.for_recording(rec, fixed_lag_s=3.0))
    assert len(sm.running) == len(proto.t_s)
    full = run_incremental(rec, proto, models).running_result()
    lagged = sm.running_result()
    assert np.sqrt(np.mean(np.sum((lagged.xy_n_m - full.xy_n_m) ** 2, axis=1))) < 0.05
    # The fixed-lag smoothed track covers every epoch, not only those left in the window.
    smoothed = sm.final()
    assert len(smoothed.t_s) == len(proto.t_s) and np.isfinite(smoothed.xy_n_m).all()
    batch = BatchSmoother(rec, proto, models).solve()

    def rms(a):
        return np.sqrt(np.mean(np.sum((a.xy_n_m - batch.xy_n_m) ** 2, axis=1)))

    assert rms(smoothed) < rms(lagged)  # smoothing inside the lag improves on the online estimate


def test_smooth_command_writes_tum_and_csv(tmp_path, tiny_models):
    from evo.tools import file_interface
    from typer.testing import CliRunner

    from wmigraph.cli import app

    out = tmp_path / "smoothed"
    result = CliRunner().invoke(app, ["smooth", "--data", str(SAMPLE), "--models", str(tiny_models), "--out", str(out)])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(out / "sample_test_00" / "trajectory.csv")
    assert len(table) == 151 and np.isfinite(table[["x_m", "y_m", "cov_xx_m2", "cov_yy_m2"]].to_numpy()).all()
    assert file_interface.read_tum_trajectory_file(out / "sample_test_00" / "trajectory.tum").num_poses == 151
    assert (out / "config.yaml").is_file() and (out / "summary.csv").is_file()
    inc = tmp_path / "inc"
    result = CliRunner().invoke(
        app, ["smooth", "--data", str(SAMPLE), "--models", str(tiny_models), "--out", str(inc), "--incremental"]
    )
    assert result.exit_code == 0, result.output
    a = pd.read_csv(inc / "sample_test_00" / "trajectory.csv")
    assert np.abs(a[["x_m", "y_m"]].to_numpy() - table[["x_m", "y_m"]].to_numpy()).max() < 3e-3


def test_graph_without_a_chassis_imu_is_refused(sample, models):
    import dataclasses

    rec, proto = sample
    no_chassis = dataclasses.replace(rec, imus={n: s for n, s in rec.imus.items() if n != "chassis"})
    with pytest.raises(Exception, match="chassis"):
        GraphInputs(no_chassis, proto, models)


def test_readme_incremental_snippet_runs(sample, models):
    import re

    from conftest import REPO

    block = re.search(
        r"## Smoothing \(the factor graph\).*?```python\n(.*?)```", (REPO / "README.md").read_text(), re.S
    ).group(1)
    rec, proto = sample
    scope = {"recording": rec, "protocol": proto, "models": models}
    exec(block, scope)
    est = scope["est"]
    assert est.k == len(proto.t_s) - 1 and np.isfinite(est.xy_n_m).all() and np.isfinite(est.cov_xy_m2).all()


def test_an_indeterminate_graph_is_an_error_naming_epoch_and_family(sample, models):
    """Hubs with nothing but a first prior: both solvers refuse, naming the epoch and families."""
    from wmigraph.graph.smoother import GraphSolveError

    rec, proto = sample
    cfg = GraphConfig(imu=False, nn=False, physics=False, heading=False, wc=False)
    with pytest.raises(GraphSolveError, match=r"indeterminate system at epoch \d+ \((front|rear) hub"):
        BatchSmoother(rec, proto, models, cfg, covariance=False).solve()
    with pytest.raises(
        GraphSolveError, match=r"graph_isam2 epoch 1: indeterminate system at epoch 1 \((front|rear) hub"
    ):
        run_incremental(rec, proto, models, cfg)


def test_vehicle_graph_settings_reach_every_graph_method(sample):
    import dataclasses

    rec, _ = sample
    bare = dataclasses.replace(rec, meta={k: v for k, v in rec.meta.items() if k != "graph_config"})
    tuned = dataclasses.replace(rec, meta={**bare.meta, "graph_config": {"acc_noise_inflate": 1000.0}})
    assert GraphConfig.for_recording(bare) == GraphConfig()
    cfg = GraphConfig.for_recording(tuned)
    assert cfg.acc_noise_inflate == 1000.0 and cfg.without("wc").acc_noise_inflate == 1000.0
    assert GraphConfig.for_recording(tuned, acc_noise_inflate=5.0).acc_noise_inflate == 5.0
    typo = dataclasses.replace(rec, meta={**bare.meta, "graph_config": {"slip_prior_": 0.1}})
    with pytest.raises(WmigraphError, match=r"sample_test_00: graph_config\.slip_prior_ .*not a GraphConfig field"):
        GraphConfig.for_recording(typo)


def test_simulated_recordings_carry_their_vehicles_graph_settings(sample):
    """The ROSbot preset's GNSS-graph settings reach its recordings and the GNSS graphs, not the others."""
    import dataclasses

    from wmigraph.graph.methods import _gnss_config

    rec, _ = sample
    preset = load_preset("vehicles", rec.meta["vehicle"])
    assert rec.meta["gnss_graph_config"] == preset["gnss_graph_config"] and "graph_config" not in rec.meta
    assert GraphConfig.for_recording(rec) == GraphConfig()
    assert GraphConfig.for_gnss_recording(rec).slip_prior == preset["gnss_graph_config"]["slip_prior"] != 0.0
    assert _gnss_config(rec).over_spin_smoothing_radps == preset["gnss_graph_config"]["over_spin_smoothing_radps"]
    typo = dataclasses.replace(rec, meta={**rec.meta, "gnss_graph_config": {"slipprior": 0.1}})
    with pytest.raises(WmigraphError, match=r"gnss_graph_config\.slipprior .*not a GraphConfig field"):
        _gnss_config(typo)


def test_the_over_spin_regressor_is_the_vehicles_smoothed_turn_rate(sample):
    """The same rolled distance; the regressor sqrt(w^2 + c^2) - c of the yaw rate w weighs each
    metre rolled less than |w| does, by between 0 and c."""
    rec, proto = sample
    c = GraphConfig.for_gnss_recording(rec).over_spin_smoothing_radps
    assert c > 0.0  # the ROSbot preset's, for its GNSS graphs
    sharp = GraphInputs(rec, proto, {}, GraphConfig.for_recording(rec, nn=False))
    smooth = GraphInputs(rec, proto, {}, GraphConfig.for_recording(rec, nn=False, over_spin_smoothing_radps=c))
    np.testing.assert_array_equal(sharp.dist, smooth.dist)
    less = np.diff(sharp.slip_dist) - np.diff(smooth.slip_dist)
    # (to 10 nm: at rest the rolling speed is noise about zero, either sign)
    assert less.min() >= -1e-8 and np.all(less <= c * np.abs(np.diff(sharp.dist)) + 1e-8) and less.max() > 1e-4


def test_a_calibrated_radius_scale_prior_scales_the_rolled_distance(sample, models):
    # Rolling factors only (no IMU chains, no network): the track's length follows the prior.
    rec, proto = sample

    def length_m(**prior):
        cfg = GraphConfig(imu=False, nn=False, rho_sigma=1e-6, slip_sigma=1e-6, rho_rw=1e-9, slip_rw=1e-9, **prior)
        xy = BatchSmoother(rec, proto, models, cfg, covariance=False).solve().xy_n_m
        return path_length_m(xy)

    assert length_m(rho_prior=1.02) / length_m() == pytest.approx(1.02, abs=2e-3)


def test_config_override_types_values_and_names_unknown_fields():
    assert GraphConfig.override("rho_rw=1e-5") == {"rho_rw": 1e-5}
    assert GraphConfig.override("nn=false") == {"nn": False} and GraphConfig.override("wc=1") == {"wc": True}
    assert GraphConfig.override("lm_max_iterations=7") == {"lm_max_iterations": 7}
    assert GraphConfig.override("nn_var_inflate=3") == {"nn_var_inflate": 3.0}  # default None: a float
    with pytest.raises(WmigraphError, match="'rho_rv' is not a GraphConfig field"):
        GraphConfig.override("rho_rv=1e-5")


def test_rolling_chords_at_once_are_the_chord_of_each_interval():
    """The gate's vectorised chord geometry (``_rolling_chords``, all of a chain's network steps at
    once) is the per-epoch factors' ``_rolling_chord`` (kept scalar: it runs on every epoch's
    build), interval by interval, across the -pi/pi wrap too."""
    from wmigraph.graph.builder import _rolling_chord, _rolling_chords

    rng = np.random.default_rng(5)
    lever = np.array([0.12, -0.09, 0.03])
    yaw0 = rng.uniform(-np.pi, np.pi, 50)
    yaw1 = np.concatenate([yaw0[:-2] + rng.normal(0.0, 0.2, 48), [np.pi - 0.01, -np.pi + 0.01]])
    yaw0[-2:] = [-np.pi + 0.01, np.pi - 0.01]
    fwd, rigid, Fm = _rolling_chords(lever, yaw0, yaw1)
    for m in range(len(yaw0)):
        f, r, F = _rolling_chord(lever, yaw0[m], yaw1[m])
        np.testing.assert_allclose(fwd[m], f, atol=1e-15)
        np.testing.assert_allclose(rigid[m], r, atol=1e-15)
        np.testing.assert_allclose(Fm[m], F, atol=1e-15)


def test_ackermann_rolling_is_the_bicycle_model_and_skid_steer_is_not(sample, models):
    """A car turning on a circle about its rear axle's centre (the kinematic bicycle model): each
    hub's step as the rolling factor predicts it (the body's x-velocity along the mean heading plus
    the lever arm's turn about the point that does not slide) is the hub's true step with
    ``ackermann``, and off by the centre's side-slide without; the front wheel's steering angle is
    its hub velocity's direction."""
    from types import SimpleNamespace

    from wmigraph.frames import rot_z
    from wmigraph.graph.builder import _rolling_chord, body_speed_mps

    rec, proto = sample
    v_mps, omega_radps, dt_s = 3.0, 0.4, 0.2  # rear axle centre speed, yaw rate
    L = rec.geometry.wheelbase_m
    misses = {}
    for ackermann in (True, False):
        inputs = GraphInputs(rec, proto, models, GraphConfig(nn=False, ackermann=ackermann))
        err = 0.0
        for ch in inputs.chains:
            from_rear = ch.lever + np.array([0.5 * L, 0.0, 0.0])  # the hub from the rear axle centre

            def hub_at(t):  # the rear axle centre on its circle of radius v / omega, the hub rigidly
                psi = omega_radps * t
                centre = (v_mps / omega_radps) * np.array([np.sin(psi), 1.0 - np.cos(psi), 0.0])
                return centre + rot_z(psi) @ from_rear

            truth = (hub_at(dt_s) - hub_at(0.0))[:2]
            fwd, rigid, _ = _rolling_chord(inputs._roll_lever(ch), 0.0, omega_radps * dt_s)
            # The rolled distance D is the body's x-velocity at the axis (the rear axle centre's speed).
            err = max(err, float(np.linalg.norm(fwd * v_mps * dt_s + rigid - truth)))
            inp = SimpleNamespace(speed_mps=v_mps, yaw_rate_radps=omega_radps)
            vel = np.array([v_mps - omega_radps * from_rear[1], omega_radps * from_rear[0]])  # the hub's, body frame
            if ackermann and ch.role == "front":
                assert inputs._steer_rad(ch, inp) == pytest.approx(np.arctan2(vel[1], vel[0]), abs=1e-12)
                # Reversing on the same circle: the wheel plane is the same line.
                back = SimpleNamespace(speed_mps=-v_mps, yaw_rate_radps=-omega_radps)
                assert inputs._steer_rad(ch, back) == pytest.approx(inputs._steer_rad(ch, inp), abs=1e-12)
            else:
                assert inputs._steer_rad(ch, inp) == 0.0
            if ackermann:  # the wheel rolls at its hub's speed: the body's forward speed back from it
                speed = body_speed_mps(np.linalg.norm(vel), omega_radps, ch.lever, inputs._steered_turn_x_m)
                assert speed == pytest.approx(v_mps, abs=1e-12)
        misses[ackermann] = err
    # Bicycle model: the chord's second-order term only (R dpsi^3 / 24 = 0.4 mm); skid steer: the
    # centre's side-slide, omega (L / 2) dt.
    assert misses[True] < 1e-3
    assert misses[False] > 0.5 * omega_radps * 0.5 * L * dt_s


def test_piecewise_spline_is_the_whole_streams_spline():
    """The preintegration's spline through pieces of a stream gives the values of scipy's spline
    through all of it (to rounding), inside, across pieces and at both ends, in any query order."""
    from scipy.interpolate import CubicSpline

    from wmigraph.graph.preintegration import PiecewiseSpline

    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.007, 0.009, 20000))  # 120 Hz with jitter
    y = np.column_stack([np.sin(3 * t), np.cos(0.7 * t)]) + 0.01 * rng.normal(size=(len(t), 2))
    whole, pieces = CubicSpline(t, y, axis=0), PiecewiseSpline(t, y)
    queries = [np.sort(rng.uniform(t[i], t[min(len(t) - 1, i + 300)], 200)) for i in range(0, len(t), 2500)]
    queries += [np.array([t[0], t[1] - 1e-4]), np.array([t[-1]]), np.linspace(t[0], t[-1], 999), np.array([t[9000]])]
    for q in queries + queries[::-1]:
        assert np.abs(pieces(q) - whole(q)).max() <= 1e-12 * np.abs(y).max()
    assert pieces(np.array([])).shape == (0, 2)
