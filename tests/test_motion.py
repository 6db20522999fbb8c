"""Motion building blocks: smoothness, distances, preset structure."""

import numpy as np
import pytest

from wmigraph.sim.motion import CumulativeIntegral, HeadingPath, LegPiece, SpeedProfile, TurnPiece, smootherstep
from wmigraph.sim.simulator import SimConfig


def test_smootherstep_derivatives_match_finite_differences():
    u = np.linspace(0.05, 0.95, 19)
    h = 1e-6
    f, df, ddf = smootherstep(u)
    np.testing.assert_allclose(df, (smootherstep(u + h)[0] - smootherstep(u - h)[0]) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(ddf, (smootherstep(u + h)[1] - smootherstep(u - h)[1]) / (2 * h), atol=1e-5)
    assert smootherstep(0.0)[0] == 0.0 and smootherstep(1.0)[0] == 1.0


def test_speed_profile_distance_is_integral_of_speed():
    prof = SpeedProfile([(10.0, 0.0), (20.0, 0.4), (15.0, 0.2), (10.0, 0.0)], 2.0)
    t = np.linspace(0, prof.t_end_s, 200001)
    v, a, _, s = prof.evaluate(t)
    np.testing.assert_allclose(s[-1], np.trapezoid(v, t), rtol=1e-7)
    np.testing.assert_allclose(s[-1], prof.distance_m, rtol=1e-12)
    np.testing.assert_allclose(np.gradient(v, t)[1:-1], a[1:-1], atol=2e-4)
    assert v[0] == 0.0 and v[-1] == 0.0


def test_heading_path_is_c2_across_pieces():
    path = HeadingPath([LegPiece(5.0, 0.2, 0.6, 2.0), TurnPiece(2.0, 0.2, np.pi), LegPiece(4.0, 0.2 + np.pi)])
    s = np.linspace(0, path.length_m, 400001)
    psi, dpsi, ddpsi = path.evaluate(s)
    ds = s[1] - s[0]
    np.testing.assert_allclose(np.gradient(psi, ds)[2:-2], dpsi[2:-2], atol=1e-4)
    np.testing.assert_allclose(np.gradient(dpsi, ds)[2:-2], ddpsi[2:-2], atol=2e-3)
    assert np.max(np.abs(np.diff(ddpsi))) < 1e-2  # no curvature-rate jumps at the joints


def test_cumulative_integral_is_accurate():
    F = CumulativeIntegral(lambda t: np.cos(3.0 * t), 0.0, 10.0)
    t = np.linspace(0.0, 10.0, 1237)
    np.testing.assert_allclose(F(t), np.sin(3.0 * t) / 3.0, atol=1e-9)


@pytest.mark.parametrize("preset,counts", [("paper", {"train": 24, "test": 2}), ("varied", {"train": 16, "test": 4})])
def test_presets_have_the_documented_runs(preset, counts):
    cfg = SimConfig.load(preset)
    runs = cfg.runs()
    assert {k: sum(r.split == k for r, _ in runs) for k in counts} == counts
    for spec, _ in runs:
        assert 120.0 - 1e-6 <= spec.speed.t_end_s <= 300.0 + 1e-6
        assert abs(spec.path.length_m - spec.speed.distance_m) < 1e-6
        v, *_ = spec.speed.evaluate(np.array([5.0, spec.speed.t_end_s - 5.0]))
        assert np.all(v == 0.0)  # standstill at both ends
    if preset == "paper":
        for spec, _ in runs:
            assert len(spec.path.pieces) == 1  # one way along the course axis
            if spec.split == "test":
                # The test courses advance 12 m along their axis.
                leg = spec.path.pieces[0]
                s = np.linspace(0, spec.path.length_m, 50001)
                along = np.cos(spec.path.evaluate(s)[0] - leg.heading_rad)
                assert abs(np.trapezoid(along, s) - 12.0) < 0.01
                assert spec.speed.t_end_s <= 240.0 + 1e-6


def test_varied_preset_covers_all_headings():
    cfg = SimConfig.load("varied")
    headings = []
    for spec, _ in cfg.runs():
        s = np.linspace(0, spec.path.length_m, 2000)
        headings.append(spec.path.evaluate(s)[0])
    h = np.mod(np.concatenate(headings), 2 * np.pi)
    counts, _ = np.histogram(h, bins=8, range=(0, 2 * np.pi))
    assert np.all(counts > 0.03 * h.size)
