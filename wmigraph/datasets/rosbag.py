"""ROS bags as recordings: a rig file maps a bag's topics to wmigraph's IMUs and says how they are
mounted; ``rosbag:BAG?rig=RIG.yaml`` (the CLI's ``--data rosbag:BAG --rig RIG.yaml``) loads it,
``wmigraph convert`` writes it in the recording format.

Rig file (YAML)::

    name: run_07                      # optional; default: the bag's name
    split: test                       # optional
    geometry: {wheel_radius_m: 0.0485, wheelbase_m: 0.17, track_m: 0.27}
    imus:                             # wmigraph IMU name -> topic (sensor_msgs/msg/Imu) and mounting
      front_left:
        topic: /wheel/front_left/imu
        mounting: {location: front_left, lever_arm_m: [0.085, 0.135, 0.0], spin_axis_sensor: [0, 0, 1],
                   radial_offset_m: 0.02, rpy_body_sensor_rad: [-1.5708, 0, 0], rate_hz: 120}
      chassis: {topic: /imu/data, mounting: {location: chassis, lever_arm_m: [0, 0, 0.05], rate_hz: 120}}
    ground_truth: {topic: /ground_truth/odom}   # optional: nav_msgs/msg/Odometry or geometry_msgs/msg/PoseStamped (ENU)
    gnss:                             # optional: sensor_msgs/msg/NavSatFix
      topic: /gnss/fix
      lever_arm_m: [0.0, 0.0, 0.3]    # antenna from the reference point, body frame
      origin_llh: [52.1, 5.2, 10.0]   # optional: the ENU origin [deg, deg, m]; default: the first fix
      sigma_h_m: 1.0                  # optional: used when a fix's covariance is unknown (else
      sigma_v_m: 2.0                  #   left unknown, and a graph estimates it from the track)
      error_correlation_s: 1.0        # optional: the receiver's error correlation time [s] (RTK ~1, 0: independent)
    graph_config: {gyro_noise_inflate: 100.0}   # optional: the vehicle's graph settings (GraphConfig
    gnss_graph_config: {slip_prior: 0.09}       #   fields), as in meta.json: every graph's / the GNSS graphs'

A mounting is exactly a ``meta.json`` IMU entry (README, "On-disk recording format"). Times are the
messages' header stamps, not the bag's arrival times; samples are sorted by stamp (their count in
``meta["source"]["reordered_samples"]``) and then read as any recording is: duplicated stamps,
non-finite values, holes and a rate far from the declared one are handled and reported the same
way, each problem one line naming the bag, the topic and the field.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import yaml

from wmigraph.bags import (
    IMU,
    NAV_SAT_FIX,
    ODOMETRY,
    POSE_STAMPED,
    bag_format,
    check_topics,
    open_bag,
    read_topics,
    stamp_s,
    yaw_of_quaternion,
)
from wmigraph.errors import DataError
from wmigraph.recording import GRAPH_SETTINGS, Recording, graph_settings
from wmigraph.recording_io import (
    GNSS_COLUMNS,
    GNSS_CORRELATION_FIELD,
    GNSS_LEVER_FIELD,
    GT_COLUMNS,
    IMU_COLUMNS,
    _write_csv,
    read_recording,
)


def read_rig(path: str | Path) -> dict:
    """The rig file, checked for what the conversion needs (mountings are checked on reading)."""
    p = Path(path)
    if not p.is_file():
        raise DataError(p, None, "no such rig file")
    try:
        rig = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise DataError(p, None, f"not valid YAML ({' '.join(str(exc).split())[:150]})") from None
    if not isinstance(rig, dict):
        raise DataError(p, None, "must be a mapping")
    for key in ("geometry", "imus"):
        if not isinstance(rig.get(key), dict) or not rig[key]:
            raise DataError(p, key, "missing (a mapping)")
    for name, entry in rig["imus"].items():
        if not isinstance(entry, dict) or not isinstance(entry.get("topic"), str):
            raise DataError(p, f"imus.{name}.topic", "missing (the topic of its sensor_msgs/msg/Imu messages)")
        if not isinstance(entry.get("mounting"), dict):
            raise DataError(p, f"imus.{name}.mounting", "missing (a meta.json IMU entry)")
    for key in ("ground_truth", "gnss"):
        if key in rig and not (isinstance(rig[key], dict) and isinstance(rig[key].get("topic"), str)):
            raise DataError(p, f"{key}.topic", "missing")
    if "gnss" in rig and not isinstance(rig["gnss"].get("lever_arm_m"), list):
        raise DataError(p, "gnss.lever_arm_m", "missing (the antenna's body-frame lever arm [m])")
    for key in GRAPH_SETTINGS:
        if key in rig and not isinstance(rig[key], dict):
            raise DataError(p, key, "must be a mapping of GraphConfig fields")
    return rig


def _save(path: Path, columns, data: np.ndarray) -> None:
    # Ten significant digits: a bag's float64 samples and nanosecond stamps survive the CSV.
    _write_csv(path, tuple(columns), data, ["%.10g"] * len(columns))


def convert_bag(bag: str | Path, rig_path: str | Path, folder: Path) -> dict:
    """Write the bag's recording into the existing empty ``folder`` (the recording format); return
    the rig it read."""
    bag, rig_path = Path(bag), Path(rig_path)
    rig = read_rig(rig_path)
    wanted = [(e["topic"], (IMU,)) for e in rig["imus"].values()]
    if "ground_truth" in rig:
        wanted.append((rig["ground_truth"]["topic"], (ODOMETRY, POSE_STAMPED)))
    if "gnss" in rig:
        wanted.append((rig["gnss"]["topic"], (NAV_SAT_FIX,)))
    msgs = read_topics(bag, wanted)
    reordered = {}
    for name, entry in rig["imus"].items():
        topic = entry["topic"]
        rows = np.array(
            [
                (
                    stamp_s(m.header.stamp),
                    m.linear_acceleration.x,
                    m.linear_acceleration.y,
                    m.linear_acceleration.z,
                    m.angular_velocity.x,
                    m.angular_velocity.y,
                    m.angular_velocity.z,
                )
                for m in msgs[topic]
            ],
            float,
        ).reshape(-1, 7)
        if len(rows) < 2:
            raise DataError(bag, topic, f"{len(rows)} messages: nothing to read for IMU {name}")
        order = np.argsort(rows[:, 0], kind="stable")
        if (order != np.arange(len(order))).any():
            reordered[name] = int(np.sum(order != np.arange(len(order))))
        _save(folder / f"imu_{name}.csv", IMU_COLUMNS, rows[order])
    meta = {
        "name": rig.get("name") or bag.name.removesuffix(".bag"),
        "geometry": rig["geometry"],
        "imus": {name: entry["mounting"] for name, entry in rig["imus"].items()},
        "source": {"rosbag": str(bag), "format": bag_format(bag), "rig": str(rig_path), "reordered_samples": reordered},
    }
    if rig.get("split") is not None:
        meta["split"] = rig["split"]
    meta.update(graph_settings(rig))
    if "ground_truth" in rig:
        gt = msgs[rig["ground_truth"]["topic"]]
        poses = [(stamp_s(m.header.stamp), m.pose.pose if hasattr(m.pose, "pose") else m.pose) for m in gt]
        rows = np.array(
            [(t, p.position.x, p.position.y, p.position.z, yaw_of_quaternion(p.orientation)) for t, p in poses], float
        ).reshape(-1, 5)
        _save(folder / "gt.csv", GT_COLUMNS, rows[np.argsort(rows[:, 0], kind="stable")])
    if "gnss" in rig:
        g = rig["gnss"]
        fixes = [m for m in msgs[g["topic"]] if m.status.status >= 0]  # -1: no fix
        if fixes:
            import pymap3d

            lat0, lon0, h0 = g.get("origin_llh") or (fixes[0].latitude, fixes[0].longitude, fixes[0].altitude)
            rows = []
            for m in fixes:
                e, n, u = pymap3d.geodetic2enu(m.latitude, m.longitude, m.altitude, lat0, lon0, h0)
                c = np.asarray(m.position_covariance, float)
                if m.position_covariance_type > 0 and np.isfinite(c).all():
                    sh, sv = float(np.sqrt(max(c[0], c[4]))), float(np.sqrt(c[8]))
                elif "sigma_h_m" in g and "sigma_v_m" in g:
                    sh, sv = float(g["sigma_h_m"]), float(g["sigma_v_m"])
                else:  # unknown: marked (gnss.csv's empty sigma), not refused
                    sh = sv = float("nan")
                rows.append((stamp_s(m.header.stamp), e, n, u, sh, sv))
            rows = np.array(rows, float)
            _save(folder / "gnss.csv", GNSS_COLUMNS, rows[np.argsort(rows[:, 0], kind="stable")])
            meta[GNSS_LEVER_FIELD] = [float(v) for v in g["lever_arm_m"]]
            if "error_correlation_s" in g:  # checked where the folder is read, as meta.json's
                meta[GNSS_CORRELATION_FIELD] = g["error_correlation_s"]
    (folder / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    return rig


def _relabel(exc: DataError, folder: Path, bag: Path, rig_path: Path, rig: dict) -> DataError:
    """A reading error on the converted files, told in terms of the bag and the rig."""
    name = Path(exc.path).name
    problem = exc.problem.replace("meta.json", rig_path.name)
    for imu, entry in rig["imus"].items():
        if name == f"imu_{imu}.csv":
            return DataError(f"{bag}: {entry['topic']} ({imu})", exc.field, problem)
    if name == "gt.csv" and "ground_truth" in rig:
        return DataError(f"{bag}: {rig['ground_truth']['topic']}", exc.field, problem)
    if name == "gnss.csv" and "gnss" in rig:
        return DataError(f"{bag}: {rig['gnss']['topic']}", exc.field, problem)
    if name == "meta.json" or Path(exc.path) == folder:
        field = "gnss.error_correlation_s" if exc.field == GNSS_CORRELATION_FIELD else exc.field
        return DataError(rig_path, field, problem)
    return exc


def _convert_and_read(bag: Path, rig_path: Path, folder: Path) -> Recording:
    """Convert into ``folder`` and read it back, errors told in terms of the bag and the rig."""
    rig = convert_bag(bag, rig_path, folder)
    try:
        return read_recording(folder)
    except DataError as exc:
        raise _relabel(exc, folder, bag, rig_path, rig) from None


def load_bag(bag: str | Path, rig_path: str | Path) -> Recording:
    """The bag as a recording, validated as a recording folder is."""
    with tempfile.TemporaryDirectory(prefix="wmigraph-bag-") as tmp:
        return _convert_and_read(Path(bag), Path(rig_path), Path(tmp))


def convert_to_folder(spec: str, out: str | Path, overwrite: bool = False) -> Recording:
    """``wmigraph convert``: the bag of ``BAG?rig=RIG`` written as the recording folder ``out``
    (atomically, and only once it reads back as a valid recording)."""
    from wmigraph.atomic import atomic_dir

    bag, rig_path = parse_spec(spec)
    with atomic_dir(out, overwrite=overwrite) as tmp:
        return _convert_and_read(bag, rig_path, tmp)


def parse_spec(path_part: str) -> tuple[Path, Path]:
    """``BAG?rig=RIG`` -> (bag, rig); without ``?rig=``, ``rig.yaml`` beside the bag."""
    bag, _, query = path_part.partition("?")
    rig = query[len("rig=") :] if query.startswith("rig=") else None
    bag = Path(bag)
    if rig is None:
        rig = bag.parent / "rig.yaml"
        if not rig.is_file():
            raise DataError(bag, None, "a bag needs its rig file: pass --rig RIG.yaml (or put rig.yaml beside the bag)")
    return bag, Path(rig)


def rig_recording_of(rig_path: str | Path) -> Recording:
    """The rig file as a recording without samples (names, mountings, rates, geometry): what a
    :class:`~wmigraph.graph.streaming.StreamingSmoother` is told before the bag's first message."""
    from wmigraph.recording_io import rig_recording

    rig_path = Path(rig_path)
    rig = read_rig(rig_path)
    meta = {"name": rig.get("name") or rig_path.stem, "geometry": rig["geometry"]}
    meta["imus"] = {name: entry["mounting"] for name, entry in rig["imus"].items()}
    meta.update(graph_settings(rig))
    return rig_recording(meta, rig_path)


def imu_samples(bag: str | Path, rig_path: str | Path):
    """The bag's IMU samples one at a time, in the order the bag holds them (as a robot received
    them): (IMU name, header stamp [s], specific force (3,) [m/s^2], rate (3,) [rad/s]). Read
    lazily: a long bag is never held in memory."""
    bag, rig = Path(bag), read_rig(rig_path)
    by_topic = {entry["topic"]: name for name, entry in rig["imus"].items()}
    reader = open_bag(bag)
    try:
        check_topics(reader, bag, [(t, (IMU,)) for t in by_topic])
        conns = [c for c in reader.connections if c.topic in by_topic]
        for conn, _, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            a, w = m.linear_acceleration, m.angular_velocity
            yield by_topic[conn.topic], stamp_s(m.header.stamp), np.array([a.x, a.y, a.z]), np.array([w.x, w.y, w.z])
    finally:
        reader.close()


def first_pose(bag: str | Path, rig_path: str | Path) -> tuple[np.ndarray, float] | None:
    """The ground-truth topic's first pose ((x, y) [m, ENU], yaw [rad]) where the rig names one:
    a replay's start."""
    rig = read_rig(rig_path)
    if "ground_truth" not in rig:
        return None
    bag, topic = Path(bag), rig["ground_truth"]["topic"]
    reader = open_bag(bag)
    try:
        check_topics(reader, bag, [(topic, (ODOMETRY, POSE_STAMPED))])
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, _, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            p = m.pose.pose if hasattr(m.pose, "pose") else m.pose
            return np.array([p.position.x, p.position.y]), yaw_of_quaternion(p.orientation)
    finally:
        reader.close()
    return None


#: Topics :func:`write_recording_bag` writes (and :func:`rig_of_recording` names).
IMU_TOPIC = "/{name}/imu"
GT_TOPIC = "/gt/odom"
GNSS_TOPIC = "/gnss/fix"


def write_recording_bag(
    rec: Recording, path: str | Path, fmt: str, gnss_origin_llh=None, gnss_every: int = 5, gnss_sigma_h_m: float = 0.02
):
    """A recording as a bag, in the order a recorder writes them (by stamp): each IMU's samples as
    ``sensor_msgs/msg/Imu`` on ``/<name>/imu`` (header stamp = sample time), the ground truth as
    ``nav_msgs/msg/Odometry`` on ``/gt/odom``, and with ``gnss_origin_llh`` [deg, deg, m] a
    ``NavSatFix`` at every ``gnss_every``-th ground-truth epoch (ENU -> geodetic about it), its
    covariance ``gnss_sigma_h_m`` (vertical twice that; NaN: unknown)."""
    import pymap3d

    from wmigraph.bags import BagWriter, imu_msg, navsatfix_msg, odometry_msg

    with BagWriter(path, fmt) as w:
        imus = {name: w.add(IMU_TOPIC.format(name=name), IMU) for name in rec.imus}
        events = [(t, 0, name, k) for name, s in rec.imus.items() for k, t in enumerate(s.t_s)]
        gt = rec.ground_truth
        if gt is not None:
            gt_conn = w.add(GT_TOPIC, ODOMETRY)
            fix_conn = w.add(GNSS_TOPIC, NAV_SAT_FIX) if gnss_origin_llh is not None else None
            events += [(t, 1, "gt", k) for k, t in enumerate(gt.t_s)]
        for t, _, what, k in sorted(events):
            if what == "gt":
                w.write(gt_conn, t, odometry_msg(w.ts, t, gt.pos_n_m[k], gt.yaw_rad[k]))
                if fix_conn is not None and k % gnss_every == 0:
                    lat, lon, alt = pymap3d.enu2geodetic(*gt.pos_n_m[k], *gnss_origin_llh)
                    w.write(fix_conn, t, navsatfix_msg(w.ts, t, lat, lon, alt, gnss_sigma_h_m, 2 * gnss_sigma_h_m))
            else:
                s = rec.imus[what]
                w.write(imus[what], t, imu_msg(w.ts, t, s.acc_mps2[k], s.gyr_radps[k], what))


def rig_of_recording(rec: Recording, gnss_origin_llh=None, **extra) -> dict:
    """The rig file (a dict) of a bag :func:`write_recording_bag` wrote from ``rec``."""
    rig = {
        "name": rec.name,
        "split": rec.split,
        "geometry": rec.geometry.to_dict(),
        "imus": {
            name: {"topic": IMU_TOPIC.format(name=name), "mounting": {**s.mounting.to_dict(), "rate_hz": s.rate_hz}}
            for name, s in rec.imus.items()
        },
    }
    rig.update(graph_settings(rec.meta))
    if rec.ground_truth is not None:
        rig["ground_truth"] = {"topic": GT_TOPIC}
    if gnss_origin_llh is not None:
        rig["gnss"] = {"topic": GNSS_TOPIC, "lever_arm_m": [0.0, 0.0, 0.0], "origin_llh": list(gnss_origin_llh)}
    return {**rig, **extra}
