"""ROS bags in and out: bags written here with the rosbags writer from the sample recording (ROS 1,
ROS 2 SQLite, ROS 2 MCAP) read back through a rig file as the same recording and the same
graph_batch trajectory as the CSV folder; a smoothed trajectory's bag reads back as its TUM file."""

import shutil

import numpy as np
import pytest
import yaml
from conftest import SAMPLE, run_cli

from wmigraph.bags import (
    ODOMETRY,
    ODOMETRY_TOPIC,
    PATH_TOPIC,
    read_topics,
    stamp_s,
    yaw_of_quaternion,
)
from wmigraph.datasets import load_recordings
from wmigraph.datasets.rosbag import rig_of_recording, write_recording_bag
from wmigraph.errors import DataError
from wmigraph.graph.methods import graph_batch
from wmigraph.protocol import Protocol
from wmigraph.recording_io import read_recording

ORIGIN = (47.3769, 8.5417, 408.0)  # the ENU origin of the fixes written here [deg, deg, m]


def write_bag(rec, path, fmt):
    """The recording's IMUs, its ground truth and fixes at every fifth epoch (about ORIGIN)."""
    write_recording_bag(rec, path, fmt, gnss_origin_llh=ORIGIN)


def write_rig(rec, path, **extra):
    path.write_text(yaml.safe_dump(rig_of_recording(rec, ORIGIN, **extra)))
    return path


@pytest.fixture(scope="module")
def csv_rec(tmp_path_factory):
    """The sample recording as the CSV folder gives it, without the simulator's truth.csv (a bag
    carries the ground truth topic only)."""
    folder = tmp_path_factory.mktemp("csv") / "sample"
    shutil.copytree(SAMPLE, folder)
    (folder / "truth.csv").unlink()
    return read_recording(folder)


@pytest.fixture(scope="module", params=["ros1", "ros2", "mcap"])
def bag(request, csv_rec, tmp_path_factory):
    root = tmp_path_factory.mktemp(f"bag_{request.param}")
    path = root / ("sample.bag" if request.param == "ros1" else "sample")
    write_bag(csv_rec, path, request.param)
    return path, write_rig(csv_rec, root / "rig.yaml")


def test_a_bag_reads_back_as_the_same_recording(bag, csv_rec):
    path, rig = bag
    (rec,) = load_recordings(f"rosbag:{path}?rig={rig}")
    assert rec.name == csv_rec.name and rec.split == csv_rec.split and rec.geometry == csv_rec.geometry
    assert set(rec.imus) == set(csv_rec.imus)
    for name, s in csv_rec.imus.items():
        b = rec.imus[name]
        assert b.mounting == s.mounting and b.rate_hz == s.rate_hz
        np.testing.assert_allclose(b.t_s, s.t_s, rtol=0, atol=1e-9)
        np.testing.assert_allclose(b.acc_mps2, s.acc_mps2, rtol=0, atol=1e-9)
        np.testing.assert_allclose(b.gyr_radps, s.gyr_radps, rtol=0, atol=1e-9)
    g, c = rec.ground_truth, csv_rec.ground_truth
    np.testing.assert_allclose(g.t_s, c.t_s, rtol=0, atol=1e-9)
    np.testing.assert_allclose(g.pos_n_m, c.pos_n_m, rtol=0, atol=1e-9)
    np.testing.assert_allclose(g.yaw_rad, c.yaw_rad, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec.gnss.t_s, c.t_s[::5], rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec.gnss.pos_n_m, c.pos_n_m[::5], rtol=0, atol=1e-6)  # through geodetic and back
    np.testing.assert_allclose(rec.gnss.sigma_h_m, 0.02)
    assert rec.meta["source"]["format"] == {".bag": "ros1"}.get(path.suffix, rec.meta["source"]["format"])
    # The vehicle's graph settings travel through the rig file (the sample's: its GNSS graphs').
    assert rec.meta["gnss_graph_config"] == csv_rec.meta["gnss_graph_config"] != {}


def test_graph_batch_on_the_bag_is_graph_batch_on_the_csv(bag, csv_rec, tiny_models):
    from wmigraph.pipeline import load_models

    path, rig = bag
    (rec,) = load_recordings(f"rosbag:{path}?rig={rig}")
    models = load_models(tiny_models, {"wminet_hi"})
    a = graph_batch(csv_rec, Protocol.from_recording(csv_rec), models)
    b = graph_batch(rec, Protocol.from_recording(rec), models)
    np.testing.assert_allclose(b.xy_n_m, a.xy_n_m, rtol=0, atol=1e-9)


def test_fixes_without_covariance_load_as_unknown_sigmas(csv_rec, tmp_path):
    """A NavSatFix whose covariance is unknown, with no sigma in the rig: marked (NaN), not refused."""
    from wmigraph.pipeline import data_quality

    path = tmp_path / "nocov.mcap"
    write_recording_bag(csv_rec, path, "mcap", gnss_origin_llh=ORIGIN, gnss_sigma_h_m=float("nan"))
    (rec,) = load_recordings(f"rosbag:{path}?rig={write_rig(csv_rec, tmp_path / 'rig.yaml')}")
    assert len(rec.gnss) == len(csv_rec.ground_truth.t_s[::5])
    assert np.isnan(rec.gnss.sigma_h_m).all() and np.isnan(rec.gnss.sigma_v_m).all()
    assert data_quality([rec])[rec.name]["gnss_unknown_sigmas"] == len(rec.gnss)


def _cli(*args):
    return run_cli(*args)


def _refused(spec, *needles):
    """Loading ``spec`` is refused with one line holding every needle (the CLI prints that line
    and exits 2: tests/test_pipeline.py checks that path for every refusal)."""
    with pytest.raises(DataError) as info:
        load_recordings(spec)
    line = str(info.value)
    assert "\n" not in line
    for n in needles:
        assert n in line, line


def test_a_missing_or_mistyped_topic_is_one_line(csv_rec, tmp_path):
    bag = tmp_path / "b.bag"
    write_bag(csv_rec, bag, "ros1")
    missing = write_rig(csv_rec, tmp_path / "missing.yaml")
    rig = yaml.safe_load(missing.read_text())
    rig["imus"]["front_left"]["topic"] = "/nope/imu"
    missing.write_text(yaml.safe_dump(rig))
    proc = _cli("check", f"rosbag:{bag}", "--rig", str(missing))  # once through the CLI: one line, exit 2
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "/nope/imu" in proc.stderr and "topic not in the bag" in proc.stderr
    rig["imus"]["front_left"]["topic"] = "/gt/odom"  # an Odometry topic where an Imu is expected
    mistyped = tmp_path / "mistyped.yaml"
    mistyped.write_text(yaml.safe_dump(rig))
    _refused(f"rosbag:{bag}?rig={mistyped}", "/gt/odom", "nav_msgs/msg/Odometry", "Imu")
    rig["imus"]["front_left"]["topic"] = "/front_left/imu"
    rig["imus"]["front_left"]["mounting"]["rate_hz"] = 50  # the bag has 120 Hz
    rate = tmp_path / "rate.yaml"
    rate.write_text(yaml.safe_dump(rig))
    _refused(f"rosbag:{bag}?rig={rate}", "/front_left/imu", "declared 50 Hz", "rate.yaml")
    rig["imus"]["front_left"]["mounting"]["rate_hz"] = 120
    rig["gnss_graph_config"] = 0.09  # a number where the vehicle's GNSS-graph settings belong
    (tmp_path / "settings.yaml").write_text(yaml.safe_dump(rig))
    _refused(f"rosbag:{bag}?rig={tmp_path / 'settings.yaml'}", "settings.yaml", "gnss_graph_config", "mapping")
    del rig["gnss_graph_config"]
    rig["gnss"]["error_correlation_s"] = -1.0  # the receiver's error correlation time, negative
    (tmp_path / "tau.yaml").write_text(yaml.safe_dump(rig))
    _refused(f"rosbag:{bag}?rig={tmp_path / 'tau.yaml'}", "tau.yaml", "gnss.error_correlation_s", ">= 0")
    rig["gnss"]["error_correlation_s"] = 1.0  # stated: the fixes carry it
    (tmp_path / "tau.yaml").write_text(yaml.safe_dump(rig))
    (rec,) = load_recordings(f"rosbag:{bag}?rig={tmp_path / 'tau.yaml'}")
    assert rec.gnss.error_correlation_s == 1.0
    del rig["gnss"]["error_correlation_s"]
    del rig["geometry"]
    (tmp_path / "nogeo.yaml").write_text(yaml.safe_dump(rig))
    _refused(f"rosbag:{bag}?rig={tmp_path / 'nogeo.yaml'}", "nogeo.yaml", "geometry")
    _refused(f"rosbag:{tmp_path / 'none.bag'}?rig={rate}", "none.bag", "no such bag")


def test_convert_writes_the_recording_folder(csv_rec, tmp_path):
    bag = tmp_path / "b"
    write_bag(csv_rec, bag, "ros2")
    out = tmp_path / "rec"
    proc = _cli(
        "convert", "--data", f"rosbag:{bag}", "--rig", str(write_rig(csv_rec, tmp_path / "rig.yaml")), "--out", str(out)
    )
    assert proc.returncode == 0, proc.stderr
    rec = read_recording(out)
    np.testing.assert_allclose(rec.imus["chassis"].gyr_radps, csv_rec.imus["chassis"].gyr_radps, rtol=0, atol=1e-9)


def test_smooth_out_bag_reads_back_as_the_tum_trajectory_with_covariances(csv_rec, tiny_models, tmp_path):
    from evo.tools import file_interface

    bag = tmp_path / "in"
    write_bag(csv_rec, bag, "mcap")
    out, out_bag = tmp_path / "smoothed", tmp_path / "bags"
    proc = _cli(
        "smooth", "--data", f"rosbag:{bag}", "--rig", str(write_rig(csv_rec, tmp_path / "rig.yaml")),
        "--models", str(tiny_models), "--out", str(out), "--out-bag", str(out_bag), "--workers", "0",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    written = out_bag / csv_rec.name
    assert (written / "metadata.yaml").is_file()  # the input's format: ROS 2 with MCAP storage
    assert any(p.suffix == ".mcap" for p in written.iterdir())
    msgs = read_topics(written, {ODOMETRY_TOPIC: (ODOMETRY,), PATH_TOPIC: ("nav_msgs/msg/Path",)})
    tum = file_interface.read_tum_trajectory_file(out / csv_rec.name / "trajectory.tum")
    odom = msgs[ODOMETRY_TOPIC]
    np.testing.assert_allclose([stamp_s(m.header.stamp) for m in odom], tum.timestamps, rtol=0, atol=1e-9)
    xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for m in odom])
    np.testing.assert_allclose(xy, tum.positions_xyz[:, :2], rtol=0, atol=1e-9)
    yaw = np.array([yaw_of_quaternion(m.pose.pose.orientation) for m in odom])
    tum_yaw = np.array([2 * np.arctan2(q[3], q[0]) for q in tum.orientations_quat_wxyz])
    np.testing.assert_allclose(np.angle(np.exp(1j * (yaw - tum_yaw))), 0.0, atol=1e-9)
    import pandas as pd

    table = pd.read_csv(out / csv_rec.name / "trajectory.csv")
    cov = np.array([np.asarray(m.pose.covariance).reshape(6, 6)[:2, :2] for m in odom])
    np.testing.assert_allclose(cov[:, 0, 0], table.cov_xx_m2, rtol=0, atol=1e-6)  # the CSV keeps 6 decimals
    np.testing.assert_allclose(cov[:, 0, 1], table.cov_xy_m2, rtol=0, atol=1e-6)
    assert (cov[:, 0, 0] > 0).all() and (cov[:, 1, 1] > 0).all()
    (path,) = msgs[PATH_TOPIC]
    assert len(path.poses) == len(odom)
