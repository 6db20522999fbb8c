"""Comparison methods: exact on noise-free data, and what each one needs."""

import numpy as np
import pytest
from conftest import SAMPLE, sim_config

from wmigraph.baselines.odometry import wheel_odometry, wheel_odometry_diff
from wmigraph.baselines.wmin import wmin_2d, wmin_3d
from wmigraph.errors import DataError
from wmigraph.protocol import Protocol
from wmigraph.recording_io import read_recording
from wmigraph.sim.simulator import simulate_run


@pytest.fixture(scope="module")
def clean_run():
    """Perfect sensors at 1200 Hz, no ground-truth noise, no slip: what the methods model."""
    cfg = sim_config(error_scale=0.0, rate_hz=1200, duration_s=40)
    sim = cfg.vehicle["simulation"]
    sim.update(
        rtk_noise_m=0.0,
        rtk_noise_vertical_m=0.0,
        gt_yaw_noise_deg=0.0,
        effective_track_factor=1.0,
        drive_slip_per_mps2=0.0,
        turn_slip_per_radps=0.0,
        effective_radius_run_spread=0.0,
        effective_radius_wheel_spread=0.0,
    )
    spec, ss = cfg.runs()[0]
    return simulate_run(cfg, spec, ss).recording


def _err(rec, traj):
    return np.linalg.norm(traj.xy_n_m - rec.ground_truth.pos_n_m[:, :2], axis=1).max()


@pytest.mark.parametrize(
    "method,tol_m", [(wmin_2d, 0.05), (wmin_3d, 0.05), (wheel_odometry, 0.01), (wheel_odometry_diff, 0.02)]
)
def test_methods_follow_noise_free_truth(clean_run, method, tol_m):
    traj = method(clean_run, Protocol.from_recording(clean_run))
    assert traj.xy_n_m.shape == (len(clean_run.ground_truth), 2)
    np.testing.assert_allclose(traj.xy_n_m[0], clean_run.ground_truth.pos_n_m[0, :2], atol=1e-9)
    assert _err(clean_run, traj) < tol_m


def test_wmin_drifts_on_real_sensor_errors():
    rec = read_recording(SAMPLE)
    traj = wmin_3d(rec, Protocol.from_recording(rec))
    assert _err(rec, traj) > 1.0  # biases and scale errors integrate twice


def test_differential_odometry_needs_both_sides():
    rec = read_recording(SAMPLE)
    for name in ("front_right", "rear_right"):
        del rec.imus[name]
    with pytest.raises(DataError, match="left and right wheel IMUs"):
        wheel_odometry_diff(rec, Protocol.from_recording(rec))


def test_protocol_needs_ground_truth():
    rec = read_recording(SAMPLE)
    rec.ground_truth = None
    with pytest.raises(DataError, match="evaluation needs ground truth"):
        Protocol.from_recording(rec)


def _turning_chassis_imu(rate_radps: float, duration_s: float = 4.0, roll_rad: float = 0.05):
    """A chassis IMU (body axes, slightly rolled) turning at ``rate_radps`` about up from its first sample."""
    from wmigraph.frames import G_MPS2
    from wmigraph.recording import ImuStream, Mounting

    t = np.arange(0.0, duration_s, 1.0 / 120.0)
    up_b = np.array([0.0, np.sin(roll_rad), np.cos(roll_rad)])  # gravity's reaction in the rolled body
    acc = np.tile(G_MPS2 * up_b, (len(t), 1))
    gyr = np.tile(rate_radps * up_b, (len(t), 1))
    return ImuStream("chassis", t, acc, gyr, Mounting("chassis", (0.0, 0.0, 0.0)), 120.0)


def test_morpinet_ahrs_follows_the_gyro_from_the_first_sample():
    """The AHRS's start-up (3 s with the heading held) is done before the recording, as the published
    code does it on a prepended static period: a recording that starts turning is followed at once."""
    from wmigraph.baselines.morpinet import ahrs_yaw_rad

    imu = _turning_chassis_imu(0.5)
    yaw = ahrs_yaw_rad(imu)
    turned = yaw - yaw[0]
    k = np.searchsorted(imu.t_s, [0.5, 2.0, 3.5])
    np.testing.assert_allclose(turned[k], 0.5 * imu.t_s[k], atol=np.deg2rad(0.5))
