"""WID car adapter on the real trials (skipped when ../shared/data/wid-car is absent)."""

import gzip
import shutil
import time

import numpy as np
import pytest
from conftest import SHARED_DATA

from wmigraph.datasets import load_recordings
from wmigraph.datasets.wid import load_trial, read_dot
from wmigraph.errors import DataError
from wmigraph.gaps import gaps_of

ROOT = SHARED_DATA / "wid-car"
pytestmark = pytest.mark.skipif(not ROOT.is_dir(), reason=f"real WID data not found at {ROOT}")

# The README's offsets, for checking the estimates (never used by the adapter).
README_OFFSETS = {
    "trial02": (-847.866, -715.120),
    "trial04": (-1892.982, -1760.306),
    "trial06": (-2299.670, -2166.973),
    "trial08": (-2600.801, -2468.089),
}
README_RADIAL_CM = {"front_right": 0.9, "rear_right": 0.6, "front_left": 1.0, "rear_left": 1.25}


@pytest.mark.parametrize("trial", sorted(README_OFFSETS))
def test_clock_b_matches_readme_within_its_uncertainty(trial):
    t0 = time.perf_counter()
    rec = load_trial(ROOT / trial)
    assert time.perf_counter() - t0 < 20.0  # generous for a loaded CI machine; the benchmark figure is in the notes
    sync = rec.meta["sync"]
    assert abs(sync["offset_clock_b_s"] - README_OFFSETS[trial][0]) < 0.010
    assert sync["clock_b_correlation"] > 0.99


@pytest.mark.parametrize("trial", sorted(README_OFFSETS))
def test_clock_a_matches_readme_within_its_uncertainty(trial):
    sync = load_trial(ROOT / trial).meta["sync"]
    assert abs(sync["offset_clock_a_s"] - README_OFFSETS[trial][1]) < 0.020


def test_units_frames_and_geometry():
    rec = load_trial(ROOT / "trial02", use_radial=True)
    fr = rec.imus["front_right"]
    assert fr.mounting.spin_axis_sensor == (0.0, 0.0, 1.0) and fr.mounting.side == -1
    moving = np.abs(fr.gyr_radps[:, 2]) > 5
    assert (
        np.median(fr.gyr_radps[moving, 2])
        < 0
        < np.median(rec.imus["front_left"].gyr_radps[np.abs(rec.imus["front_left"].gyr_radps[:, 2]) > 5, 2])
    )
    for wheel, cm in README_RADIAL_CM.items():
        assert abs(rec.imus[wheel].mounting.radial_offset_m * 100 - cm) < 0.15, wheel
    assert abs(rec.imus["front_left_radial"].mounting.radial_offset_m - 0.165) < 0.003
    gt = rec.ground_truth
    assert np.allclose(np.diff(gt.t_s), 0.2)
    dist = np.linalg.norm(np.diff(gt.pos_n_m[:, :2], axis=0), axis=1).sum()
    assert 515 < dist < 545  # README: 527 m
    assert abs(gt.pos_n_m[-1, 2] - gt.pos_n_m[0, 2] + 33) < 3  # 33 m downhill


def test_known_defect_is_reported_and_bridged():
    t, acc, gyr, report = read_dot(ROOT / "trial02" / "IMU2_radial.csv.gz")
    assert report["bad_samples"] == 2 and report["interpolated_samples"] >= 2
    assert np.isfinite(acc).all() and np.isfinite(gyr).all()
    assert np.allclose(np.diff(t), np.median(np.diff(t)), atol=2e-6)


def _copy_trial(tmp_path, trial="trial08"):
    dst = tmp_path / trial
    shutil.copytree(ROOT / trial, dst)
    return dst


def _rewrite(path, edit):
    lines = gzip.open(path, "rt").read().splitlines()
    lines = edit(lines)
    with gzip.open(path, "wt") as fh:
        fh.write("\n".join(lines) + "\n")


def test_long_gap_is_kept_as_a_gap(tmp_path):
    trial = _copy_trial(tmp_path)
    _rewrite(trial / "IMU4.csv.gz", lambda lines: lines[:2000] + lines[2050:])
    rec = load_trial(trial)
    d = rec.meta["defects"]["IMU4"]
    assert d["largest_gap_samples"] == 50 and d["gaps"] == 1 and abs(d["gap_total_s"] - 50 / 120) < 1e-3
    gaps = gaps_of(rec.imus["rear_left"])
    assert len(gaps) == 1 and abs(gaps[0, 1] - gaps[0, 0] - 51 / 120) < 2e-3


def test_short_gap_and_garbage_values_are_bridged(tmp_path):
    trial = _copy_trial(tmp_path)

    def edit(lines):
        parts = lines[3000].split(",")
        parts[8] = " Infinity"
        lines[3000] = ",".join(parts)
        return lines[:5000] + lines[5003:]

    _rewrite(trial / "IMU3.csv.gz", edit)
    rec = load_trial(trial)
    report = rec.meta["defects"]["IMU3"]
    assert report["bad_samples"] == 1 and report["largest_gap_samples"] == 3
    assert np.isfinite(rec.imus["front_left"].gyr_radps).all()


def test_missing_file_and_column(tmp_path):
    trial = _copy_trial(tmp_path)
    (trial / "CAR.csv.gz").unlink()  # required (clock B); a missing wheel DOT is not (test below)
    with pytest.raises(DataError, match="CAR.csv.gz: missing file"):
        load_trial(trial)
    trial2 = _copy_trial(tmp_path / "b")
    _rewrite(trial2 / "GNSS.csv.gz", lambda lines: [lines[0].replace("Gyro_Z", "Gyro_Q")] + lines[1:])
    with pytest.raises(DataError, match="GNSS.csv.gz: Gyro_Z: missing column"):
        load_trial(trial2)


def test_unsynchronisable_trial_is_refused(tmp_path):
    trial = _copy_trial(tmp_path)

    # The reference unit's yaw rate replaced by noise: clock B cannot be established.
    def edit(lines):
        rng = np.random.default_rng(0)
        out = [lines[0]]
        for line in lines[1:]:
            p = line.split(",")
            p[9] = f"{rng.normal():.3f}"
            out.append(",".join(p))
        return out

    _rewrite(trial / "GNSS.csv.gz", edit)
    with pytest.raises(DataError, match="clock B sync not established"):
        load_trial(trial)


def test_wheels_from_another_trial_are_left_out(tmp_path):
    # Clock A's wheels (IMU1, IMU2) taken from trial 02: their rolling rates match no left wheel.
    trial = _copy_trial(tmp_path)
    for stem in ("IMU1", "IMU2"):
        shutil.copy(ROOT / "trial02" / f"{stem}.csv.gz", trial / f"{stem}.csv.gz")
    rec = load_trial(trial)
    assert sorted(rec.imus) == ["chassis", "front_left", "rear_left"] and rec.meta["sync"]["offset_clock_a_s"] is None
    dropped = rec.meta["dropped_imus"]
    assert sorted(dropped) == ["front_right", "rear_right"]
    assert "IMU1.csv.gz: clock A sync not established" in dropped["front_right"]


@pytest.mark.parametrize("trial", ["trial02", "trial08"])
def test_right_wheels_only_sync_from_gnss_speed(tmp_path, trial):
    """Without the left wheels' DOTs no wheel spans the clocks: clock A comes from the rear hub's
    rolling speed against the GNSS speed, within the README's 20 ms."""
    dst = tmp_path / trial
    dst.mkdir()
    for f in (ROOT / trial).iterdir():
        if not f.name.startswith(("IMU3", "IMU4")):
            (dst / f.name).symlink_to(f)
    rec = load_trial(dst)
    sync = rec.meta["sync"]
    assert sorted(rec.imus) == ["chassis", "front_right", "rear_right"] and "GNSS speed" in sync["clock_a_from"]
    assert abs(sync["offset_clock_a_s"] - README_OFFSETS[trial][1]) < 0.020
    assert abs(sync["offset_clock_b_s"] - README_OFFSETS[trial][0]) < 0.010


def test_every_dot_cut_two_seconds_still_synchronises(tmp_path):
    trial = _copy_trial(tmp_path)
    for stem in ("CAR", "IMU1", "IMU2", "IMU3", "IMU4"):
        _rewrite(trial / f"{stem}.csv.gz", lambda lines: lines[: 2 + 70 * 120] + lines[2 + 72 * 120 :])
    rec = load_trial(trial)
    assert all(len(gaps_of(s)) == 1 for s in rec.imus.values())
    assert abs(rec.meta["sync"]["offset_clock_a_s"] - README_OFFSETS["trial08"][1]) < 0.020


def test_an_incomplete_trial_loads_without_its_missing_wheel_dots(tmp_path):
    trial = _copy_trial(tmp_path)
    (trial / "IMU2.csv.gz").unlink()  # rear right: clock A still has the front right
    rec = load_trial(trial)
    assert rec.meta["missing_files"] == ["IMU2.csv.gz"] and "rear_right" not in rec.imus
    assert abs(rec.meta["sync"]["offset_clock_a_s"] - README_OFFSETS["trial08"][1]) < 0.020
    # Evaluation runs on it and says so (stderr, and config.yaml's data_quality).
    import yaml

    from wmigraph.pipeline import EvaluationPipeline

    EvaluationPipeline(f"wid:{trial}", tmp_path / "res", None, ["wheel_odometry"], progress=False, figures=False).run()
    quality = yaml.safe_load((tmp_path / "res" / "config.yaml").read_text())["data_quality"]["wid_trial08"]
    assert quality["missing_files"] == ["IMU2.csv.gz"] and quality["sync"]["clock_b_correlation"] > 0.99
    for stem in ("IMU1", "IMU1_radial", "IMU2_radial"):  # no clock-A DOT left: nothing to synchronise
        (trial / f"{stem}.csv.gz").unlink(missing_ok=True)
    rec = load_trial(trial)
    assert rec.meta["sync"]["offset_clock_a_s"] is None and set(rec.wheel_imus) == {"front_left", "rear_left"}


def test_dataset_spec_marks_test_trials():
    recs = load_recordings(f"wid:{ROOT}@08")
    assert [r.split for r in recs] == ["train", "train", "train", "test"]


def _nan_burst(lines):
    for i in range(4000, 4200):
        parts = lines[i].split(",")
        parts[5] = " NaN"
        lines[i] = ",".join(parts)
    return lines


def _duplicate_block(lines):
    return lines[:6000] + lines[5900:6000] + lines[6000:]


def _truncate_bytes(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])


WID_CORRUPTIONS = {
    "NaN burst in a hub DOT": ("IMU3", _nan_burst),
    "gap of 500 samples": ("IMU2", lambda lines: lines[:3000] + lines[3500:]),
    "duplicated block of times": ("IMU4", _duplicate_block),
    "truncated hub DOT file": ("IMU1", None),
    "truncated CAR file": ("CAR", None),
}


@pytest.mark.parametrize("case", sorted(WID_CORRUPTIONS))
def test_corrupted_real_trial_loads_marked_or_is_refused_in_one_line(tmp_path, case):
    stem, edit = WID_CORRUPTIONS[case]
    trial = _copy_trial(tmp_path)
    if edit is None:
        _truncate_bytes(trial / f"{stem}.csv.gz")
    else:
        _rewrite(trial / f"{stem}.csv.gz", edit)
    try:
        rec = load_trial(trial)
    except DataError as exc:
        assert stem == "CAR" and "\n" not in str(exc) and "CAR.csv.gz" in str(exc)  # only the clock-B DOT is required
        return
    assert "chassis" in rec.imus and all(
        np.isfinite(s.gyr_radps).all() and np.isfinite(s.acc_mps2).all() for s in rec.imus.values()
    )
    marked = rec.meta["defects"].get(stem) or rec.meta["dropped_imus"]
    assert marked, rec.meta


def test_the_antenna_option_moves_every_lever_arm_and_the_fit_finds_it_behind_the_centre():
    """``wid:PATH?antenna_x_m=X``: every IMU's lever arm is measured from an antenna X ahead of the
    car's centre; the shared trials' own fit (the antenna ahead of the rear axle, from the track's
    direction against the gyro heading in turns) puts it between the axles, behind the centre."""
    from wmigraph.datasets import load_recordings
    from wmigraph.heading import ahead_of_turn_point_m

    (centre,) = load_recordings(f"wid:{ROOT / 'trial08'}?antenna_x_m=0")
    (moved,) = load_recordings(f"wid:{ROOT / 'trial08'}?antenna_x_m=-0.8")
    assert moved.meta["antenna_x_m"] == -0.8
    for name, s in centre.imus.items():
        shift = np.subtract(moved.imus[name].mounting.lever_arm_m, s.mounting.lever_arm_m)
        np.testing.assert_allclose(shift, [0.8, 0.0, 0.0], atol=1e-12)
    k, var = ahead_of_turn_point_m(centre, min_speed_mps=3.0)
    assert 0.0 < k < 0.5 * centre.geometry.wheelbase_m and np.sqrt(var) < 0.1
    for bad in ("antenna=1", "antenna_x_m=nan"):
        with pytest.raises(DataError, match="antenna_x_m"):
            load_recordings(f"wid:{ROOT / 'trial08'}?{bad}")
