"""GNSS fixes: file format, simulated receivers, the outage protocol, the GNSS-aided graphs."""

import dataclasses

import gtsam
import numpy as np
import pytest
from conftest import sim_config

from wmigraph.errors import DataError, WmigraphError
from wmigraph.metrics import prmse_m
from wmigraph.outages import OutageSchedule, in_outage, outage_errors, withhold
from wmigraph.protocol import Protocol
from wmigraph.recording import GnssFixes
from wmigraph.recording_io import read_recording, write_recording
from wmigraph.sim.simulator import simulate_run


def _gnss_run(receiver="rtk", duration_s=70, **extra):
    cfg = sim_config(
        duration_s=duration_s,
        course="random",
        leg_length_m=[6, 10],
        turn_deg=[60, 120],
        turn_radius_m=[0.8, 1.2],
        speed_mps=[0.4, 0.6],
        axis_heading_deg=[0, 90],
        **extra,
    )
    from wmigraph.sim.gnss_receiver import receiver_config

    cfg.gnss = receiver_config({}, receiver)
    spec, ss = cfg.runs()[0]
    return simulate_run(cfg, spec, ss).recording


@pytest.fixture(scope="module")
def rtk_run():
    return _gnss_run("rtk")


def test_gnss_file_round_trip_marks_bad_fixes(tmp_path, rtk_run):
    folder = write_recording(rtk_run, tmp_path / "rec")
    back = read_recording(folder)
    assert np.allclose(back.gnss.pos_n_m, rtk_run.gnss.pos_n_m, atol=1e-4)
    assert np.allclose(back.gnss.lever_arm_b_m, rtk_run.gnss.lever_arm_b_m)
    lines = (folder / "gnss.csv").read_text().splitlines()
    lines[5] = lines[5].split(",")[0] + ",nan,1,2,0.02,0.03"  # a NaN fix
    lines[8] = lines[8].split(",", 1)[0] + ",1,2,3,0,0.03"  # a zero sigma
    (folder / "gnss.csv").write_text("\n".join(lines) + "\n")
    back = read_recording(folder)
    assert len(back.gnss) == len(rtk_run.gnss) - 2
    assert back.meta["defects"]["gnss"] == {"bad_fixes": 2}


def test_gnss_without_lever_arm_is_refused_naming_the_field(tmp_path, rtk_run):
    import json

    folder = write_recording(rtk_run, tmp_path / "rec")
    meta = json.loads((folder / "meta.json").read_text())
    del meta["gnss_lever_arm_m"]
    (folder / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DataError, match="gnss_lever_arm_m.*missing"):
        read_recording(folder)


def test_receiver_error_correlation_is_read_and_taken_by_the_gnss_graphs(tmp_path, rtk_run):
    """The receiver's stated error correlation time travels with its fixes (file, outages) and
    sets the GNSS graphs' fix model; an explicit setting still wins; without one, the graph's own."""
    import json

    from wmigraph.graph.builder import GraphConfig

    assert rtk_run.gnss.error_correlation_s == 1.0  # the simulated RTK receiver states its 1 s
    folder = write_recording(rtk_run, tmp_path / "rec")
    back = read_recording(folder)
    assert back.gnss.error_correlation_s == 1.0
    given = withhold(back, np.array([[20.0, 40.0]]))
    assert given.gnss.error_correlation_s == 1.0
    assert GraphConfig.for_gnss_recording(given).gnss_correlation_s == 1.0
    assert GraphConfig.for_gnss_recording(given, gnss_correlation_s=60.0).gnss_correlation_s == 60.0
    silent = dataclasses.replace(back, gnss=dataclasses.replace(back.gnss, error_correlation_s=None))
    assert GraphConfig.for_gnss_recording(silent).gnss_correlation_s == GraphConfig().gnss_correlation_s
    assert "gnss_error_correlation_s" not in json.loads(
        (write_recording(silent, tmp_path / "silent") / "meta.json").read_text()
    )
    meta = json.loads((folder / "meta.json").read_text())
    for bad in (-1.0, "soon", [1.0, 2.0]):
        (folder / "meta.json").write_text(json.dumps({**meta, "gnss_error_correlation_s": bad}))
        with pytest.raises(DataError, match="meta.json.*gnss_error_correlation_s"):
            read_recording(folder)


def test_the_antenna_place_along_the_car_is_estimated_when_asked(rtk_run):
    """A lever arm stated 0.3 m too far forward: with ``gnss_lever_x_sigma_m`` the GNSS graphs
    find the offset (smoothed and online, reported with its std) and the track is as good as with
    the right lever arm; as stated, the turns drag the track by decimetres."""
    from wmigraph.graph.methods import graph_gnss, graph_gnss_isam2

    wrong = dataclasses.replace(
        rtk_run, gnss=dataclasses.replace(rtk_run.gnss, lever_arm_b_m=rtk_run.gnss.lever_arm_b_m + [0.3, 0.0, 0.0])
    )
    asked = dataclasses.replace(
        wrong,
        meta={**wrong.meta, "gnss_graph_config": {**wrong.meta["gnss_graph_config"], "gnss_lever_x_sigma_m": 0.5}},
    )
    proto, truth = Protocol.from_recording(rtk_run), rtk_run.ground_truth.score_xy_n_m
    assert prmse_m(truth, graph_gnss(wrong, proto, {}).xy_n_m) > 0.15
    for method in (graph_gnss, graph_gnss_isam2):
        traj = method(asked, proto, {})
        (row,) = [c for c in traj.calibration if c["quantity"] == "antenna_x_offset"][-1:]
        assert abs(row["value"] + 0.3) < 0.03 and 0 < row["std"] < 0.03 and row["unit"] == "m"
        assert prmse_m(truth, traj.xy_n_m) < 0.03


def test_receivers_draw_their_errors_and_leave_the_imus_alone():
    rtk, std = _gnss_run("rtk"), _gnss_run("standard")
    assert np.array_equal(rtk.imus["chassis"].gyr_radps, std.imus["chassis"].gyr_radps)
    gt = rtk.ground_truth
    lever = rtk.gnss.lever_arm_b_m
    for rec, lo, hi in ((rtk, 0.005, 0.05), (std, 0.5, 5.0)):
        f = rec.gnss
        sel = np.isin(np.round(gt.t_s, 6), np.round(f.t_s, 6))
        yaw = gt.exact_yaw_rad[sel]
        antenna = gt.exact_xy_n_m[sel] + np.column_stack(
            [np.cos(yaw) * lever[0] - np.sin(yaw) * lever[1], np.sin(yaw) * lever[0] + np.cos(yaw) * lever[1]]
        )
        keep = np.isin(np.round(f.t_s, 6), np.round(gt.t_s[sel], 6))
        err = np.linalg.norm(f.pos_n_m[keep, :2] - antenna, axis=1)
        assert lo < np.median(err) < hi
    again = _gnss_run("standard")
    assert np.array_equal(again.gnss.pos_n_m, std.gnss.pos_n_m)


def test_outage_schedule():
    s = OutageSchedule.parse("30:45:30")
    iv = s.intervals(100.0, 260.0)
    assert iv.tolist() == [[130.0, 160.0], [175.0, 205.0], [220.0, 250.0]]
    assert OutageSchedule.parse("60:180").intervals(0.0, 590.0).tolist() == [[180.0, 240.0], [360.0, 420.0]]
    assert OutageSchedule.parse("10-20,40-50").intervals(5.0, 50.0).tolist() == [[15.0, 25.0]]
    for bad in ("30", "45:30", "a:b", "20-10"):
        with pytest.raises(WmigraphError, match="--gnss-outages"):
            OutageSchedule.parse(bad)
    assert in_outage(np.array([129.0, 130.0, 160.0, 161.0]), iv).tolist() == [False, True, True, False]


def test_outage_errors_per_outage():
    t = np.arange(0, 100, 0.2)
    truth = np.column_stack([0.5 * t, np.zeros_like(t)])
    est = truth.copy()
    inside = (t >= 20) & (t <= 50)
    est[inside, 1] = (t[inside] - 20) * 0.1  # drifts 3 m over the outage
    (row,) = outage_errors(t, truth, est, np.array([[20.0, 50.0]]))
    assert row["distance_m"] == pytest.approx(15.0, abs=0.3)
    assert row["max_err_m"] == pytest.approx(3.0, abs=1e-6)
    assert row["final_err_m"] == pytest.approx(3.0, abs=1e-6)
    assert row["max_err_pct"] == pytest.approx(20.0, rel=0.03)


def test_gnss_family_adds_one_robust_fix_per_fix_and_the_heading_state(rtk_run):
    from collections import Counter

    from wmigraph.graph.builder import VEHICLE, GraphConfig
    from wmigraph.graph.smoother import BatchSmoother

    proto = Protocol.from_recording(rtk_run)
    sm = BatchSmoother(rtk_run, proto, {}, GraphConfig(nn=False, gnss=True, gnss_correlation_s=0.0), covariance=False)
    graph, values = sm.build()
    kinds = Counter(type(graph.at(i)).__name__ for i in range(graph.size()))
    inside = np.sum((rtk_run.gnss.t_s >= proto.t_s[0]) & (rtk_run.gnss.t_s <= proto.t_s[-1]))
    assert kinds["PriorFactorPoint2"] == inside > 50
    assert values.atVector(VEHICLE(0)).shape == (5,)
    plain, plain_values = BatchSmoother(rtk_run, proto, {}, GraphConfig(nn=False), covariance=False).build()
    assert plain_values.atVector(VEHICLE(0)).shape == (2,)
    assert "PriorFactorPoint2" not in Counter(type(plain.at(i)).__name__ for i in range(plain.size()))
    # Fixes between epochs (a receiver on its own clock) and the Gauss-Markov error states: one
    # robust prior per fix still, every key constrained, and the solve lands near the truth.
    # 5 Hz fixes 0.07 s after the epochs (WID-like): each interval's antennas are shared by two fixes.
    f = rtk_run.gnss
    t5 = np.arange(f.t_s[0], f.t_s[-1], 0.2) + 0.07
    pos5 = np.column_stack([np.interp(t5, f.t_s, f.pos_n_m[:, a]) for a in range(3)])
    shifted = dataclasses.replace(
        rtk_run, gnss=GnssFixes(t5, pos5, np.full(len(t5), 0.02), np.full(len(t5), 0.03), f.lever_arm_b_m), derived={}
    )
    sm = BatchSmoother(
        shifted,
        proto,
        {},
        GraphConfig(nn=False, gnss=True, gnss_correlation_s=30.0, lm_diagonal_damping=True),
        covariance=False,
    )
    graph, values = sm.build()
    kinds = Counter(type(graph.at(i)).__name__ for i in range(graph.size()))
    inside = np.sum((shifted.gnss.t_s >= proto.t_s[0]) & (shifted.gnss.t_s <= proto.t_s[-1]))
    chars = Counter(chr(gtsam.Symbol(key).chr()) for key in values.keys())
    assert kinds["PriorFactorPoint2"] == inside + 1  # + the first error state's prior
    assert chars["n"] == chars["m"] == chars["r"] == inside and chars["a"] >= inside
    res = sm.solve()
    assert prmse_m(rtk_run.ground_truth.score_xy_n_m, res.xy_n_m) < 0.05


def test_methods_never_see_the_withheld_fixes(rtk_run):
    """Poisoning the fixes inside the outages changes no method's output."""
    from wmigraph.pipeline import METHODS

    t0 = rtk_run.ground_truth.t_s[0]
    iv = OutageSchedule.parse("20:40:25").intervals(t0, rtk_run.ground_truth.t_s[-1])
    poisoned = dataclasses.replace(
        rtk_run, gnss=dataclasses.replace(rtk_run.gnss, pos_n_m=rtk_run.gnss.pos_n_m.copy()), derived={}
    )
    poisoned.gnss.pos_n_m[in_outage(poisoned.gnss.t_s, iv)] += 1000.0
    proto = Protocol.from_recording(rtk_run)
    for method in ("gnss_odometry", "gnss_odometry_closed", "graph_gnss", "gnss_ins_chassis"):
        a = METHODS[method][0](withhold(rtk_run, iv), proto, {})
        b = METHODS[method][0](withhold(poisoned, iv), proto, {})
        assert np.array_equal(a.xy_n_m, b.xy_n_m), method


def test_gnss_graph_bridges_an_outage_better_than_gnss_odometry(rtk_run):
    from wmigraph.baselines.gnss_odometry import gnss_odometry
    from wmigraph.graph.methods import graph_gnss, graph_gnss_isam2

    gt = rtk_run.ground_truth
    iv = OutageSchedule.parse("30:60:25").intervals(gt.t_s[0], gt.t_s[-1])
    rec, proto = withhold(rtk_run, iv), Protocol.from_recording(rtk_run)
    err = {
        m.__name__: outage_errors(gt.t_s, gt.score_xy_n_m, m(rec, proto, {}).xy_n_m, iv)[0]["max_err_m"]
        for m in (gnss_odometry, graph_gnss, graph_gnss_isam2)
    }
    assert err["graph_gnss"] < 0.15
    assert err["graph_gnss"] < err["gnss_odometry"]
    assert err["graph_gnss_isam2"] < 2 * err["gnss_odometry"]


def test_gnss_methods_without_fixes_fail_clearly(sample):
    from wmigraph.baselines.gnss_odometry import gnss_odometry
    from wmigraph.graph.methods import graph_gnss

    rec, proto = sample
    for method in (gnss_odometry, graph_gnss):
        with pytest.raises(WmigraphError, match="gnss.csv"):
            method(rec, proto, {})


def test_evaluate_under_the_outage_protocol_writes_outages_and_calibration(tmp_path, rtk_run):
    import pandas as pd

    from wmigraph.outages import OUTAGE_COLUMNS
    from wmigraph.pipeline import CALIBRATION_COLUMNS, EvaluationPipeline

    data = write_recording(rtk_run, tmp_path / "data" / rtk_run.name)
    out = tmp_path / "res"
    methods = ["wheel_odometry", "gnss_odometry", "graph_gnss", "graph_gnss_isam2"]
    EvaluationPipeline(str(data.parent), out, None, methods, progress=False, gnss_outages="20:40:25").run()
    outages = pd.read_csv(out / "outages.csv")
    assert list(outages.columns) == OUTAGE_COLUMNS and set(outages.method) == set(methods)
    assert (
        (outages.outage_start_s == 25).all() and (outages.outage_len_s == 20).all() and (outages.distance_m > 5).all()
    )
    cal = pd.read_csv(out / "calibration.csv")
    assert list(cal.columns) == CALIBRATION_COLUMNS and set(cal.method) == {"graph_gnss", "graph_gnss_isam2"}
    rho = cal[(cal.method == "graph_gnss") & (cal.quantity == "radius_scale")]
    assert len(rho) == 1 and 0.97 < rho.value.iloc[0] < 1.03 and 0 < rho["std"].iloc[0] < 0.03
    report = (out / "report.md").read_text()
    import yaml

    config = yaml.safe_load((out / "config.yaml").read_text())
    assert (
        "## GNSS outages" in report
        and config["gnss_outages"] == "20:40:25"
        and "--gnss-outages 20:40:25" in config["command"]
    )
    assert (out / "figures" / f"{rtk_run.name}_envelope.png").is_file()
    # What the graphs calibrated, and how the online estimate converged (table and figure).
    section = report.split("## What the GNSS graphs estimated of the vehicle")[1]

    def cells(prefix):  # the cells of the one row that starts so: [(value, std) or None]
        (row,) = [line for line in section.splitlines() if line.startswith(prefix)]
        return [tuple(map(float, c.split("+-"))) if c.strip() else None for c in row.split("|")[3:-1]]

    def shown(cell, value, std):  # the value to 5 digits, its std to 2
        return abs(cell[0] - value) <= 1e-4 * abs(value) and abs(cell[1] - std) <= 0.05 * std

    final = cal[(cal.method == "graph_gnss_isam2") & (cal.quantity == "radius_scale")].sort_values("t_s").iloc[-1]
    smoothed, online = cells(f"| {rtk_run.name} | radius_scale [r_eff/r_nominal] |")
    assert shown(smoothed, rho.value.iloc[0], rho["std"].iloc[0]) and shown(online, final.value, final["std"])
    converged = cells(f"| {rtk_run.name} | radius_scale |")  # 1, 2, 5, 10 minutes and the end
    assert converged[0] is not None and converged[1:4] == [None] * 3  # 70 s long: no 2-minute estimate
    assert converged[4] == online
    assert (out / "figures" / f"{rtk_run.name}_calibration.png").is_file()


def test_morpinet_restarted_restarts_at_the_gap(rtk_run, tiny_models):
    from wmigraph.baselines.gnss_odometry import morpinet_restarted
    from wmigraph.baselines.morpinet import morpinet
    from wmigraph.training import load_model

    models = {"dnet": load_model(tiny_models / "dnet.pt", expected_type="dnet")}
    gt = rtk_run.ground_truth
    iv = OutageSchedule.parse("20:40:25").intervals(gt.t_s[0], gt.t_s[-1])
    rec, proto = withhold(rtk_run, iv), Protocol.from_recording(rtk_run)
    plain, restarted = morpinet(rec, proto, models), morpinet_restarted(rec, proto, models)
    # Where fixes come it is the fix (the antenna's lever arm is vertical here) ...
    t_fix = rec.gnss.t_s
    at_fix = np.isin(np.round(gt.t_s, 6), np.round(t_fix, 6))
    fix_xy = np.column_stack([np.interp(gt.t_s[at_fix], t_fix, rec.gnss.pos_n_m[:, a]) for a in (0, 1)])
    assert np.allclose(restarted.xy_n_m[at_fix], fix_xy, atol=1e-9)
    # ... and across the outage it starts again from the last fix: better than from the start.
    err = lambda tr: outage_errors(gt.t_s, gt.score_xy_n_m, tr.xy_n_m, iv)[0]["max_err_m"]  # noqa: E731
    assert err(restarted) < err(plain)


def test_heading_bias_prior_is_what_the_rests_leave(rtk_run):
    """The heading state's residual chassis z bias starts as uncertain as the rests left it (a few
    thousandths of a deg/s here), not at the loose fixed prior, which an online graph fitted to its
    first seconds of fixes; without a rest it is that prior; far from every rest the random walk
    makes it wider."""
    from wmigraph.graph.builder import GraphConfig, GraphInputs
    from wmigraph.heading import chassis_imu
    from wmigraph.rest import Rests, gyro_bias_std_radps, rests_of

    proto = Protocol.from_recording(rtk_run)
    cfg = GraphConfig(nn=False, gnss=True)
    sigma = GraphInputs(rtk_run, proto, {}, cfg).heading_bias_sigma_radps
    assert len(rests_of(rtk_run).intervals_s) and 0.0 < sigma < 0.02 * cfg.heading_bias_sigma_radps
    bare = dataclasses.replace(rtk_run, derived={"rests": Rests(np.zeros((0, 2)), "none", "detector off")})
    assert GraphInputs(bare, proto, {}, cfg).heading_bias_sigma_radps == cfg.heading_bias_sigma_radps
    # A random walk of 2e-5 rad/s/sqrt(s) (the default is 8x smaller): an hour widens it clearly.
    imu, q = chassis_imu(rtk_run), 2e-5**2
    a, b = rests_of(rtk_run).intervals_s[0]
    near = gyro_bias_std_radps(rtk_run, imu, 0.5 * (a + b), q)
    far = gyro_bias_std_radps(rtk_run, imu, b + 3600.0, q)
    assert np.all(far > 3 * near) and np.all(far < np.sqrt(q * 3600.0 + near**2) * 1.01)
    assert gyro_bias_std_radps(rtk_run, imu, a - 1.0, q, causal=True) is None  # no rest begun yet


def _noisy_track(rate_hz, sigma_m, episode_sigma_m, episode_s, seed=3):
    """A car-like path (8 m/s, weaving) sampled at ``rate_hz`` with a 10 s dropout at 100 s, white
    noise ``sigma_m`` per axis and ``episode_sigma_m`` over ``episode_s`` (start, end)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 300.0, 1.0 / rate_hz)
    t = t[(t < 100) | (t > 110)]
    truth = np.column_stack([8 * t + 3 * np.sin(t / 5), 20 * np.sin(t / 7), 0.2 * np.sin(t / 9)])
    sigma = np.where((t > episode_s[0]) & (t < episode_s[1]), episode_sigma_m, sigma_m)
    return t, truth + rng.normal(size=truth.shape) * sigma[:, None]


@pytest.mark.parametrize("causal", [False, True])
def test_track_noise_recovers_the_white_sigma_and_its_episodes(causal):
    from wmigraph.gnss_noise import POOL_S, white_sigma_m

    # A 1 Hz pool holds 5 fixes: its episode is longer, for the median to mean something.
    for rate_hz, sigma_m, episode_m, (a, b) in ((5.0, 0.03, 1.5, (150, 170)), (1.0, 1.0, 10.0, (140, 200))):
        t, p = _noisy_track(rate_hz, sigma_m, episode_m, (a, b))
        h, v = white_sigma_m(t, p, causal=causal)
        assert np.isfinite(h).all() and np.isfinite(v).all()
        away = (t < a - POOL_S) | (t > b + POOL_S)
        inside = (t > a + POOL_S) & (t < b - POOL_S)
        assert abs(np.median(h[away]) / sigma_m - 1) < 0.1, rate_hz
        assert abs(np.median(v[away]) / sigma_m - 1) < 0.15, rate_hz
        assert abs(np.median(h[inside]) / episode_m - 1) < 0.15, rate_hz
        near_dropout = (t > 100 - 2 * POOL_S) & (t < 110 + 2 * POOL_S)
        assert h[near_dropout].max() < 2 * sigma_m  # the 10 s dropout reads as no noise
    if causal:  # a fix's figure never depends on a later fix
        late = p.copy()
        late[t > 200] += 50.0
        assert np.array_equal(white_sigma_m(t, late, causal=True)[0][t <= 200], h[t <= 200])


def test_fixes_without_sigma_are_kept_and_the_graph_estimates_it(tmp_path, rtk_run):
    """gnss.csv with empty sigmas: every fix loads, data_quality counts them, and the GNSS graph's
    fix priors take the track's white noise (over the Gauss-Markov white share); the solve lands
    where it does with the receiver's sigma."""
    from wmigraph.graph.builder import GraphConfig
    from wmigraph.graph.gnss_factors import with_track_sigmas
    from wmigraph.graph.smoother import BatchSmoother
    from wmigraph.pipeline import data_quality

    f = rtk_run.gnss
    rng = np.random.default_rng(0)
    t5 = np.arange(f.t_s[0], f.t_s[-1], 0.2)  # 5 Hz, white 2 cm (a WID-like receiver)
    pos5 = np.column_stack([np.interp(t5, f.t_s, f.pos_n_m[:, a]) for a in range(3)])
    pos5 += rng.normal(0.0, 0.02, pos5.shape)
    known = GnssFixes(t5, pos5, np.full(len(t5), 0.02 / 0.3), np.full(len(t5), 0.03 / 0.3), f.lever_arm_b_m)
    rec = dataclasses.replace(rtk_run, gnss=known, derived={})
    folder = write_recording(rec, tmp_path / "rec")
    lines = (folder / "gnss.csv").read_text().splitlines()
    lines[1:] = [",".join(line.split(",")[:4] + ["", ""]) for line in lines[1:]]
    (folder / "gnss.csv").write_text("\n".join(lines) + "\n")
    back = read_recording(folder)
    assert len(back.gnss) == len(t5) and np.isnan(back.gnss.sigma_h_m).all()
    assert data_quality([back])[back.name]["gnss_unknown_sigmas"] == len(t5)
    cfg = GraphConfig(nn=False, gnss=True, lm_diagonal_damping=True)
    filled = with_track_sigmas(back.gnss, cfg.gnss_white_frac, False, back.name)
    assert 0.8 < np.median(filled.sigma_h_m) / (0.02 / cfg.gnss_white_frac) < 1.2
    assert with_track_sigmas(known, cfg.gnss_white_frac, False, rec.name) is known  # known sigmas untouched
    proto = Protocol.from_recording(rtk_run)
    est = BatchSmoother(back, proto, {}, cfg, covariance=False).solve()
    ref = BatchSmoother(rec, proto, {}, cfg, covariance=False).solve()
    assert np.isfinite(est.xy_n_m).all()
    assert np.abs(est.xy_n_m - ref.xy_n_m).max() < 0.02
    short = dataclasses.replace(back, gnss=back.gnss.select(np.arange(len(t5)) < 5), derived={})
    with pytest.raises(DataError, match="sigma_h_m.*too few"):
        BatchSmoother(short, proto, {}, cfg, covariance=False)
