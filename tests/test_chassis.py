"""The chassis-only smoother (graph_chassis) and evaluation by distance segments."""

import dataclasses

import numpy as np
import pandas as pd
import pytest
from conftest import SAMPLE, SHARED_DATA

from wmigraph.baselines.morpinet import morpinet
from wmigraph.frames import wrap_angle_rad
from wmigraph.graph.chassis import (
    ChassisGraphConfig,
    ChassisSmoother,
    IncrementalChassisSmoother,
)
from wmigraph.metrics import distance_segments, path_length_m, prmse_m
from wmigraph.pipeline import EvaluationPipeline, load_models
from wmigraph.protocol import Protocol
from wmigraph.recording import slice_recording
from wmigraph.rest import Rests


@pytest.fixture(scope="module")
def dnet(tiny_models):
    return load_models(tiny_models, {"dnet"})


def test_isam2_final_matches_batch_and_running_is_causal(sample, dnet):
    rec, proto = sample
    lm = ChassisSmoother(rec, proto, dnet, ChassisGraphConfig(lm_relative_error_tol=1e-9, lm_max_iterations=1000))
    batch = lm.solve()
    inc = ChassisSmoother(rec, proto, dnet)
    running, final, latency_s = inc.solve_incremental(covariance=True)
    # As good a solution of the same graph (the tiny test D-Net leaves its cost flat to within
    # centimetres along the 41 m track), and close to LM's.
    assert lm.graph.error(inc.estimate) < lm.graph.error(lm.estimate) * 1.001
    assert prmse_m(batch.xy_n_m, final.xy_n_m) < 0.02  # RMS horizontal distance between the two
    assert len(latency_s) == len(inc.knots) - 1
    assert np.isfinite(running.cov_xy_m2).all() and (np.linalg.eigvalsh(running.cov_xy_m2) > 0).all()
    # Causal: the online estimate over the first half is the same when the second half is cut off.
    half = len(proto.t_s) // 2
    cut = slice_recording(rec, 0, half, 0.0, rec.name)
    early, _, _ = ChassisSmoother(cut, Protocol.from_recording(cut), dnet).solve_incremental()
    n = len(early.t_s) - 5  # the last few epochs are held / interpolated past the last state
    assert np.allclose(early.xy_n_m[:n], running.xy_n_m[:n], atol=1e-6)


def test_incremental_chassis_smoother_pushes_in_order(sample, dnet):
    rec, proto = sample
    sm = ChassisSmoother(rec, proto, dnet)
    inc = IncrementalChassisSmoother(sm, covariance=True)
    with pytest.raises(Exception, match="expected interval 0"):
        inc.push(1)
    estimates = [inc.push(i) for i in range(5)]
    assert [e.k for e in estimates] == [1, 2, 3, 4, 5]
    assert all(np.isfinite(e.xy_n_m).all() and (np.linalg.eigvalsh(e.cov_xy_m2) > 0).all() for e in estimates)
    with pytest.raises(Exception, match="expected interval 5"):
        inc.push(7)
    assert len(inc.final()) == 6


def test_standstill_gives_the_gyro_bias_and_a_better_heading_than_the_ahrs(sample, dnet):
    """The sample run starts at rest: the zero-velocity / no-rotation factors there make the chassis
    gyro's turn-on bias (-2.0 deg/s about z) observable, which the published AHRS never removes."""
    rec, proto = sample
    sm = ChassisSmoother(rec, proto, dnet)
    traj = sm.solve()
    still = sm.standstill()
    xy = rec.ground_truth.exact_xy_n_m[sm.knots]
    at_rest = np.linalg.norm(np.diff(xy, axis=0), axis=1) < 1e-4
    assert still[:10].all() and at_rest.any() and (~at_rest).any()
    assert np.mean(still == at_rest) > 0.95  # the IMU-only detector agrees with the truth
    true_bz = rec.meta["simulation"]["truth"]["imus"]["chassis"]["gyro_turn_on_bias_radps"][2]
    assert abs(sm.gyro_bias_radps[0, 2] - true_bz) < np.deg2rad(0.05)
    truth_yaw = rec.ground_truth.exact_yaw_rad
    rms = lambda yaw: np.sqrt(np.mean(wrap_angle_rad(yaw - truth_yaw) ** 2))  # noqa: E731
    ahrs = morpinet(rec, proto, dnet)
    assert rms(traj.yaw_rad) < np.deg2rad(1.0) < rms(ahrs.yaw_rad)
    assert traj.xy_n_m.shape == (len(proto.t_s), 2) and np.isfinite(traj.xy_n_m).all()


def test_without_a_standstill_the_bias_stays_at_its_prior(sample, dnet):
    rec, proto = sample
    rec = dataclasses.replace(rec, derived={"rests": Rests(np.zeros((0, 2)), "none", "detector off")})
    sm = ChassisSmoother(rec, proto, dnet)
    sm.solve()
    assert not sm.standstill().any()
    assert abs(sm.gyro_bias_radps[0, 2]) < np.deg2rad(0.5)


def test_graph_chassis_needs_a_dnet_and_a_chassis_imu(sample, dnet):
    rec, proto = sample
    with pytest.raises(Exception, match="dnet"):
        ChassisSmoother(rec, proto, {})
    wheels_only = type(rec)(rec.name, rec.wheel_imus, rec.geometry, rec.ground_truth)
    with pytest.raises(Exception, match="chassis IMU"):
        ChassisSmoother(wheels_only, proto, dnet)


def test_distance_segments_and_slices(sample):
    rec, _ = sample
    xy = rec.ground_truth.score_xy_n_m
    segs = distance_segments(xy, 1.0)
    run = lambda a, b: path_length_m(xy[a : b + 1], 0.25)  # noqa: E731  (as the metrics count it)
    assert len(segs) >= 2 and segs[0][0] == 0
    assert all(b == c for (_, b), (c, _) in zip(segs, segs[1:]))  # consecutive, sharing an epoch
    assert all(run(a, b) >= 0.95 for a, b in segs[:-1]) and run(*segs[-1]) >= 0.75
    i0, i1 = segs[1]
    part = slice_recording(rec, i0, i1, preroll_s=2.0, name="piece")
    t0 = rec.ground_truth.t_s[i0]
    np.testing.assert_array_equal(part.ground_truth.t_s, rec.ground_truth.t_s[i0 : i1 + 1])
    np.testing.assert_array_equal(part.ground_truth.exact_xy_n_m, rec.ground_truth.exact_xy_n_m[i0 : i1 + 1])
    imu = part.imus["chassis"]
    assert t0 - 2.0 - 1.0 / imu.rate_hz <= imu.t_s[0] <= t0 - 2.0 + 1.0 / imu.rate_hz
    assert part.meta["segment_of"] == rec.name and part.name == "piece"


def test_evaluate_by_segments_scores_each_piece_from_its_own_start(tmp_path):
    out = tmp_path / "res"
    table = EvaluationPipeline(
        str(SAMPLE), out, None, ["wheel_odometry"], progress=False, segment_m=1.0, figures=False
    ).run()
    names = list(table.recording)
    assert len(names) >= 2 and all(n.startswith("sample_test_00_s") for n in names)
    assert (table.distance_m >= 0.75).all()
    assert pd.read_csv(out / "metrics.csv").shape[0] == len(names)
    with pytest.raises(Exception, match="segment"):
        EvaluationPipeline(str(SAMPLE), tmp_path / "bad", None, ["wheel_odometry"], progress=False, segment_m=-1).run()


MORPINET = SHARED_DATA / "morpinet"


@pytest.mark.skipif(not MORPINET.is_dir(), reason=f"real MoRPINet data not found at {MORPINET}")
def test_graph_chassis_beats_morpinet_on_a_held_out_straight_mission():
    from wmigraph.datasets.morpinet import load_mission
    from wmigraph.presets import data_dir

    models = load_models(data_dir() / "checkpoints" / "morpinet", {"dnet"})
    rec = load_mission(MORPINET, "b")
    proto = Protocol.from_recording(rec)
    gt = rec.ground_truth.pos_n_m[:, :2]
    graph = prmse_m(gt, ChassisSmoother(rec, proto, models).solve().xy_n_m)
    # 1.37 against 1.69 m (2.56 before MoRPINet's AHRS start-up was done as published, when this
    # asked for 0.8x): the graph's D-Net chords and rolling model against the AHRS dead reckoning.
    assert graph < 0.85 * prmse_m(gt, morpinet(rec, proto, models).xy_n_m)


def test_smooth_command_uses_the_chassis_graph_for_a_chassis_only_recording(tmp_path, tiny_models):
    import shutil

    from typer.testing import CliRunner

    from wmigraph.cli import app

    rec = tmp_path / "chassis_only"
    shutil.copytree(SAMPLE, rec)
    import json

    for f in rec.glob("imu_*_*.csv"):  # the four wheel IMUs; imu_chassis.csv stays
        f.unlink()
    meta = json.loads((rec / "meta.json").read_text())
    meta["imus"] = {"chassis": meta["imus"]["chassis"]}
    (rec / "meta.json").write_text(json.dumps(meta))
    assert sorted(p.name for p in rec.glob("imu_*.csv")) == ["imu_chassis.csv"]
    out = tmp_path / "smoothed"
    result = CliRunner().invoke(app, ["smooth", "--data", str(rec), "--models", str(tiny_models), "--out", str(out)])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(out / "sample_test_00" / "trajectory.csv")  # named by its meta.json
    cov = table[["cov_xx_m2", "cov_yy_m2"]].to_numpy()
    assert len(table) == 151 and np.isfinite(table[["x_m", "y_m"]].to_numpy()).all() and (cov > 0).all()
    assert np.all(np.diff(cov[:, 0])[-20:] >= -1e-9)  # uncertainty grows towards the end of a dead-reckoned run
    online = tmp_path / "online"
    result = CliRunner().invoke(
        app, ["smooth", "--data", str(rec), "--models", str(tiny_models), "--out", str(online), "--incremental"]
    )
    assert result.exit_code == 0, result.output
    inc = pd.read_csv(online / "sample_test_00" / "trajectory.csv")
    assert np.sqrt(np.mean((inc[["x_m", "y_m"]].to_numpy() - table[["x_m", "y_m"]].to_numpy()) ** 2)) < 0.05
    assert (inc[["cov_xx_m2", "cov_yy_m2"]].to_numpy() > 0).all()
    assert {"isam2_p50_ms", "isam2_p99_ms"} <= set(pd.read_csv(online / "summary.csv").columns)
    refused = tmp_path / "refused"
    result = CliRunner().invoke(
        app,
        [
            "smooth",
            "--data",
            str(rec),
            "--models",
            str(tiny_models),
            "--out",
            str(refused),
            "--incremental",
            "--lag",
            "4",
        ],
    )
    assert result.exit_code != 0 and "leave out --lag" in str(result.exception) + result.output
    assert not refused.exists()
