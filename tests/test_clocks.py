"""Wheel IMU clocks against the chassis IMU's: a drift put into a simulated run is found and undone,
and a run whose clocks agree is left as it is."""

import dataclasses

import numpy as np
import pytest

from tests.conftest import sim_config
from wmigraph.clocks import MIN_CORRECTED_OFFSET_S, align_clocks, fit_clock
from wmigraph.recording import ImuStream


@pytest.fixture(scope="module")
def six_minutes():
    from wmigraph.sim.simulator import simulate_run

    cfg = sim_config(count=1, split="test", duration_s=[360.0, 360.0])
    ((spec, ss),) = cfg.runs()
    return simulate_run(cfg, spec, ss).recording


def _relative_truth(rec, name):
    """The simulator's own clock error of ``name`` against the chassis IMU's: (offset [s], drift [ppm])."""
    truth = rec.meta["simulation"]["truth"]["imus"]
    w, c = truth[name], truth["chassis"]
    return w["clock_offset_s"] - c["clock_offset_s"], w["clock_drift_ppm"] - c["clock_drift_ppm"]


def test_a_drifting_wheel_clock_is_found_and_undone(six_minutes):
    rec = six_minutes
    name = "front_left"
    s = rec.imus[name]
    # The wheel's stamps 40 ms behind at the start and 500 ppm slow: 0.22 s behind after 6 minutes.
    offset_s, drift_ppm = 0.04, 500.0
    late = ImuStream(
        s.name, s.t_s - (offset_s + 1e-6 * drift_ppm * s.t_s), s.acc_mps2, s.gyr_radps, s.mounting, s.rate_hz
    )
    bad = dataclasses.replace(rec, imus={**rec.imus, name: late}, derived={})
    own_offset, own_drift = _relative_truth(rec, name)
    fit = fit_clock(bad, late)
    assert fit is not None and fit.segments >= 4
    # lag(t) maps the late stamps back: + offset + drift * t (t on the late clock, to first order).
    assert fit.offset_s == pytest.approx(offset_s + own_offset, abs=0.005)
    assert fit.drift_ppm == pytest.approx(drift_ppm + own_drift, abs=20.0)

    fixed = align_clocks(bad)
    report = fixed.meta["clock_alignment"][name]
    assert report["applied"] and report["largest_offset_s"] > 0.2
    t_fixed = fixed.imus[name].t_s
    # Back on the chassis clock: within a few ms of the stamps the sensor had (its own clock error aside).
    inner = (t_fixed >= s.t_s[0]) & (t_fixed <= s.t_s[-1])
    restamped = np.interp(t_fixed[inner], s.t_s, s.t_s)  # the original stamps, where they lie
    expected = restamped + own_offset + 1e-6 * own_drift * restamped
    assert np.max(np.abs(t_fixed[inner] - expected)) < 0.01
    # The span the stream covered is still covered (its ends padded with the edge samples).
    assert t_fixed[0] <= s.t_s[0] + 1e-9 and t_fixed[-1] >= s.t_s[-1] - 1e-9
    assert np.all(np.diff(t_fixed) > 0)


def test_clocks_that_agree_are_left_alone(six_minutes):
    # The same run with every IMU put back on the true clock (the simulator's own offsets and
    # drifts undone; its jitter and every other sensor error kept).
    truth = six_minutes.meta["simulation"]["truth"]["imus"]
    imus = {}
    for name, s in six_minutes.imus.items():
        t = s.t_s * (1.0 + 1e-6 * truth[name]["clock_drift_ppm"]) + truth[name]["clock_offset_s"]
        imus[name] = ImuStream(s.name, t, s.acc_mps2, s.gyr_radps, s.mounting, s.rate_hz)
    rec = dataclasses.replace(six_minutes, imus=imus, derived={})
    out = align_clocks(rec)
    assert set(out.meta["clock_alignment"]) == set(rec.wheel_imus)
    for name, report in out.meta["clock_alignment"].items():
        assert not report["applied"], (name, report)
        assert report["largest_offset_s"] < MIN_CORRECTED_OFFSET_S / 2, (name, report)
        assert out.imus[name] is rec.imus[name]


def test_without_a_chassis_imu_nothing_is_aligned_and_a_restamp_is_reported(six_minutes):
    from wmigraph.pipeline import _quality_line

    no_chassis = dataclasses.replace(
        six_minutes, imus={k: v for k, v in six_minutes.imus.items() if k != "chassis"}, derived={}
    )
    assert align_clocks(no_chassis) is no_chassis
    fit = {"applied": True, "drift_ppm": -59.5, "largest_offset_s": 0.43}
    line = _quality_line({"clock_alignment": {"front_left": fit, "rear_left": {"applied": False}}})
    assert "front_left: clock re-stamped" in line and "-60 ppm" in line and "430 ms" in line
    assert "rear_left" not in line
