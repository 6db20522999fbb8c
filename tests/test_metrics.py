"""Metrics against hand-computed cases."""

import numpy as np
import pytest

from wmigraph.metrics import (
    ate_m,
    final_error_m,
    path_length_m,
    prmse_m,
    rpe_m,
    tde_pct,
    trajectory_metrics,
    travelled_m,
)


def test_prmse_and_tde_by_hand():
    gt = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    est = gt + np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.0, -2.0]])
    # squared errors 0, 1, 2, 4 -> mean 7/4
    assert prmse_m(gt, est) == pytest.approx(np.sqrt(7 / 4))
    assert tde_pct(prmse_m(gt, est), 3.0) == pytest.approx(100 * np.sqrt(7 / 4) / 3)
    assert final_error_m(gt, est) == pytest.approx(2.0)


def test_path_length_by_hand_and_chords_ignore_jitter():
    assert path_length_m(np.array([[0, 0], [3, 4], [3, 0]])) == pytest.approx(9.0)
    t = np.linspace(0, 10, 1001)
    line = np.column_stack([t, np.zeros_like(t)])
    jitter = line + np.random.default_rng(0).normal(0, 0.01, line.shape)
    assert path_length_m(jitter) > 11.0  # noise inflates a plain sum
    assert path_length_m(jitter, 0.25) == pytest.approx(10.0, abs=0.05)


def test_travelled_counts_chords_and_leaves_out_the_last_partial_one():
    xy = np.array([[0, 0], [0.1, 0], [0.3, 0], [0.5, 0], [0.6, 0]])
    # chords of >= 0.25 m: 0 -> 0.3 (0.3 m), then 0.3 -> 0.6 (0.3 m); 0.5 is under the chord
    assert travelled_m(xy, 0.25) == pytest.approx([0, 0, 0.3, 0.3, 0.6])
    tail = np.vstack([xy, [[0.7, 0]]])  # 0.1 m past the last anchor: only path_length_m counts it
    assert travelled_m(tail, 0.25)[-1] == pytest.approx(0.6)
    assert path_length_m(tail, 0.25) == pytest.approx(0.7)


def test_ate_unaligned_and_aligned():
    t = np.arange(50) * 0.2
    gt = np.column_stack([np.cos(t), np.sin(t)]) * 5
    offset = gt + [1.0, -2.0]
    assert ate_m(t, gt, offset) == pytest.approx(np.sqrt(5.0))
    assert ate_m(t, gt, offset, aligned=True) == pytest.approx(0.0, abs=1e-9)
    c, s = np.cos(0.3), np.sin(0.3)
    rotated = gt @ np.array([[c, s], [-s, c]]) + [0.5, 0.5]
    assert ate_m(t, gt, rotated, aligned=True) == pytest.approx(0.0, abs=1e-9)


def test_rpe_of_a_scaled_straight_line():
    t = np.arange(201) * 0.2
    gt = np.column_stack([np.linspace(0, 20, 201), np.zeros(201)])
    est = gt * 1.1  # 10 % scale error: every 1 m segment is 0.1 m too long
    assert rpe_m(t, gt, est, 1.0) == pytest.approx(0.1, rel=1e-3)
    assert rpe_m(t, gt, est, 10.0) == pytest.approx(1.0, rel=1e-3)
    assert np.isnan(rpe_m(t[:5], gt[:5], est[:5], 10.0))


def test_trajectory_metrics_keys_and_perfect_estimate():
    t = np.arange(20) * 0.2
    gt = np.column_stack([t, np.sin(t)])
    m = trajectory_metrics(t, gt, gt)
    assert m["prmse_m"] == 0.0 and m["final_err_m"] == 0.0 and m["ate_aligned_m"] == pytest.approx(0.0, abs=1e-9)
    assert set(m) == {
        "distance_m",
        "prmse_m",
        "tde_pct",
        "ate_m",
        "ate_aligned_m",
        "rpe_1m_m",
        "rpe_10m_m",
        "final_err_m",
        "final_err_pct",
    }
