"""Physics of the simulator, checked by code that does not share its code path."""

import filecmp

import numpy as np
import pytest
import strapdown_reference as strapdown
from conftest import SAMPLE, sim_config

from wmigraph.frames import G_MPS2
from wmigraph.sim.motion import HeadingPath, LegPiece, SpeedProfile
from wmigraph.sim.scenario import RunSpec
from wmigraph.sim.simulator import simulate_preset, simulate_run


def _run(cfg):
    spec, ss = cfg.runs()[0]
    return simulate_run(cfg, spec, ss)


def _static_run(cfg, seconds):
    spec = RunSpec("static", None, SpeedProfile([(seconds, 0.0)], 1.0), HeadingPath([LegPiece(1.0, 0.3)]), {})
    _, ss = cfg.runs()[0]
    return simulate_run(cfg, spec, ss)


def test_rest_accelerometer_norm_is_g_within_noise():
    # Only white noise: the mean norm at rest must be g to within a few standard errors.
    cfg = sim_config(error_scale=0.0)
    noise_only = cfg.sensor.__class__(
        **{
            **vars(cfg.sensor),
            "acc_noise_density_mps2_rthz": 120e-6 * G_MPS2,
            "gyro_noise_density_radps_rthz": np.deg2rad(0.007),
        }
    )
    cfg.sensor = noise_only
    run = _run(cfg)
    sigma = noise_only.acc_noise_density_mps2_rthz * np.sqrt(cfg.imu_rate_hz)
    for name, s in run.recording.imus.items():
        rest = s.t_s < 9.5  # the motion starts at 10 s
        norm = np.linalg.norm(s.acc_mps2[rest], axis=1)
        assert abs(norm.mean() - G_MPS2) < 4 * sigma / np.sqrt(rest.sum()) + 1e-5, name
        assert 0.9 * sigma < norm.std() < 1.1 * sigma, name


def test_rest_accelerometer_norm_with_all_errors_within_error_budget():
    cfg = sim_config()
    run = _run(cfg)
    s = cfg.sensor
    budget = np.sqrt(3) * s.acc_turn_on_bias_max_mps2 + 4 * s.acc_scale_factor_std * G_MPS2 + 0.01
    for name, imu in run.recording.imus.items():
        rest = imu.t_s < 9.5
        assert abs(np.linalg.norm(imu.acc_mps2[rest], axis=1).mean() - G_MPS2) < budget, name


def test_spin_gyro_equals_rolling_speed_over_radius_within_slip():
    cfg = sim_config(error_scale=0.0, rate_hz=120)
    run = _run(cfg)
    rec = run.recording
    sim = cfg.vehicle["simulation"]
    for name, kin in run.wheels.items():
        imu = rec.imus[name]
        r_eff = rec.meta["simulation"]["truth"]["imus"][name]["effective_radius_m"]
        t = imu.t_s[(imu.t_s > 1.0) & (imu.t_s < imu.t_s[-1] - 1.0)]
        # Rolling speed from the true hub track alone: finite differences along the body's forward axis.
        h = 1e-4
        v_hub = (kin.hub_position_n_m(t + h) - kin.hub_position_n_m(t - h)) / (2 * h)
        st = run.motion.state(t)
        fwd = st.R_n_b[:, :, 0]
        v_fwd = np.einsum("ij,ij->i", v_hub, fwd)
        spin = np.interp(t, imu.t_s, imu.gyr_radps @ np.asarray(imu.mounting.spin_axis_sensor))
        side = 1.0 if name.endswith("left") else -1.0
        # The axle gyro sees rolling plus the body's pitch rate (roughness): remove the latter.
        rolled = (side * spin - st.omega_b_radps[:, 1]) * r_eff
        yaw_rate = st.omega_b_radps[:, 2]
        half_track = 0.5 * rec.geometry.track_m
        turn_slip = rec.meta["simulation"]["truth"]["turn_slip_per_radps"]
        slip_ratio = sim["drive_slip_per_mps2"] * np.abs(st.accel_fwd_mps2) + turn_slip * np.abs(yaw_rate)
        slip_bound = (
            (sim["effective_track_factor"] - 1.0) * np.abs(yaw_rate) * half_track
            + slip_ratio * (np.abs(v_fwd) + 0.05)
            + 2e-3 * np.abs(v_fwd)
            + 1e-3
        )
        assert np.all(np.abs(rolled - v_fwd) <= slip_bound), name
        # And exactly the documented slip model: skid-steer turn slip plus drive slip.
        y_hub = half_track * side
        expected = (v_fwd - (sim["effective_track_factor"] - 1.0) * yaw_rate * y_hub) * (
            1.0 + sim["drive_slip_per_mps2"] * st.accel_fwd_mps2 + turn_slip * (np.hypot(yaw_rate, 0.05) - 0.05)
        )
        np.testing.assert_allclose(rolled, expected, atol=5e-4)
        # Spin sign: forward rolling is positive about the outward axle for left wheels, negative for right.
        moving = v_fwd > 0.1
        assert np.all(np.sign(spin[moving]) == side), name


@pytest.mark.parametrize("radial_m", [0.0, 0.01])
def test_strapdown_of_noise_free_hub_imu_reproduces_truth(radial_m):
    """Noise-free sensors through an independent RK4 strapdown: millimetres over a minute."""
    cfg = sim_config(error_scale=0.0, rate_hz=480, duration_s=75, radial_m=radial_m)
    run = _run(cfg)
    for name in ("front_left", "rear_right"):
        imu, kin = run.recording.imus[name], run.wheels[name]
        keep = (imu.t_s >= 5.0) & (imu.t_s <= 65.0)
        t = imu.t_s[keep]
        truth = kin.sensor_position_n_m(t)  # = hub position when radial_m == 0
        if radial_m == 0.0:
            np.testing.assert_allclose(truth, kin.hub_position_n_m(t), atol=1e-12)
        h = 1e-5
        v0 = (kin.sensor_position_n_m(t[:1] + h)[0] - kin.sensor_position_n_m(t[:1] - h)[0]) / (2 * h)
        pos = strapdown.integrate(t, imu.acc_mps2[keep], imu.gyr_radps[keep], kin.R_n_s(t[:1])[0], v0, truth[0])
        err = np.linalg.norm(pos - truth, axis=1)
        travelled = np.linalg.norm(np.diff(truth[:, :2], axis=0), axis=1).sum()
        assert travelled > 15.0
        assert err.max() < 2e-3, f"{name}: {err.max():.2e} m"


def test_noise_densities_match_configuration():
    cfg = sim_config()
    run = _static_run(cfg, 100.0)  # 12,000 samples: the densities to about 2 % (the tolerance is 10 %)
    fs = cfg.imu_rate_hz
    for name, imu in run.recording.imus.items():
        # First differences remove bias and scale errors; white noise of density N has per-sample std N*sqrt(fs).
        gyr_density = np.diff(imu.gyr_radps, axis=0).std(axis=0) / np.sqrt(2.0 * fs)
        acc_density = np.diff(imu.acc_mps2, axis=0).std(axis=0) / np.sqrt(2.0 * fs)
        np.testing.assert_allclose(np.rad2deg(gyr_density), 0.007, rtol=0.10, err_msg=name)
        np.testing.assert_allclose(acc_density / G_MPS2 * 1e6, 120.0, rtol=0.10, err_msg=name)


def test_same_seed_is_byte_identical_and_other_seed_differs(tmp_path):
    a = simulate_preset("sample", tmp_path / "a", progress=False)[0]
    b = simulate_preset("sample", tmp_path / "b", progress=False)[0]
    c = simulate_preset("sample", tmp_path / "c", seed=2, progress=False)[0]
    names = sorted(p.name for p in a.iterdir())
    match, mismatch, errors = filecmp.cmpfiles(a, b, names, shallow=False)
    assert mismatch == [] and errors == [] and len(match) == len(names) == 8
    _, mismatch_c, _ = filecmp.cmpfiles(a, c, names, shallow=False)
    assert {"imu_front_left.csv", "gt.csv", "imu_chassis.csv"} <= set(mismatch_c)


def test_shipped_sample_is_what_the_simulator_makes(tmp_path):
    made = simulate_preset("sample", tmp_path / "s", progress=False)[0]
    names = sorted(p.name for p in SAMPLE.iterdir())
    assert names == sorted(p.name for p in made.iterdir())
    match, mismatch, errors = filecmp.cmpfiles(SAMPLE, made, names, shallow=False)
    assert mismatch == [] and errors == [], "regenerate data/sample (see README)"


@pytest.mark.parametrize("icr_offset_m", [0.0, 0.3])
def test_turn_point_fit_recovers_the_simulated_side_slide(icr_offset_m):
    """A vehicle turning about a point ``icr_offset_m`` ahead of its reference point (the reference
    slides sideways at -offset x yaw rate): the fit of the reference's track direction against the
    chassis gyro heading puts the reference that far behind the point it turns about."""
    from wmigraph.heading import ahead_of_turn_point_m

    cfg = sim_config(
        duration_s=90,
        course="random",
        leg_length_m=[4, 8],
        turn_deg=[60, 150],
        turn_radius_m=[0.5, 1.0],
        speed_mps=[0.4, 0.6],
    )
    cfg.vehicle["simulation"]["icr_offset_m"] = icr_offset_m
    spec, ss = cfg.runs()[0]
    rec = simulate_run(cfg, spec, ss).recording
    k, var = ahead_of_turn_point_m(rec, min_speed_mps=0.2)
    assert abs(k + icr_offset_m) < 0.05 and np.sqrt(var) < 0.05
