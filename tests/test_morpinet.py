"""MoRPINet adapter on the real missions (skipped when ../shared/data/morpinet is absent)."""

import gzip
import shutil

import numpy as np
import pytest
from conftest import SHARED_DATA

from wmigraph.datasets import load_recordings
from wmigraph.datasets.morpinet import load_mission
from wmigraph.errors import DataError, WmigraphError

ROOT = SHARED_DATA / "morpinet"
pytestmark = pytest.mark.skipif(not ROOT.is_dir(), reason=f"real MoRPINet data not found at {ROOT}")


def test_mission_loads_in_enu_and_rad_per_s():
    rec = load_mission(ROOT, "h")
    assert set(rec.imus) == {f"chassis_{k}" for k in range(1, 6)} and rec.split == "train"
    imu = rec.imus["chassis_1"]
    raw = np.load(gzip.open(ROOT / "imu" / "IMU_h_1.npy.gz"))
    np.testing.assert_allclose(imu.gyr_radps, np.deg2rad(raw[:, 3:]))
    ned = np.load(gzip.open(ROOT / "rtk" / "ned_h.npy.gz"))
    np.testing.assert_allclose(rec.ground_truth.pos_n_m, np.column_stack([ned[:, 1], ned[:, 0], -ned[:, 2]]))
    sync = rec.meta["sync"]
    assert abs(sync["imu_offset_s"]) <= 1.0 and sync["correlation"] > 0.8


def test_straight_missions_keep_the_published_alignment():
    rec = load_mission(ROOT, "b")
    assert rec.split == "test" and rec.meta["sync"]["imu_offset_s"] == 0.0
    assert "published alignment" in rec.meta["sync"]["method"]


def test_spec_prefix_and_unknown_dataset():
    recs = load_recordings(f"morpinet:{ROOT}")
    assert len(recs) == 11 and {r.split for r in recs} == {"train", "test"}
    with pytest.raises(WmigraphError, match="unknown dataset 'nope'"):
        load_recordings("nope:/x")


def test_truncated_imu_file_is_refused(tmp_path):
    shutil.copytree(ROOT / "rtk", tmp_path / "rtk")
    (tmp_path / "imu").mkdir()
    raw = np.load(gzip.open(ROOT / "imu" / "IMU_c_1.npy.gz"))
    with gzip.open(tmp_path / "imu" / "IMU_c_1.npy.gz", "wb") as fh:
        np.save(fh, raw[:-5])
    with pytest.raises(DataError, match="IMU_c_1.npy.gz: .*needs 12 per epoch"):
        load_mission(tmp_path, "c")
    with gzip.open(tmp_path / "imu" / "IMU_c_1.npy.gz", "wb") as fh:
        bad = raw.copy()
        bad[10, 4] = np.nan
        np.save(fh, bad)
    with pytest.raises(DataError, match="non-finite value in row 10"):
        load_mission(tmp_path, "c")


def test_published_split_and_one_recording_per_dot():
    """By default the test missions are what the published configuration does not train on (b, c,
    i); ``@`` names others; ``morpinet-dots:`` gives each DOT its own recording."""
    from wmigraph.datasets import recording_loaders

    names = [n for n, _ in recording_loaders(f"morpinet:{ROOT}")]
    assert "morpinet_n" in names
    assert load_mission(ROOT, "n").split == "train" and load_mission(ROOT, "i").split == "test"
    dots = dict(recording_loaders(f"morpinet-dots:{ROOT}@n"))
    assert {f"morpinet_i_dot{k}" for k in range(1, 6)} <= set(dots) and "morpinet_n_dot5" not in dots  # n has 4 DOTs
    rec = dots["morpinet_n_dot3"]()
    assert list(rec.imus) == ["chassis_3"] and rec.split == "test" and rec.meta["dot"] == 3
    assert dots["morpinet_i_dot3"]().split == "train"
