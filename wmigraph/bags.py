"""ROS bags through ``rosbags`` (pure Python): ROS 1 ``.bag`` files, ROS 2 bag folders with SQLite
(``.db3``) or MCAP (``.mcap``) storage. Typed messages in and out; times are header stamps [s].

Frames: positions in bags are taken to be the local ENU navigation frame (``wmigraph.frames``);
geodetic fixes (``NavSatFix``) are converted at the adapter (``wmigraph.datasets.rosbag``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from wmigraph.errors import DataError

#: Bag formats: ROS 1 (.bag file), ROS 2 with SQLite storage (.db3), ROS 2 with MCAP storage.
FORMATS = ("ros1", "ros2", "mcap")
IMU = "sensor_msgs/msg/Imu"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
PATH = "nav_msgs/msg/Path"
NAV_SAT_FIX = "sensor_msgs/msg/NavSatFix"


def bag_format(path: str | Path) -> str:
    """``ros1`` for a ``.bag`` file, ``ros2`` / ``mcap`` for a ROS 2 bag folder (by its storage)."""
    p = Path(path)
    if not p.exists():
        raise DataError(p, None, "no such bag")
    if p.is_file() and p.suffix == ".bag":
        return "ros1"
    if p.is_dir() and (p / "metadata.yaml").is_file():
        try:
            meta = yaml.safe_load((p / "metadata.yaml").read_text())
            storage = meta["rosbag2_bagfile_information"]["storage_identifier"]
        except (OSError, KeyError, TypeError, yaml.YAMLError):
            raise DataError(
                p / "metadata.yaml", "storage_identifier", "not a readable ROS 2 bag metadata file"
            ) from None
        return "mcap" if storage == "mcap" else "ros2"
    raise DataError(p, None, "not a ROS bag (a ROS 1 .bag file, or a ROS 2 bag folder with metadata.yaml)")


def typestore(fmt: str):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if fmt == "ros1" else Stores.ROS2_HUMBLE)


def _time(ts, t_s: float):
    ns = int(round(t_s * 1e9))
    return ts.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def stamp_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _header(ts, t_s: float, frame: str):
    header = ts.types["std_msgs/msg/Header"]
    kw = {"stamp": _time(ts, t_s), "frame_id": frame}
    if "seq" in header.__dataclass_fields__:  # ROS 1
        kw["seq"] = 0
    return header(**kw)


def quaternion_of_yaw(ts, yaw_rad: float):
    return ts.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw_rad / 2), w=math.cos(yaw_rad / 2))


def yaw_of_quaternion(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def imu_msg(ts, t_s: float, acc_mps2, gyr_radps, frame: str):
    v = ts.types["geometry_msgs/msg/Vector3"]
    unknown = np.zeros(9)
    unknown[0] = -1.0  # REP 145: no orientation estimate
    return ts.types[IMU](
        header=_header(ts, t_s, frame),
        orientation=ts.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=unknown,
        angular_velocity=v(x=float(gyr_radps[0]), y=float(gyr_radps[1]), z=float(gyr_radps[2])),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=v(x=float(acc_mps2[0]), y=float(acc_mps2[1]), z=float(acc_mps2[2])),
        linear_acceleration_covariance=np.zeros(9),
    )


def _pose(ts, xyz, yaw_rad: float):
    p = ts.types["geometry_msgs/msg/Point"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))
    return ts.types["geometry_msgs/msg/Pose"](position=p, orientation=quaternion_of_yaw(ts, float(yaw_rad)))


def odometry_msg(ts, t_s: float, xyz, yaw_rad: float, cov_xy_m2=None, frame: str = "map", child: str = "base_link"):
    """Pose in ENU with its 6x6 covariance (x, y, z, roll, pitch, yaw): the horizontal block from
    ``cov_xy_m2`` where known, zero (unknown) elsewhere; no twist."""
    cov = np.zeros(36)
    if cov_xy_m2 is not None and np.isfinite(cov_xy_m2).all():
        cov[[0, 1, 6, 7]] = np.asarray(cov_xy_m2, float).ravel()
    pose_cov = ts.types["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(ts, xyz, yaw_rad), covariance=cov)
    v = ts.types["geometry_msgs/msg/Vector3"]
    twist = ts.types["geometry_msgs/msg/Twist"](linear=v(x=0.0, y=0.0, z=0.0), angular=v(x=0.0, y=0.0, z=0.0))
    twist_cov = ts.types["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36))
    return ts.types[ODOMETRY](header=_header(ts, t_s, frame), child_frame_id=child, pose=pose_cov, twist=twist_cov)


def path_msg(ts, t_s, xyz, yaw_rad, frame: str = "map"):
    poses = [
        ts.types[POSE_STAMPED](header=_header(ts, float(t), frame), pose=_pose(ts, p, float(y)))
        for t, p, y in zip(t_s, xyz, yaw_rad)
    ]
    return ts.types[PATH](header=_header(ts, float(t_s[-1]), frame), poses=poses)


def navsatfix_msg(ts, t_s: float, lat_deg: float, lon_deg: float, alt_m: float, sigma_h_m: float, sigma_v_m: float):
    status = ts.types["sensor_msgs/msg/NavSatStatus"](status=0, service=1)
    known = bool(np.isfinite(sigma_h_m) and np.isfinite(sigma_v_m))  # else: a receiver that gives none
    cov = np.diag([sigma_h_m**2, sigma_h_m**2, sigma_v_m**2]).ravel() if known else np.zeros(9)
    return ts.types[NAV_SAT_FIX](
        header=_header(ts, t_s, "gnss"),
        status=status,
        latitude=float(lat_deg),
        longitude=float(lon_deg),
        altitude=float(alt_m),
        position_covariance=cov,
        position_covariance_type=2 if known else 0,  # diagonal known / unknown
    )


class BagWriter:
    """``with BagWriter(path, fmt) as w: c = w.add(topic, msgtype); w.write(c, t_s, msg)``; the bag
    record's time is the message's header stamp."""

    def __init__(self, path: str | Path, fmt: str):
        if fmt not in FORMATS:
            raise ValueError(f"bag format {fmt!r}: one of {', '.join(FORMATS)}")
        self.path, self.fmt, self.ts = Path(path), fmt, typestore(fmt)

    def __enter__(self):
        if self.fmt == "ros1":
            from rosbags.rosbag1 import Writer

            self._w = Writer(self.path)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if self.fmt == "mcap" else StoragePlugin.SQLITE3
            self._w = Writer(self.path, version=9, storage_plugin=plugin)
        self._w.open()
        return self

    def __exit__(self, *exc):
        self._w.close()

    def add(self, topic: str, msgtype: str):
        return self._w.add_connection(topic, msgtype, typestore=self.ts), msgtype

    def write(self, conn, t_s: float, msg) -> None:
        connection, msgtype = conn
        data = self.ts.serialize_ros1(msg, msgtype) if self.fmt == "ros1" else self.ts.serialize_cdr(msg, msgtype)
        self._w.write(connection, int(round(t_s * 1e9)), data)


def check_topics(reader, path: Path, pairs) -> None:
    """Every (topic, allowed types) of ``pairs`` in the open bag ``reader`` with one of its types,
    else a one-line :class:`DataError` naming the bag and the topic."""
    types = {c.topic: c.msgtype for c in reader.connections}
    for topic, allowed in pairs:
        if topic not in types:
            raise DataError(path, topic, f"topic not in the bag (it has {', '.join(sorted(types)) or 'no topics'})")
        if types[topic] not in allowed:
            raise DataError(path, topic, f"is {types[topic]}, expected {' or '.join(allowed)}")


def open_bag(path: str | Path):
    """An open rosbags ``AnyReader`` of the bag (close it, or use it in a ``with``); a bag that
    cannot be opened is a one-line :class:`DataError`."""
    from rosbags.highlevel import AnyReader

    p = Path(path)
    try:
        reader = AnyReader([p], default_typestore=typestore(bag_format(p)))
        reader.open()
    except Exception as exc:  # noqa: BLE001 -- rosbags raises its own error types per format
        raise DataError(p, None, f"cannot open the bag ({' '.join(str(exc).split())[:200]})") from None
    return reader


def read_topics(path: str | Path, wanted) -> dict[str, list]:
    """Each wanted topic's messages in bag order: ``{topic: [msg, ...]}``. ``wanted``: topic -> the
    message types it may have (a dict), or (topic, types) pairs when one topic serves several
    uses (each checked). A missing topic or a type not allowed is a one-line :class:`DataError`
    naming the bag and the topic."""
    pairs = list(wanted.items()) if isinstance(wanted, dict) else list(wanted)
    p = Path(path)
    reader = open_bag(p)
    try:
        check_topics(reader, p, pairs)
        out: dict[str, list] = {t: [] for t, _ in pairs}
        conns = [c for c in reader.connections if c.topic in out]
        for conn, _, raw in reader.messages(connections=conns):
            out[conn.topic].append(reader.deserialize(raw, conn.msgtype))
        return out
    finally:
        reader.close()


#: Topics of a smoothed trajectory's bag (``wmigraph smooth --out-bag``).
ODOMETRY_TOPIC = "/wmigraph/odometry"
PATH_TOPIC = "/wmigraph/path"


def write_trajectory_bag(path: str | Path, fmt: str, t_s, xy_n_m, yaw_rad, cov_xy_m2=None) -> None:
    """A trajectory as a bag: one ``nav_msgs/msg/Odometry`` per epoch on :data:`ODOMETRY_TOPIC`
    (pose in ENU, z = 0, the horizontal covariance where known) and one ``nav_msgs/msg/Path`` of
    every pose on :data:`PATH_TOPIC` at the last epoch (RViz, Foxglove and ``evo_traj bag`` read
    both)."""
    xyz = np.column_stack([np.asarray(xy_n_m, float), np.zeros(len(t_s))])
    with BagWriter(path, fmt) as w:
        odom, path_conn = w.add(ODOMETRY_TOPIC, ODOMETRY), w.add(PATH_TOPIC, PATH)
        for k, t in enumerate(t_s):
            cov = None if cov_xy_m2 is None else cov_xy_m2[k]
            w.write(odom, float(t), odometry_msg(w.ts, float(t), xyz[k], float(yaw_rad[k]), cov))
        w.write(path_conn, float(t_s[-1]), path_msg(w.ts, t_s, xyz, yaw_rad))
