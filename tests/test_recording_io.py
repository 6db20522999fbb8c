"""Recording format: round trip, and one clear error per kind of bad input."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from conftest import SAMPLE

from wmigraph.errors import DataError
from wmigraph.recording_io import IMU_COLUMNS, read_recording, write_recording


def test_sample_reads_with_plain_pandas():
    for path in SAMPLE.glob("imu_*.csv"):
        df = pd.read_csv(path)
        assert tuple(df.columns) == IMU_COLUMNS
        assert len(df) == 3601
    gt = pd.read_csv(SAMPLE / "gt.csv")
    assert list(gt.columns[:5]) == ["t_s", "x_m", "y_m", "z_m", "yaw_rad"]
    assert {"front_left_x_m", "rear_right_y_m"} <= set(gt.columns)
    meta = json.loads((SAMPLE / "meta.json").read_text())
    assert set(meta["geometry"]) == {"wheel_radius_m", "wheelbase_m", "track_m"}
    assert set(meta["imus"]) == {"front_left", "front_right", "rear_left", "rear_right", "chassis"}
    assert meta["split"] == "test"


def test_round_trip(tmp_path):
    rec = read_recording(SAMPLE)
    write_recording(rec, tmp_path / "copy")
    again = read_recording(tmp_path / "copy")
    assert again.geometry == rec.geometry
    assert again.imus.keys() == rec.imus.keys()
    for name, s in rec.imus.items():
        np.testing.assert_allclose(again.imus[name].acc_mps2, s.acc_mps2, atol=1e-6)
        np.testing.assert_allclose(again.imus[name].gyr_radps, s.gyr_radps, atol=1e-7)
        assert again.imus[name].mounting == s.mounting
    np.testing.assert_allclose(again.ground_truth.pos_n_m, rec.ground_truth.pos_n_m, atol=1e-5)
    assert again.ground_truth.hub_xy_n_m.keys() == rec.ground_truth.hub_xy_n_m.keys()


def _edit_csv(path, edit):
    df = pd.read_csv(path)
    edit(df)
    df.to_csv(path, index=False)


def _expect(folder, file_part, field_part, problem_part):
    with pytest.raises(DataError) as exc:
        read_recording(folder)
    msg = str(exc.value)
    assert file_part in msg and problem_part in msg, msg
    if field_part:
        assert field_part in msg, msg
    assert "\n" not in msg


def test_missing_meta(sample_copy):
    (sample_copy / "meta.json").unlink()
    _expect(sample_copy, "meta.json", None, "missing file")


def test_missing_imu_file_loads_without_it(sample_copy):
    (sample_copy / "imu_rear_left.csv").unlink()
    rec = read_recording(sample_copy)
    assert "rear_left" not in rec.imus and len(rec.imus) == 4 and rec.meta["missing_files"] == ["imu_rear_left.csv"]


def test_no_usable_imu_is_refused(sample_copy):
    for path in sample_copy.glob("imu_*.csv"):
        path.unlink()
    _expect(sample_copy, "rec", "imus", "no usable IMU")


def test_missing_column(sample_copy):
    _edit_csv(sample_copy / "imu_front_left.csv", lambda df: df.pop("gyr_y_radps"))
    _expect(sample_copy, "imu_front_left.csv", "gyr_y_radps", "missing column")


def test_missing_gt_column(sample_copy):
    _edit_csv(sample_copy / "gt.csv", lambda df: df.pop("yaw_rad"))
    _expect(sample_copy, "gt.csv", "yaw_rad", "missing column")


def test_truth_on_other_epochs(sample_copy):
    _edit_csv(sample_copy / "truth.csv", lambda df: df.drop(df.index[-1], inplace=True))
    _expect(sample_copy, "truth.csv", "t_s", "epochs differ")


def test_truth_is_what_metrics_score_against(sample_copy):
    rec = read_recording(sample_copy)
    gt = rec.ground_truth
    assert gt.exact_xy_n_m.shape == (len(gt), 2) and np.array_equal(gt.score_xy_n_m, gt.exact_xy_n_m)
    # The RTK-like gt.csv is the truth plus correlated noise of about 1.5 cm per axis.
    noise = gt.pos_n_m[:, :2] - gt.exact_xy_n_m
    assert 0.003 < np.sqrt(np.mean(noise**2)) < 0.04


def test_missing_geometry_field(sample_copy):
    meta = json.loads((sample_copy / "meta.json").read_text())
    del meta["geometry"]["wheelbase_m"]
    (sample_copy / "meta.json").write_text(json.dumps(meta))
    _expect(sample_copy, "meta.json", "geometry.wheelbase_m", "missing")


def test_nan_and_inf_samples_are_repaired_and_marked(sample_copy):
    clean = read_recording(SAMPLE)
    _edit_csv(sample_copy / "imu_chassis.csv", lambda df: df.loc.__setitem__((100, "acc_z_mps2"), np.nan))
    _edit_csv(sample_copy / "imu_front_right.csv", lambda df: df.loc.__setitem__((7, "gyr_x_radps"), np.inf))
    rec = read_recording(sample_copy)
    for name, row in (("chassis", 100), ("front_right", 7)):
        d = rec.meta["defects"][name]
        assert d["bad_samples"] == 1 and d["non_finite"] == 1 and d["interpolated_samples"] == 1 and d["gaps"] == 0
        s, c = rec.imus[name], clean.imus[name]
        assert len(s) == len(c) and np.isfinite(s.gyr_radps).all() and np.isfinite(s.acc_mps2).all()
        np.testing.assert_allclose(s.t_s, c.t_s, atol=3e-4)  # back at its time (within the 100 us jitter)
        np.testing.assert_allclose(s.gyr_radps[row], 0.5 * (c.gyr_radps[row - 1] + c.gyr_radps[row + 1]), atol=1e-9)


def test_long_hole_is_kept_as_a_gap(sample_copy):
    _edit_csv(sample_copy / "imu_rear_left.csv", lambda df: df.drop(index=range(1200, 1440), inplace=True))
    rec = read_recording(sample_copy)
    d = rec.meta["defects"]["rear_left"]
    assert d["gaps"] == 1 and 1.99 < d["largest_gap_s"] < 2.02 and len(rec.imus["rear_left"]) == 3601 - 240


def test_text_value(sample_copy):
    path = sample_copy / "gt.csv"
    lines = path.read_text().splitlines()
    parts = lines[5].split(",")
    parts[1] = "abc"
    lines[5] = ",".join(parts)
    path.write_text("\n".join(lines) + "\n")
    _expect(sample_copy, "gt.csv", "x_m", "non-numeric value 'abc' in data row 5")


def test_duplicated_and_backwards_times_are_dropped(sample_copy):
    def edit(df):
        df.loc[50, "t_s"] = df.loc[49, "t_s"]
        df.loc[900, "t_s"] = df.loc[800, "t_s"]

    _edit_csv(sample_copy / "imu_rear_right.csv", edit)
    rec = read_recording(sample_copy)
    d = rec.meta["defects"]["rear_right"]
    assert (
        d["time_not_increasing"] == 2
        and d["interpolated_samples"] == 2
        and np.all(np.diff(rec.imus["rear_right"].t_s) > 0)
    )


def test_sample_rate_far_from_declared(sample_copy):
    meta = json.loads((sample_copy / "meta.json").read_text())
    meta["imus"]["front_left"]["rate_hz"] = 100
    (sample_copy / "meta.json").write_text(json.dumps(meta))
    _expect(sample_copy, "imu_front_left.csv", "t_s", "sample rate 120.00 Hz differs from the declared 100 Hz")


@pytest.mark.parametrize("imu", ["rear_left", "chassis"])  # a wheel and a chassis gyro have different limits
def test_gyro_in_degrees(sample_copy, imu):
    def edit(df):
        for c in ("gyr_x_radps", "gyr_y_radps", "gyr_z_radps"):
            df[c] = np.rad2deg(df[c])

    _edit_csv(sample_copy / f"imu_{imu}.csv", edit)
    _expect(sample_copy, f"imu_{imu}.csv", "gyr_", "look like deg/s")


def test_acc_in_g(sample_copy):
    def edit(df):
        for c in ("acc_x_mps2", "acc_y_mps2", "acc_z_mps2"):
            df[c] = df[c] / 9.80665

    _edit_csv(sample_copy / "imu_front_left.csv", edit)
    _expect(sample_copy, "imu_front_left.csv", "acc_", "look like g")


def test_invalid_json(sample_copy):
    (sample_copy / "meta.json").write_text("{not json")
    _expect(sample_copy, "meta.json", None, "not valid JSON")


def test_cli_reports_one_line_and_exit_2(sample_copy):
    _edit_csv(sample_copy / "imu_rear_left.csv", lambda df: df.pop("gyr_y_radps"))
    proc = subprocess.run(
        [sys.executable, "-m", "wmigraph.cli", "check", str(sample_copy)], capture_output=True, text=True
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "imu_rear_left.csv: gyr_y_radps: missing column" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""
