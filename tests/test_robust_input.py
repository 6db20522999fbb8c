"""Recordings as they come: rests found in the data, dropouts kept as gaps, corrupt input that ends
in one clear line or a method marked failed, never a traceback or a half-written results folder."""

import shutil

import numpy as np
import pandas as pd
import pytest
import torch
from conftest import SAMPLE, run_cli, sim_config

from wmigraph.baselines.odometry import chassis_yaw_at, wheel_odometry
from wmigraph.errors import WmigraphError
from wmigraph.gaps import gaps_of
from wmigraph.pipeline import EvaluationPipeline, load_models
from wmigraph.protocol import Protocol
from wmigraph.recording_io import read_recording, write_recording
from wmigraph.rest import rests_of
from wmigraph.sim.simulator import simulate_run


def _robust_run(defects=True, **group):
    """One short run of the robust preset (long first rest with creep, a stop, gaps, drift)."""
    cfg = sim_config(
        "robust",
        **{
            "count": 1,
            "duration_s": 120,
            "start_standstill_s": 40,
            "stops": 1,
            "stop_s": 8,
            "speed_changes": 1,
            **group,
        },
    )
    cfg.defects = defects
    spec, ss = cfg.runs()[0]
    return simulate_run(cfg, spec, ss).recording


@pytest.fixture(scope="module")
def robust_pair(tmp_path_factory):
    """The same run with and without the sensor defects, through the on-disk format."""
    root = tmp_path_factory.mktemp("robust")
    out = []
    for defects in (True, False):
        write_recording(_robust_run(defects), root / str(defects))
        out.append(read_recording(root / str(defects)))
    return out


def test_rests_match_the_simulators_truth(robust_pair):
    rec = robust_pair[0]
    truth = np.array(rec.meta["simulation"]["truth"]["rests_s"])
    found = rests_of(rec).intervals_s
    assert len(truth) == 4 == len(found)  # start, after the creep, the stop, the end
    assert np.abs(found - truth).max() < 0.2, (found, truth)


def test_gaps_survive_the_format(robust_pair):
    rec = robust_pair[0]
    drawn = rec.meta["simulation"]["truth"]["defects"]["gaps_s"]
    assert drawn
    for name, gaps in drawn.items():
        kept = gaps_of(rec.imus[name])
        long = [g for g in gaps if g[1] - g[0] > 0.06]
        assert len(kept) == len(long)
        np.testing.assert_allclose(kept, long, atol=0.01)


def test_heading_holds_while_parked(robust_pair):
    """Idle vibration, creep before it and a warming gyro: the heading drifts less than 0.5 deg per
    minute of rest (the bias comes from the rest itself), over every parked (20 s or more) rest and
    over all rests together. Short rests alone are the gyro's random walk, not a drift."""
    rec = robust_pair[0]
    proto = Protocol.from_recording(rec)
    yaw_err = chassis_yaw_at(rec, proto.t_s, proto.yaw0_rad) - rec.ground_truth.exact_yaw_rad
    drift, minutes = [], []
    for a, b in rec.meta["simulation"]["truth"]["rests_s"]:
        i0, i1 = np.searchsorted(proto.t_s, [a, b])
        i1 = min(i1, len(proto.t_s)) - 1
        drift.append(abs(np.rad2deg(yaw_err[i1] - yaw_err[i0])))
        minutes.append((proto.t_s[i1] - proto.t_s[i0]) / 60.0)
        if b - a >= 20.0:
            assert drift[-1] / minutes[-1] < 0.5, (a, b, drift[-1])
    assert max(minutes) > 0.3 and sum(drift) / sum(minutes) < 0.5, (drift, minutes)


def test_odometry_with_defects_close_to_without(robust_pair):
    errs = []
    for rec in robust_pair:
        proto = Protocol.from_recording(rec)
        traj = wheel_odometry(rec, proto)
        errs.append(np.linalg.norm(traj.xy_n_m[-1] - rec.ground_truth.exact_xy_n_m[-1]))
    assert errs[0] < 1.5 * errs[1] + 0.02, errs


# ---------------------------------------------------------------- corrupted copies


def _edit(path, edit):
    df = pd.read_csv(path)
    df = edit(df)
    df.to_csv(path, index=False)


def _set(rows, cols, value):
    def edit(df):
        df.loc[df.index[rows], cols] = value
        return df

    return edit


CORRUPTIONS = {
    "nan burst": ("imu_front_left.csv", _set(slice(1000, 1040), ["acc_x_mps2", "gyr_z_radps"], np.nan)),
    "inf": ("imu_chassis.csv", _set(slice(50, 53), ["gyr_z_radps"], np.inf)),
    "gap of 1": ("imu_rear_left.csv", lambda df: df.drop(index=df.index[700:701])),
    "gap of 500": ("imu_rear_left.csv", lambda df: df.drop(index=df.index[1500:2000])),
    "truncated": ("imu_front_right.csv", lambda df: df.iloc[:1800]),
    "constant column": ("imu_rear_right.csv", _set(slice(None), ["gyr_x_radps"], 0.25)),
    "saturated": ("imu_front_left.csv", _set(slice(1200, 1260), ["gyr_z_radps"], np.deg2rad(2000.0))),
    "duplicated times": ("imu_chassis.csv", lambda df: pd.concat([df.iloc[:900], df.iloc[880:]])),
    "backwards times": ("imu_front_right.csv", lambda df: pd.concat([df.iloc[:900], df.iloc[600:700], df.iloc[900:]])),
    "all IMUs cut 2 s": (None, None),
}
METHODS = ["wheel_odometry", "wmin_2d", "wminet_hi", "graph_batch", "morpinet"]


def _corrupt(folder, case):
    name, edit = CORRUPTIONS[case]
    if name is None:
        for path in folder.glob("imu_*.csv"):
            _edit(path, lambda df: df.drop(index=df.index[1500:1740]))
    else:
        _edit(folder / name, edit)


def _run_or_refuse(data, out, models_dir, models=None, monkeypatch=None):
    """Evaluate; return the results table, or the one-line refusal."""
    if models is not None:
        monkeypatch.setattr("wmigraph.pipeline.load_models", lambda *a: models)
    try:
        return EvaluationPipeline(str(data), out, models_dir, METHODS, progress=False).run()
    except WmigraphError as exc:
        assert "\n" not in str(exc) and not out.exists()
        return str(exc)


@pytest.mark.parametrize("case", sorted(CORRUPTIONS))
def test_corrupted_copy_ends_cleanly(case, sample_copy, tmp_path, tiny_models):
    _corrupt(sample_copy, case)
    out = tmp_path / "res"
    result = _run_or_refuse(sample_copy, out, tiny_models)
    if isinstance(result, str):
        return  # one clear line, nothing written (checked above)
    assert (out / "metrics.csv").is_file() and (out / "report.md").is_file()
    table = pd.read_csv(out / "metrics.csv", keep_default_na=False)
    assert set(table.method) == set(METHODS)
    for row in table.itertuples():
        assert (row.status == "ok" and np.isfinite(float(row.prmse_m))) or (row.status == "failed" and row.reason), row
    assert (table.status == "ok").sum() >= 3  # the wheels and nets that still have data carry on


class _Altered(torch.nn.Module):
    """A heading-invariant net whose output (mean, log-variance) goes through ``alter``."""

    def __init__(self, net, alter):
        super().__init__()
        self.net, self.alter = net, alter

    def forward(self, acc, gyr):
        return self.alter(*self.net(acc, gyr))


@pytest.mark.parametrize("log_var", [-np.inf, np.nan, np.inf], ids=["zero", "nan", "inf"])
def test_network_with_degenerate_variance(log_var, tmp_path, tiny_models, monkeypatch):
    models = load_models(tiny_models, {"wminet_hi", "dnet"})
    net, ckpt = models["wminet_hi"]
    # The predicted variance replaced by zero, NaN or inf.
    models["wminet_hi"] = (_Altered(net, lambda mean, lv: (mean, torch.full_like(lv, float(log_var)))), ckpt)
    out = tmp_path / "res"
    table = _run_or_refuse(SAMPLE, out, tiny_models, models, monkeypatch)
    assert (table.status == "ok").all(), table[["method", "reason"]]
    notes = table.set_index("method").notes
    assert "variance clamped on" in notes["wminet_hi"] and "variance clamped on" in notes["graph_batch"]


def test_network_with_nan_output_fails_alone(tmp_path, tiny_models, monkeypatch):
    models = load_models(tiny_models, {"wminet_hi", "dnet"})
    net, ckpt = models["wminet_hi"]
    models["wminet_hi"] = (_Altered(net, lambda mean, lv: (mean * float("nan"), lv)), ckpt)
    out = tmp_path / "res"
    table = _run_or_refuse(SAMPLE, out, tiny_models, models, monkeypatch).set_index("method")
    assert table.status["wminet_hi"] == "failed" and "non-finite" in table.reason["wminet_hi"]
    # The graph leaves the network's NaN steps out and still finishes; the others are untouched.
    assert (table.drop(index="wminet_hi").status == "ok").all()
    assert "| wminet_hi | ValueError: non-finite position" in (out / "report.md").read_text()


def test_folder_with_a_refused_recording_evaluates_the_others(tmp_path, tiny_models):
    root = tmp_path / "recs"
    shutil.copytree(SAMPLE, root / "good")
    shutil.copytree(SAMPLE, root / "bad")
    (root / "bad" / "meta.json").write_text("{not json")
    out = tmp_path / "res"
    proc = run_cli(
        "evaluate",
        "--data",
        root,
        "--models",
        tiny_models,
        "--out",
        out,
        "--methods",
        "wheel_odometry,wminet_hi",
        "--no-figures",
    )
    assert proc.returncode == 3, proc.stderr
    assert "Traceback" not in proc.stderr and "refused bad" in proc.stderr
    assert set(pd.read_csv(out / "metrics.csv").recording) == {"sample_test_00"}
    assert "not valid JSON" in (out / "report.md").read_text()
    assert not (out / "figures").exists()  # --no-figures


@pytest.mark.parametrize("calibrated", [True, False], ids=["calibrated", "uncalibrated x300"])
def test_gate_drops_steps_that_contradict_rolling(tiny_models, calibrated):
    """Every step 0.3 m off sideways, claiming 1 cm: the gate tests each step with its calibrated
    per-step variance (here a calibration that keeps the 1 cm, with a graph inflation of x100 that
    the gate must not use) and drops them all; with an uncalibrated checkpoint's raw variance x300
    (sigma 17 cm) most of the same steps pass."""
    from wmigraph.calibration import VarianceCalibration
    from wmigraph.graph.builder import GraphConfig
    from wmigraph.graph.methods import batch
    from wmigraph.metrics import prmse_m

    rec = read_recording(SAMPLE)
    proto = Protocol.from_recording(rec)
    models = load_models(tiny_models, {"wminet_hi"})
    net, ckpt = models["wminet_hi"]
    ckpt = {k: v for k, v in ckpt.items() if k != "calibration"}
    if calibrated:
        ckpt["calibration"] = VarianceCalibration(graph_inflate=100.0).to_dict()
    models["wminet_hi"] = (
        _Altered(net, lambda mean, lv: (mean + torch.tensor([0.0, 0.3]), torch.full_like(mean, np.log(1e-4)))),
        ckpt,
    )
    err = {}
    for label, cfg in (
        ("gate", GraphConfig()),
        ("no gate", GraphConfig(nn_gate_chi2=0.0)),
        ("no nn", GraphConfig().without("nn")),
    ):
        err[label] = prmse_m(rec.ground_truth.score_xy_n_m, batch(rec, proto, models, cfg).xy_n_m)
        if label == "gate":
            gated = dict(rec.derived["gated_steps"])
    rest = rests_of(rec).interval_mask(proto.t_s).sum()
    if calibrated:
        # Every step off a rest is gated (those inside a rest are zero, consistent with rolling), and
        # the graph is the graph without the network.
        assert all(t - rest > 40 and g >= t - rest - 5 for g, t in gated.values()), (gated, rest)
        assert abs(err["gate"] - err["no nn"]) < 1e-4, err
    else:
        assert all(g < 0.5 * (t - rest) for g, t in gated.values()), (gated, rest)  # most pass
