"""The recording model: what every dataset adapter produces and every later stage consumes.

Frames and units follow :mod:`wmigraph.frames` (navigation frame ENU z-up, body frame FLU).
All arrays are float64 numpy arrays; times are seconds on the recording's common clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any

import numpy as np

from wmigraph.errors import DataError
from wmigraph.frames import R_B_W, rotation_between

WHEEL_NAMES = ("front_left", "front_right", "rear_left", "rear_right")
CHASSIS_NAME = "chassis"
LOCATIONS = WHEEL_NAMES + (CHASSIS_NAME,)
#: A vehicle's graph settings, as its preset, meta.json or a bag's rig file carry them (free
#: metadata, fields of GraphConfig): for every graph, and for the GNSS graphs only.
GRAPH_SETTINGS = ("graph_config", "gnss_graph_config")


def graph_settings(mapping: dict) -> dict:
    """The :data:`GRAPH_SETTINGS` sections a preset, rig file or ``meta.json`` mapping gives, copied
    (empty ones left out)."""
    return {k: dict(mapping[k]) for k in GRAPH_SETTINGS if mapping.get(k)}


@dataclass(frozen=True)
class VehicleGeometry:
    """Nominal vehicle geometry [m]. The body-frame hub lever arms follow from it."""

    wheel_radius_m: float
    wheelbase_m: float
    track_m: float

    def hub_lever_arm_m(self, wheel: str) -> np.ndarray:
        """Hub position in the body frame (FLU) relative to the reference point at the vehicle centre."""
        if wheel not in WHEEL_NAMES:
            raise ValueError(f"unknown wheel {wheel!r}; expected one of {WHEEL_NAMES}")
        x = 0.5 * self.wheelbase_m if wheel.startswith("front") else -0.5 * self.wheelbase_m
        y = 0.5 * self.track_m if wheel.endswith("left") else -0.5 * self.track_m
        return np.array([x, y, 0.0])

    def to_dict(self) -> dict:
        return {"wheel_radius_m": self.wheel_radius_m, "wheelbase_m": self.wheelbase_m, "track_m": self.track_m}


@lru_cache(maxsize=64)
def _spin_axis_rotation(spin_axis_sensor: tuple) -> np.ndarray:
    # A mounting's constant, asked for at every graph epoch: computed once per spin axis.
    return rotation_between(np.asarray(spin_axis_sensor, float), [0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Mounting:
    """Where an IMU sits and how it is oriented.

    location: one of ``front_left, front_right, rear_left, rear_right`` (wheel IMUs) or ``chassis``.
    lever_arm_m: body-frame (FLU) position of the IMU's mount point from the vehicle reference
        point; for a wheel IMU this is the hub centre.
    spin_axis_sensor: unit vector in the sensor frame of the wheel's spin axis, pointing out of the
        vehicle (wheel IMUs only; ``None`` for chassis IMUs).
    radial_offset_m: distance of the sensor from the spin axis [m] (wheel IMUs; 0 for chassis).
    rpy_body_sensor_rad: nominal roll, pitch, yaw [rad] of the sensor in the body frame
        (``R_b_s = Rz(yaw) Ry(pitch) Rx(roll)``); for a wheel IMU at spin angle zero.
    radial_axis_sensor: sensor-frame direction from the hub to the sensor, when known (a fitted
        offset); ``None``: the first of x, y orthogonal to the spin axis.
    """

    location: str
    lever_arm_m: tuple[float, float, float]
    spin_axis_sensor: tuple[float, float, float] | None = None
    radial_offset_m: float = 0.0
    rpy_body_sensor_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radial_axis_sensor: tuple[float, float, float] | None = None

    @property
    def is_wheel(self) -> bool:
        return self.location in WHEEL_NAMES

    @property
    def side(self) -> int:
        """+1 for a left wheel, -1 for a right wheel (0 for the chassis)."""
        if not self.is_wheel:
            return 0
        return 1 if self.location.endswith("left") else -1

    def R_w_s(self) -> np.ndarray:
        """Nominal sensor-to-wheel rotation: the spin axis onto the wheel frame's z."""
        return _spin_axis_rotation(tuple(self.spin_axis_sensor)).copy()

    def R_b_w(self) -> np.ndarray:
        return R_B_W[self.side]

    def radial_direction_s(self) -> np.ndarray:
        """Sensor-frame unit direction from the hub to the sensor: ``radial_axis_sensor`` when given,
        else the first of x, y orthogonal to the spin axis."""
        spin = np.asarray(self.spin_axis_sensor, float)
        if self.radial_axis_sensor is not None:
            r = np.asarray(self.radial_axis_sensor, float)
            r = r - spin * float(spin @ r)
            return r / np.linalg.norm(r)
        for axis in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
            ortho = axis - spin * float(spin @ axis)
            if np.linalg.norm(ortho) > 0.5:
                return ortho / np.linalg.norm(ortho)
        raise ValueError("degenerate spin axis")

    def to_dict(self) -> dict:
        d = {
            "location": self.location,
            "lever_arm_m": [float(v) for v in self.lever_arm_m],
            "spin_axis_sensor": None if self.spin_axis_sensor is None else [float(v) for v in self.spin_axis_sensor],
            "radial_offset_m": float(self.radial_offset_m),
            "rpy_body_sensor_rad": [float(v) for v in self.rpy_body_sensor_rad],
        }
        if self.radial_axis_sensor is not None:
            d["radial_axis_sensor"] = [float(v) for v in self.radial_axis_sensor]
        return d


@dataclass
class ImuStream:
    """One IMU's samples.

    t_s: (N,) sample times [s], strictly increasing.
    acc_mps2: (N, 3) specific force in the sensor frame [m/s^2], gravity included (+g up at rest).
    gyr_radps: (N, 3) angular rate in the sensor frame [rad/s].
    """

    name: str
    t_s: np.ndarray
    acc_mps2: np.ndarray
    gyr_radps: np.ndarray
    mounting: Mounting
    rate_hz: float

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


@dataclass
class GroundTruth:
    """Reference trajectory.

    t_s: (M,) epoch times [s]. pos_n_m: (M, 3) reference-point position in the navigation frame [m].
    yaw_rad: (M,) body heading, counter-clockwise from east [rad].
    hub_xy_n_m: per wheel name, (M, 2) hub position in the navigation frame [m], when known.
    exact_xy_n_m / exact_yaw_rad: (M, 2) / (M,) the noise-free reference-point track at the same
    epochs, which only a simulator knows (``truth.csv``); evaluation scores against it when present.
    """

    t_s: np.ndarray
    pos_n_m: np.ndarray
    yaw_rad: np.ndarray
    hub_xy_n_m: dict[str, np.ndarray] = field(default_factory=dict)
    exact_xy_n_m: np.ndarray | None = None
    exact_yaw_rad: np.ndarray | None = None

    @property
    def score_xy_n_m(self) -> np.ndarray:
        """What metrics compare against: the exact track when known, else the measured one."""
        return self.exact_xy_n_m if self.exact_xy_n_m is not None else self.pos_n_m[:, :2]

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


@dataclass
class GnssFixes:
    """A GNSS receiver's position fixes of its antenna (``gnss.csv``).

    t_s: (N,) fix times [s], strictly increasing, on the recording's clock. pos_n_m: (N, 3) antenna
    position in the navigation frame [m]. sigma_h_m / sigma_v_m: (N,) the receiver's horizontal
    (per axis) and vertical standard deviation [m], NaN where the receiver gives none (a graph
    then estimates it from the track: :mod:`wmigraph.gnss_noise`). lever_arm_b_m: (3,) the antenna in the body
    frame (FLU) from the vehicle reference point [m]. error_correlation_s: the correlation time [s] of
    the receiver's position error as its maker or user states it (an RTK fix's is about a second, a
    single-frequency receiver's a minute or more; 0: independent fixes), None where nobody says (the
    GNSS graphs then take their own setting, ``GraphConfig.gnss_correlation_s``).
    """

    t_s: np.ndarray
    pos_n_m: np.ndarray
    sigma_h_m: np.ndarray
    sigma_v_m: np.ndarray
    lever_arm_b_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    error_correlation_s: float | None = None

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def select(self, keep: np.ndarray) -> "GnssFixes":
        """The fixes where ``keep`` (bool, (N,)) is true."""
        keep = np.asarray(keep, bool)
        # Every field but the per-fix ones as they are (the lever arm, the receiver's correlation).
        return replace(
            self,
            t_s=self.t_s[keep],
            pos_n_m=self.pos_n_m[keep],
            sigma_h_m=self.sigma_h_m[keep],
            sigma_v_m=self.sigma_v_m[keep],
            lever_arm_b_m=self.lever_arm_b_m.copy(),
        )

    def between(self, t0_s: float, t1_s: float) -> "GnssFixes":
        return self.select((self.t_s >= t0_s) & (self.t_s <= t1_s))


@dataclass
class Recording:
    """One run: named IMU streams, ground truth (optional), GNSS fixes (optional), geometry and
    free metadata. ``gnss`` is what a method may use; the ground truth only the evaluation reads."""

    name: str
    imus: dict[str, ImuStream]
    geometry: VehicleGeometry
    ground_truth: GroundTruth | None = None
    split: str | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    #: What is computed from the data once per recording (rests, biases: :mod:`wmigraph.rest`).
    derived: dict[Any, Any] = field(default_factory=dict, repr=False, compare=False)
    gnss: GnssFixes | None = None

    @property
    def wheel_imus(self) -> dict[str, ImuStream]:
        return {k: v for k, v in self.imus.items() if v.mounting.is_wheel}

    def imu(self, name: str) -> ImuStream:
        try:
            return self.imus[name]
        except KeyError:
            raise KeyError(f"recording {self.name!r} has no IMU {name!r}; it has {sorted(self.imus)}") from None


def slice_recording(rec: Recording, i0: int, i1: int, preroll_s: float = 0.0, name: str | None = None) -> Recording:
    """Ground-truth epochs ``i0..i1`` (inclusive) of ``rec`` as a recording of their own, with the
    IMU samples from ``preroll_s`` before epoch ``i0`` (a filter's warm-up) to just after ``i1``."""
    gt = rec.ground_truth
    if gt is None:
        raise ValueError(f"{rec.name}: slicing needs ground truth")
    sel = slice(i0, i1 + 1)
    t0, t1 = gt.t_s[i0] - preroll_s, gt.t_s[i1]
    imus = {}
    for key, s in rec.imus.items():
        dt = 1.0 / s.rate_hz
        keep = (s.t_s >= t0 - dt) & (s.t_s <= t1 + 2 * dt)
        imus[key] = ImuStream(s.name, s.t_s[keep], s.acc_mps2[keep], s.gyr_radps[keep], s.mounting, s.rate_hz)
    cut = lambda a: None if a is None else a[sel]  # noqa: E731
    part = GroundTruth(
        gt.t_s[sel],
        gt.pos_n_m[sel],
        gt.yaw_rad[sel],
        {k: v[sel] for k, v in gt.hub_xy_n_m.items()},
        cut(gt.exact_xy_n_m),
        cut(gt.exact_yaw_rad),
    )
    meta = {**rec.meta, "segment_of": rec.name, "segment_epochs": [int(i0), int(i1)], "preroll_s": float(preroll_s)}
    gnss = None if rec.gnss is None else rec.gnss.between(t0, t1)
    return Recording(name or f"{rec.name}_{i0}", imus, rec.geometry, part, rec.split, meta, gnss=gnss)


def pick_imu(rec: Recording, preferred: tuple[str, ...]):
    """The first of ``preferred`` IMUs the recording has."""
    for name in preferred:
        if name in rec.imus:
            return rec.imus[name]
    raise DataError(rec.name, "imus", f"needs one of {list(preferred)}, has {sorted(rec.imus)}")
