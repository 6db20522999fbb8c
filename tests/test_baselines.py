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
