"""The networks' variance calibration: the fit, the checkpoint that carries it, its use."""

import numpy as np
import pytest
import torch
from conftest import SAMPLE

from wmigraph.calibration import VarianceCalibration, consistency, fit_variance_calibration
from wmigraph.predictions import calibration_of, step_predictions, window_predictions
from wmigraph.recording_io import read_recording
from wmigraph.training import calibrate_checkpoint, load_model


def _synthetic(n, seed=0):
    rng = np.random.default_rng(seed)
    var = rng.uniform(1e-5, 4e-4, (n, 2))
    step = np.column_stack([rng.uniform(0.0, 0.2, n), np.zeros(n)])
    return rng, var, step


def test_fit_recovers_an_over_confident_scale():
    rng, var, step = _synthetic(20000)
    resid = rng.normal(size=var.shape) * np.sqrt(9.0 * var)  # the net is 3x too confident in sigma
    cal = fit_variance_calibration(resid, var, step)
    assert cal.scale == pytest.approx((9.0, 9.0), rel=0.06)
    before, after = cal.report["validation"]["raw"], cal.report["validation"]["calibrated"]
    assert before["mean_nees"] == pytest.approx(18.0, rel=0.05) and before["inside_95"] < 0.6
    assert after["mean_nees"] == pytest.approx(2.0, rel=0.05) and after["inside_95"] == pytest.approx(0.95, abs=0.01)


def test_fit_finds_a_floor_and_a_relative_term():
    """Errors the net does not see: 5 mm whatever it says, 5 % of the step along track."""
    rng, var, step = _synthetic(40000, seed=1)
    true_var = var + 0.005**2 + (np.array([0.05, 0.0]) * np.linalg.norm(step, axis=1, keepdims=True)) ** 2
    resid = rng.normal(size=var.shape) * np.sqrt(true_var)
    cal = fit_variance_calibration(resid, var, step)
    assert cal.scale[0] == pytest.approx(1.0, rel=0.15) and np.sqrt(cal.floor_m2[0]) == pytest.approx(0.005, rel=0.15)
    assert cal.rel[0] == pytest.approx(0.05, rel=0.1) and cal.rel[1] < 0.01
    assert consistency(resid, cal.apply(var, step))["mean_nees"] == pytest.approx(2.0, rel=0.03)


def test_fit_counts_the_references_noise_as_known():
    """Residuals against a noisy reference: the reference's step noise (1 cm on half the steps,
    10 cm on the other half, what a noisy GNSS trial holds) is known; the fit recovers the net's own
    variance (4x its prediction) instead of a floor that holds the reference's noise, and the
    consistency that counts that noise is ideal on both halves."""
    rng, var, step = _synthetic(40000, seed=2)
    ref = np.where(np.arange(len(var)) % 2 == 0, 0.01**2, 0.10**2)
    resid = rng.normal(size=var.shape) * np.sqrt(4.0 * var + ref[:, None])
    cal = fit_variance_calibration(resid, var, step, ref)
    assert cal.scale == pytest.approx((4.0, 4.0), rel=0.1) and max(cal.floor_m2) < 0.002**2
    for half in (0, 1):
        sel = np.arange(len(var)) % 2 == half
        c = consistency(resid[sel], cal.apply(var[sel], step[sel]), ref[sel])
        assert c["mean_nees"] == pytest.approx(2.0, rel=0.05) and c["inside_95"] == pytest.approx(0.95, abs=0.01)
    assert cal.report["validation"]["reference_step_rms_m"] == pytest.approx(np.sqrt(np.mean(ref)), rel=1e-6)
    assert cal.counts_reference_noise and not VarianceCalibration().counts_reference_noise
    # Without it, the reference's noise goes into the floor: the net's variance over 4x too large on
    # the clean half.
    blind = fit_variance_calibration(resid, var, step)
    clean = np.arange(len(var)) % 2 == 0
    assert consistency(resid[clean], blind.apply(var[clean], step[clean]), ref[clean])["mean_nees"] < 0.5


def test_round_trip_and_too_little_data():
    cal = VarianceCalibration(
        scale=(2.0, 3.0), floor_m2=(1e-6, 2e-6), rel=(0.01, 0.0), graph_inflate=10.0, report={"x": 1}
    )
    assert VarianceCalibration.from_dict(cal.to_dict()) == cal
    with pytest.raises(ValueError, match="at least 10"):
        fit_variance_calibration(np.full((5, 2), np.nan), np.ones((5, 2)), np.ones((5, 2)))


def test_training_stores_a_calibration_that_the_predictions_use(tiny_data, tiny_models, tmp_path):
    """The trained checkpoint carries a calibration fitted on its validation recordings; refitting
    it from the data gives the same; step_predictions returns the calibrated variance."""
    path = tiny_models / "wminet_hi.pt"
    model, ckpt = load_model(path)
    cal = calibration_of(ckpt)
    val = cal.report["validation"]
    assert val["recordings"] == ckpt["recordings"]["validation"]
    assert val["calibrated"]["mean_nees"] == pytest.approx(2.0, rel=0.2)
    copy = tmp_path / "hi.pt"
    torch.save({k: v for k, v in ckpt.items() if k != "calibration"}, copy)
    again = calibrate_checkpoint(copy, tiny_data)
    assert again.scale == pytest.approx(cal.scale, rel=1e-6) and again.floor_m2 == pytest.approx(cal.floor_m2, rel=1e-6)

    rec = read_recording(SAMPLE)
    n = len(rec.ground_truth.t_s)
    _, var = step_predictions(rec, "front_left", model, ckpt, n)
    ws, mean, raw, _ = window_predictions(model, ckpt, rec, "front_left")
    idx = ws.epoch[:, None] + np.arange(mean.shape[1])
    assert np.allclose(var[idx], cal.apply(raw, mean))


def test_graph_inflation_is_chosen_on_the_validation_recordings(tiny_data, tiny_models, tmp_path):
    """``choose_graph_inflate`` runs the graph on the checkpoint's own validation recordings only,
    stores the candidate with the lowest mean PRMSE (ties to the one that trusts the network
    least), and keeps the per-step calibration."""
    import shutil

    from wmigraph.tuning import choose_graph_inflate, pick_inflation

    # A tie (within 1 %) goes to the larger inflation; a real difference to the better one.
    assert pick_inflation({1.0: 2.0, 100.0: 2.01, 1000.0: 2.5}) == 100.0
    assert pick_inflation({1.0: 2.0, 100.0: 2.03, 1000.0: 2.5}) == 1.0
    assert pick_inflation({100.0: 2.282, 300.0: 2.282, 1000.0: 2.283}) == 1000.0

    path = tmp_path / "hi.pt"
    shutil.copy(tiny_models / "wminet_hi.pt", path)
    before = calibration_of(load_model(path)[1])
    cal, table = choose_graph_inflate(path, tiny_data, candidates=(1.0, 100.0))
    _, ckpt = load_model(path)
    assert set(table) == {1.0, 100.0, "no_nn"} and all(
        len(v) == len(ckpt["recordings"]["validation"]) for v in table.values()
    )
    assert cal.graph_inflate == pick_inflation({c: np.mean(table[c]) for c in (1.0, 100.0)})
    stored = calibration_of(ckpt)
    assert (
        stored.graph_inflate == cal.graph_inflate
        and stored.scale == before.scale
        and stored.floor_m2 == before.floor_m2
    )
    assert stored.report["graph_inflate_choice"]["recordings"] == ckpt["recordings"]["validation"]
