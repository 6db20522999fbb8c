"""Windows, networks, losses and the training pipeline."""

import numpy as np
import pytest
import torch
from conftest import SAMPLE

from wmigraph.errors import ConfigError, WmigraphError
from wmigraph.execution import call_unit
from wmigraph.models import DNet, Ensemble, WMINet, WMINetConfig, gaussian_nll, wc_loss, wheelbase_residual
from wmigraph.recording_io import read_recording
from wmigraph.training import TrainConfig, load_model, train, train_ensemble
from wmigraph.windows import make_windows


def test_windows_shapes_and_targets():
    rec = read_recording(SAMPLE)
    ws = make_windows(rec, "front_left")
    n = len(ws)
    assert ws.acc_mps2.shape == (n, 120, 3) and ws.gyr_radps.shape == (n, 120, 3)
    assert ws.disp_n_m.shape == (n, 5, 2) and ws.disp_w_m.shape == (n, 5, 2)
    hub = rec.ground_truth.hub_xy_n_m["front_left"]
    np.testing.assert_allclose(ws.disp_n_m.sum(axis=1), hub[ws.epoch + 5] - hub[ws.epoch], atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(ws.disp_w_m, axis=-1), np.linalg.norm(ws.disp_n_m, axis=-1), atol=1e-5)
    moving = np.linalg.norm(ws.disp_n_m, axis=-1) > 0.05
    assert moving.sum() > 20 and np.all(ws.disp_w_m[..., 0][moving] > 0)  # forward is forward
    # Window k starts at the sample of its ground-truth epoch.
    imu = rec.imus["front_left"]
    np.testing.assert_allclose(imu.t_s[ws.epoch * 24], rec.ground_truth.t_s[ws.epoch], atol=1e-6)
    # Each step's reference noise, from the hub track itself: the sample's 1.5 cm Gauss-Markov RTK
    # over 1 s gives 2 (1 - exp(-0.2)) 1.5^2 cm^2 a step (0.9 cm); measured: 0.89 cm.
    assert ws.ref_var_m2.shape == (n, 5)
    assert 0.006 < np.sqrt(np.median(ws.ref_var_m2)) < 0.011


def test_reference_step_noise_is_measured_from_the_track():
    """A smooth weaving track sampled at 5 Hz, exact for 60 s, then 3 cm of white noise per axis:
    the steps' noise variance is ~0 on the first part and 2 x 3^2 cm^2 on the second."""
    from wmigraph.windows import reference_step_var_m2

    rng = np.random.default_rng(4)
    t = np.arange(0.0, 120.0, 0.2)
    xy = np.column_stack([2 * t + 0.5 * np.sin(t / 2), 3 * np.sin(t / 4)])
    noisy = xy + rng.normal(size=xy.shape) * 0.03 * (t >= 60)[:, None]
    var = reference_step_var_m2(t, noisy)
    assert var.shape == (len(t) - 1,)
    assert np.sqrt(np.median(var[t[:-1] < 50])) < 0.002
    assert np.sqrt(np.median(var[t[:-1] > 70])) == pytest.approx(np.sqrt(2) * 0.03, rel=0.1)


def test_without_the_lever_swing_front_and_rear_targets_are_one_point():
    """A rigid body: a front and a rear hub on one side move, in the wheel frame, by what the point
    between them on the body's axis moves plus their own lever arm's swing; removed, the two targets
    agree up to the ground truth's yaw noise (0.2 deg: 0.17 m x 2^0.5 x 3.5 mrad = 0.84 mm RMS),
    where with it they differ by the swing's lateral part (7.8 mm RMS: the sample slaloms)."""
    rec = read_recording(SAMPLE)
    f, r = make_windows(rec, "front_left"), make_windows(rec, "rear_left")
    assert np.array_equal(f.epoch, r.epoch)
    lever = rec.imus["front_left"].mounting.lever_arm_m[0] - rec.imus["rear_left"].mounting.lever_arm_m[0]
    assert lever > 0.1
    with_swing = f.disp_w_m - r.disp_w_m
    without = (f.disp_w_m - f.swing_w_m) - (r.disp_w_m - r.swing_w_m)
    assert np.sqrt(np.mean(with_swing[..., 1] ** 2)) > 0.006
    assert np.sqrt(np.mean(without**2, axis=(0, 1))).max() < 0.001
    # The swing from the chassis gyro (what a run knows) against the ground truth's (its yaw noise).
    from wmigraph.predictions import swing_of_windows

    sw = swing_of_windows(rec, "front_left", f.epoch, f.disp_w_m.shape[1])
    assert np.sqrt(np.mean((sw - f.swing_w_m) ** 2)) < 5e-4
    from wmigraph.windows import hub_lever_x_m

    assert (hub_lever_x_m(rec, "front_left"), hub_lever_x_m(rec, "rear_left")) == (0.085, -0.085)
    assert hub_lever_x_m(rec, "chassis") == 0.0


def test_a_net_trained_without_the_swing_predicts_the_hubs_step(tiny_models, tiny_data):
    """Its predictions carry the swing (every reader gets the hub's displacement), its training
    targets do not, and the swing needs the heading-invariant net without the wheelbase term."""
    from wmigraph.datasets import load_recordings
    from wmigraph.predictions import predict_windows, swing_of_windows, window_predictions
    from wmigraph.training import _tensors

    model, ckpt = load_model(tiny_models / "wminet_hi.pt")
    rec = read_recording(SAMPLE)
    ws, plain, _, _ = window_predictions(model, ckpt, rec, "front_left")
    swung = {**ckpt, "train_config": {**ckpt["train_config"], "swing_removed": True}}
    _, mean, _, _ = window_predictions(model, swung, rec, "front_left")
    np.testing.assert_allclose(mean - plain, swing_of_windows(rec, "front_left", ws.epoch, 5), atol=1e-9)
    assert np.abs(mean - plain).max() > 0.001
    assert np.allclose(plain, predict_windows(model, ws.acc_mps2, ws.gyr_radps)[0])

    recs = load_recordings(tiny_data)[:1]
    cfg = TrainConfig(model="wminet_hi", swing_removed=True)
    t = _tensors(cfg, recs, reference_noise=True)
    a, b = (make_windows(recs[0], n, 120, 24) for n in cfg.imus)
    np.testing.assert_allclose(t["y"].numpy(), np.concatenate([a.disp_w_m - a.swing_w_m, b.disp_w_m - b.swing_w_m]))
    assert "swing" in t
    with pytest.raises(WmigraphError, match="swing_removed"):
        TrainConfig.from_yaml(_yaml(tiny_data, "model: wminet_hi\nswing_removed: true\nwc_in_nll: true\n"))


def _yaml(folder, text):
    path = folder.parent / "swing.yaml"
    path.write_text(text)
    return path


def test_window_stride_must_be_whole_intervals():
    with pytest.raises(WmigraphError, match="multiples of the 24 IMU samples"):
        make_windows(read_recording(SAMPLE), "front_left", stride=12)


def test_output_shapes():
    acc, gyr = torch.randn(7, 120, 3), torch.randn(7, 120, 3)
    assert WMINet()(acc, gyr).shape == (7, 5, 2)
    mean, log_var = WMINet(WMINetConfig(heading_invariant=True))(acc, gyr)
    assert mean.shape == log_var.shape == (7, 5, 2)
    assert DNet().eval()(torch.randn(7, 24, 6)).shape == (7,)


def test_network_overfits_one_small_batch():
    torch.manual_seed(0)
    ws = make_windows(read_recording(SAMPLE), "front_left")
    acc, gyr, y = (torch.from_numpy(a[:32]) for a in (ws.acc_mps2, ws.gyr_radps, ws.disp_n_m))
    net = WMINet()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    first = None
    for _ in range(400):
        loss = torch.mean((net(acc, gyr) - y) ** 2)
        first = first if first is not None else loss.item()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.01 * first


def test_wc_term_is_zero_for_exact_predictions():
    rec = read_recording(SAMPLE)
    f, r = make_windows(rec, "front_left"), make_windows(rec, "rear_left")
    t = lambda a: torch.from_numpy(np.asarray(a, dtype=np.float32))  # noqa: E731
    res = wheelbase_residual(
        t(f.disp_n_m), t(r.disp_n_m), t(f.start_xy_n_m), t(r.start_xy_n_m), rec.geometry.wheelbase_m
    )
    assert float(res.abs().max()) < 1e-5
    loss, parts = wc_loss(
        t(f.disp_n_m),
        t(r.disp_n_m),
        t(f.disp_n_m),
        t(r.disp_n_m),
        t(f.start_xy_n_m),
        t(r.start_xy_n_m),
        rec.geometry.wheelbase_m,
    )
    assert float(loss) < 1e-10 and parts["ld"] < 1e-10
    # ...and not zero when the predictions break the wheelbase.
    res = wheelbase_residual(
        t(f.disp_n_m) * 1.5, t(r.disp_n_m), t(f.start_xy_n_m), t(r.start_xy_n_m), rec.geometry.wheelbase_m
    )
    assert float(res.abs().max()) > 0.01


def test_gaussian_nll_prefers_the_right_variance():
    target = torch.zeros(1000)
    mean = torch.randn(1000, generator=torch.Generator().manual_seed(0)) * 0.1
    values = {
        lv: float(gaussian_nll(mean, torch.full((1000,), lv), target))
        for lv in (np.log(0.001), np.log(0.01), np.log(0.1))
    }
    assert min(values, key=values.get) == pytest.approx(np.log(0.01))


@pytest.mark.parametrize("model", ["wminet", "wminet_wc", "wminet_hi", "dnet"])
def test_training_loss_falls(tiny_data, tmp_path, model):
    cfg = TrainConfig(
        model=model,
        epochs=6,
        batch_size=64 if model != "dnet" else 256,
        val_fraction=0.34,
        window=24 if model == "dnet" else 120,
        imus=["chassis"] if model == "dnet" else ["front_left", "rear_left"],
        loss="l1" if model == "dnet" else "mse",
        lr=0.002 if model != "dnet" else 0.0025,
    )
    ckpt = train(cfg, tiny_data, tmp_path / "m.pt", progress=False)
    losses = [h["loss"] for h in ckpt["history"]]
    assert losses[-1] < losses[0]
    assert ckpt["metrics"]["windows_train"] > 50 and len(ckpt["recordings"]["validation"]) == 1
    model_, loaded = load_model(tmp_path / "m.pt", expected_type=model)
    assert loaded["data_fingerprint"] == ckpt["data_fingerprint"] and loaded["train_config"]["model"] == model


def _weights(path):
    return load_model(path)[0].state_dict()


def test_same_seed_same_weights_and_resume_matches(tiny_data, tmp_path):
    cfg = TrainConfig(model="wminet", epochs=3, batch_size=64, val_fraction=0.34)
    train(cfg, tiny_data, tmp_path / "a.pt", progress=False)
    train(cfg, tiny_data, tmp_path / "b.pt", progress=False)
    wa, wb = _weights(tmp_path / "a.pt"), _weights(tmp_path / "b.pt")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    other = TrainConfig(model="wminet", epochs=3, batch_size=64, val_fraction=0.34, seed=1)
    train(other, tiny_data, tmp_path / "c.pt", progress=False)
    wc = _weights(tmp_path / "c.pt")
    assert not all(torch.equal(wa[k], wc[k]) for k in wa)
    # Two epochs, then resume to three: the same weights as three at once.
    short = TrainConfig(model="wminet", epochs=2, batch_size=64, val_fraction=0.34)
    train(short, tiny_data, tmp_path / "r.pt", progress=False)
    with pytest.raises(WmigraphError, match="cannot resume"):
        train(cfg, tiny_data, tmp_path / "r.pt", resume=True, progress=False)  # config differs in epochs
    import torch as _t

    ck = _t.load(tmp_path / "r.pt", weights_only=False)
    ck["train_config"]["epochs"] = 3
    _t.save(ck, tmp_path / "r.pt")
    train(cfg, tiny_data, tmp_path / "r.pt", resume=True, progress=False)
    wr = _weights(tmp_path / "r.pt")
    assert all(torch.equal(wa[k], wr[k]) for k in wa)


def test_ensemble_is_the_members_average_with_their_spread_as_variance(tiny_data, tmp_path):
    cfg = TrainConfig(model="wminet_hi", epochs=2, batch_size=64, val_fraction=0.34)
    ckpt = train_ensemble(cfg, tiny_data, tmp_path / "e.pt", members=2, progress=False)
    assert [m["train_config"]["seed"] for m in ckpt["members"]] == [0, 1]
    # Member 0 is the plain seed-0 training, run as every unit of work runs (one torch thread: a
    # convolution split over more threads differs in the last bits).
    status, _ = call_unit(train, (cfg, tiny_data, tmp_path / "s0.pt", False, False))
    assert status == "ok"
    ens, loaded = load_model(tmp_path / "e.pt", expected_type="wminet_hi")
    single, _ = load_model(tmp_path / "s0.pt")
    assert isinstance(ens, Ensemble) and len(ens.members) == 2 and loaded["metrics"]["members"] == 2
    assert loaded["data_fingerprint"].count("+") == 1  # one fingerprint per member (evaluate records it)
    w0 = single.state_dict()
    assert all(torch.equal(w0[k], ens.members[0].state_dict()[k]) for k in w0)
    acc, gyr = torch.randn(5, 120, 3), torch.randn(5, 120, 3)
    with torch.inference_mode():
        (m0, lv0), (m1, lv1) = ens.members[0](acc, gyr), ens.members[1](acc, gyr)
        mean, log_var = ens(acc, gyr)
    assert torch.allclose(mean, 0.5 * (m0 + m1), atol=1e-6)
    spread = 0.25 * (m0 - m1) ** 2
    assert torch.allclose(torch.exp(log_var), 0.5 * (torch.exp(lv0) + torch.exp(lv1)) + spread, rtol=1e-5)
    assert not torch.allclose(m0, m1)  # the members differ: other seeds, other validation recordings
    assert "recordings" not in loaded and "calibration" not in loaded  # no one split to calibrate on
    dnets = [DNet().eval(), DNet().eval()]  # single-output members (D-Net, nav-frame WMINet): the mean
    x = torch.randn(4, 24, 6)
    with torch.inference_mode():
        assert torch.allclose(Ensemble(dnets)(x), 0.5 * (dnets[0](x) + dnets[1](x)), atol=1e-6)
    # Evaluation takes it like any checkpoint (and records it in config.yaml).
    from wmigraph.pipeline import EvaluationPipeline

    models = tmp_path / "models"
    models.mkdir()
    (tmp_path / "e.pt").rename(models / "wminet_hi.pt")
    table = EvaluationPipeline(
        str(SAMPLE), tmp_path / "results", models, ["wminet_hi", "graph_batch"], progress=False, figures=False
    ).run()
    assert np.isfinite(table.prmse_m).all() and (tmp_path / "results" / "config.yaml").is_file()


def test_wrong_model_type_is_refused(tiny_data, tmp_path):
    train(
        TrainConfig(model="dnet", imus=["chassis"], window=24, epochs=1, batch_size=256, val_fraction=0.34),
        tiny_data,
        tmp_path / "d.pt",
        progress=False,
    )
    with pytest.raises(WmigraphError, match="model_type is 'dnet', expected 'wminet'"):
        load_model(tmp_path / "d.pt", expected_type="wminet")


@pytest.mark.parametrize("model", ["wminet", "wminet_wc", "wminet_hi", "dnet"])
def test_shipped_checkpoints_match_their_configs(model):
    """The demo's checkpoints were trained with the committed configs (training/README.md)."""
    from conftest import REPO

    from wmigraph.tuning import pick_inflation

    net, ckpt = load_model(REPO / "data" / "checkpoints" / "paper" / f"{model}.pt", expected_type=model)
    # The graph's network covers every preset's speeds (the `wide` preset); the published
    # comparison models stay as published, on the paper preset.
    config, preset = ("wminet_hi_wide", "wide") if model == "wminet_hi" else (model, "paper")
    # (keys added since, swing_removed, at their defaults)
    assert (
        TrainConfig.of_checkpoint(ckpt).to_dict()
        == TrainConfig.from_yaml(REPO / "training" / f"{config}.yaml").to_dict()
    )
    assert ckpt["epoch"] == ckpt["train_config"]["epochs"]
    assert all(
        name.startswith(f"{preset}_") and "_test_" not in name
        for name in ckpt["recordings"]["train"] + ckpt["recordings"]["validation"]
    )
    if model == "wminet_hi":
        cal = ckpt["calibration"]
        assert cal["report"]["validation"]["recordings"] == ckpt["recordings"]["validation"]
        assert cal["report"]["validation"]["calibrated"]["mean_nees"] == pytest.approx(2.0, rel=0.05)
        choice = cal["report"]["graph_inflate_choice"]
        assert set(choice["recordings"]) == set(ckpt["recordings"]["validation"])
        means = {float(k): sum(v) / len(v) for k, v in choice["prmse_m"].items() if k != "no_nn"}
        assert pick_inflation(means) == cal["graph_inflate"]


def test_shipped_morpinet_dnet_is_trained_on_the_published_list():
    from conftest import REPO

    _, ckpt = load_model(REPO / "data" / "checkpoints" / "morpinet" / "dnet.pt", expected_type="dnet")
    assert (
        TrainConfig.of_checkpoint(ckpt).to_dict()
        == TrainConfig.from_yaml(REPO / "training" / "dnet_morpinet.yaml").to_dict()
    )
    used = ckpt["recordings"]["train"] + ckpt["recordings"]["validation"]
    assert sorted(used) == [f"morpinet_{m}" for m in "hjklmnor"] and len(ckpt["recordings"]["validation"]) == 1


def test_validation_on_the_most_precise_reference_whatever_the_seed(tmp_path):
    """``validation: precise_reference`` validates on the recordings whose reference track is the
    least noisy (what a variance calibration needs); "random" draws them with the seed."""
    from dataclasses import replace

    from wmigraph.recording_io import read_recording
    from wmigraph.training import _split_recordings
    from wmigraph.windows import reference_noise_m

    base = read_recording(SAMPLE)
    rng = np.random.default_rng(3)
    recs = []
    for name, sigma_m in (("a", 0.05), ("b", 0.002), ("c", 0.2)):
        gt = replace(
            base.ground_truth, pos_n_m=base.ground_truth.pos_n_m + rng.normal(0, sigma_m, (len(base.ground_truth), 3))
        )
        recs.append(replace(base, name=name, ground_truth=gt, split="train"))
    noise = [reference_noise_m(r) for r in recs]
    assert noise[1] < noise[0] < noise[2] and noise[2] > 0.1
    for seed in range(4):
        train_recs, val = _split_recordings(recs, 0.34, seed, "precise_reference")
        assert [r.name for r in val] == ["b"] and [r.name for r in train_recs] == ["a", "c"]
    drawn = {_split_recordings(recs, 0.34, seed)[1][0].name for seed in range(8)}
    assert len(drawn) > 1
    with pytest.raises(ConfigError, match="validation must be one of"):
        TrainConfig.from_yaml(_yaml(tmp_path / "x", "model: wminet_hi\nvalidation: best\n"))


def test_an_ensemble_that_shares_its_validation_is_calibrated_as_one_net(tiny_data, tmp_path):
    """``validation: precise_reference``: every member validates on the same recording, so the
    mixture's variance is calibrated there, as a single net's is (mean NEES 2 on it)."""
    from wmigraph.predictions import calibration_of

    cfg = TrainConfig(model="wminet_hi", epochs=2, batch_size=64, val_fraction=0.34, validation="precise_reference")
    ckpt = train_ensemble(cfg, tiny_data, tmp_path / "e.pt", members=2, progress=False)
    vals = [m["recordings"]["validation"] for m in ckpt["members"]]
    assert vals[0] == vals[1] == ckpt["recordings"]["validation"]
    cal = calibration_of(ckpt)
    assert cal.report["validation"]["recordings"] == vals[0] and cal.counts_reference_noise
    assert cal.report["validation"]["calibrated"]["mean_nees"] == pytest.approx(2.0, rel=0.05)
    _, loaded = load_model(tmp_path / "e.pt", expected_type="wminet_hi")
    assert loaded["calibration"] == ckpt["calibration"]
