"""The wheel-IMU simulator: presets -> runs -> recordings in the wmigraph format.

Seeding: the preset's ``seed`` starts a ``numpy.random.SeedSequence``; each recording gets its own
child sequence (by index), split again into course, vehicle, per-IMU and ground-truth streams, so a
recording does not change when another is added or removed and the same command is byte-identical.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from scipy.signal import lfilter

from wmigraph.atomic import atomic_dir
from wmigraph.errors import ConfigError
from wmigraph.execution import InProcess, Unit, run_units
from wmigraph.frames import rot_x, rot_y, rot_z
from wmigraph.presets import load_preset
from wmigraph.recording import (
    CHASSIS_NAME,
    WHEEL_NAMES,
    GroundTruth,
    ImuStream,
    Mounting,
    Recording,
    VehicleGeometry,
    graph_settings,
)
from wmigraph.recording_io import write_recording_into
from wmigraph.rest import Rests
from wmigraph.sim.defects import apply_defects
from wmigraph.sim.gnss_receiver import receiver_config, simulate_fixes
from wmigraph.sim.kinematics import ChassisKinematics, ChassisSpec, WheelKinematics, WheelSpec
from wmigraph.sim.motion import Motion, Roughness
from wmigraph.sim.scenario import RunSpec, draw_run, rest_intervals_s
from wmigraph.sim.sensor_model import SensorErrorModel, corrupt, draw_errors, sample_times

SIDE = {"front_left": +1, "rear_left": +1, "front_right": -1, "rear_right": -1}


def rpy_matrix(rpy_rad) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` from (roll, pitch, yaw) [rad]."""
    r, p, y = rpy_rad
    return rot_z(y) @ rot_y(p) @ rot_x(r)


@dataclass
class SimConfig:
    """A resolved simulator preset."""

    name: str
    seed: int
    vehicle: dict
    sensor: SensorErrorModel
    imu_rate_hz: float
    gt_rate_hz: float
    standstill_s: float
    imus: list[str]
    groups: list[dict]
    raw: dict
    defects: bool = True  # apply the preset's ``defects:`` section (False: the same runs without them)
    gnss: dict | None = None  # the resolved receiver (wmigraph.sim.gnss_receiver), None: no gnss.csv

    @classmethod
    def load(
        cls, preset: str | Path, seed: int | None = None, defects: bool = True, gnss_receiver: str | None = None
    ) -> "SimConfig":
        """``gnss_receiver``: the same runs with this receiver (``rtk``, ``standard``) in place of
        the preset's (a preset without a ``gnss:`` section then gets that receiver's defaults)."""
        raw = load_preset("sim", preset)
        try:
            vehicle = raw["vehicle"] if isinstance(raw["vehicle"], dict) else load_preset("vehicles", raw["vehicle"])
            sensor_raw = raw["sensor"] if isinstance(raw["sensor"], dict) else load_preset("sensors", raw["sensor"])
            sensor = SensorErrorModel.from_dict(sensor_raw, source=f"sensor preset {raw['sensor']!r}")
            if "error_scale" in raw:
                sensor = sensor.scaled(float(raw["error_scale"]))
            imus = list(raw.get("imus", list(WHEEL_NAMES) + [CHASSIS_NAME]))
            for name in imus:
                if name not in WHEEL_NAMES and name != CHASSIS_NAME:
                    raise ConfigError(f"simulator preset {preset!r}: unknown IMU {name!r}")
            cfg = cls(
                name=str(raw.get("name", Path(str(preset)).stem)),
                seed=int(raw.get("seed", 0) if seed is None else seed),
                vehicle=vehicle,
                sensor=sensor,
                imu_rate_hz=float(raw.get("imu_rate_hz", sensor_raw.get("rate_hz", 120))),
                gt_rate_hz=float(raw.get("gt_rate_hz", 5)),
                standstill_s=float(raw.get("standstill_s", 10.0)),
                imus=imus,
                groups=list(raw["groups"]),
                raw={**raw, "seed": int(raw.get("seed", 0) if seed is None else seed)},
                defects=defects,
                gnss=(
                    receiver_config(raw.get("gnss") or {}, gnss_receiver)
                    if raw.get("gnss") is not None or gnss_receiver
                    else None
                ),
            )
        except KeyError as exc:
            raise ConfigError(f"simulator preset {preset!r}: missing field {exc}") from None
        return cfg

    @property
    def geometry(self) -> VehicleGeometry:
        g = self.vehicle["geometry"]
        return VehicleGeometry(float(g["wheel_radius_m"]), float(g["wheelbase_m"]), float(g["track_m"]))

    def runs(self) -> list[tuple[RunSpec, np.random.SeedSequence]]:
        """All runs of the preset with their seed sequences, in a fixed order."""
        out = []
        root = np.random.SeedSequence(self.seed)
        index = 0
        for group in self.groups:
            for i in range(int(group.get("count", 1))):
                ss = np.random.SeedSequence(root.entropy, spawn_key=(index,))
                index += 1
                course_ss, run_ss = ss.spawn(2)
                name = f"{self.name}_{group.get('name', 'run')}_{i:02d}"
                out.append((draw_run(group, name, self.standstill_s, np.random.default_rng(course_ss)), run_ss))
        return out


@dataclass
class SimulatedRun:
    """A simulated recording together with the exact truth that produced it (for tests and checks)."""

    recording: Recording
    motion: Motion
    wheels: dict[str, WheelKinematics]
    chassis: ChassisKinematics | None


def _roughness(sim: dict, rng) -> Roughness:
    rough = sim.get("roughness", {})
    n = int(rough.get("components", 0))
    lo, hi = rough.get("freq_hz", [2.0, 10.0])

    def comps(amplitude):
        return tuple(
            (amplitude * rng.uniform(0.5, 1.0) / np.sqrt(max(n, 1)), rng.uniform(lo, hi), rng.uniform(0, 2 * np.pi))
            for _ in range(n)
        )

    return Roughness(
        heave=comps(float(rough.get("heave_m", 0.0))),
        roll=comps(np.deg2rad(float(rough.get("roll_deg", 0.0)))),
        pitch=comps(np.deg2rad(float(rough.get("pitch_deg", 0.0)))),
        speed_ref_mps=float(rough.get("speed_ref_mps", 1.0)),
    )


def _gauss_markov_1d(rng, n, dt, sigma, tau):
    phi = np.exp(-dt / tau)
    w = rng.normal(0.0, sigma * np.sqrt(1.0 - phi * phi), n)
    w[0] = rng.normal(0.0, sigma)
    return lfilter([1.0], [1.0, -phi], w)


def simulate_run(cfg: SimConfig, spec: RunSpec, seed_seq: np.random.SeedSequence) -> SimulatedRun:
    """Simulate one run: exact kinematics, sensor errors, noisy 5 Hz ground truth."""
    vehicle_ss, gt_ss, *imu_ss = seed_seq.spawn(2 + len(cfg.imus))
    vrng = np.random.default_rng(vehicle_ss)
    sim = cfg.vehicle.get("simulation", {})
    mount = cfg.vehicle.get("mounting", {})
    geometry = cfg.geometry
    motion = Motion(spec.speed, spec.path, _roughness(sim, vrng), icr_offset_m=float(sim.get("icr_offset_m", 0.0)))
    run_spread = float(sim.get("effective_radius_run_spread", 0.0))
    wheel_spread = float(sim.get("effective_radius_wheel_spread", 0.0))
    run_factor = 1.0 + vrng.uniform(-run_spread, run_spread)
    # Terrain: the turn slip of this run, around the vehicle's typical value.
    slip_spread = float(sim.get("turn_slip_run_spread", 0.0))
    turn_slip = float(sim.get("turn_slip_per_radps", 0.0)) * (1.0 + vrng.uniform(-slip_spread, slip_spread))

    duration = spec.speed.t_end_s
    n_imu = int(np.floor(duration * cfg.imu_rate_hz)) + 1
    t_nominal = np.round(np.arange(n_imu) / cfg.imu_rate_hz, 6)
    spin_axis_s = np.asarray(mount.get("wheel_imu_spin_axis_sensor", [0.0, 0.0, 1.0]), float)
    spin_axis_s /= np.linalg.norm(spin_axis_s)
    radial = float(mount.get("wheel_imu_radial_offset_m", 0.0))

    imus, wheels, chassis, truth = {}, {}, None, {"imus": {}, "turn_slip_per_radps": turn_slip}
    for name, ss in zip(cfg.imus, imu_ss):
        rng = np.random.default_rng(ss)
        err = draw_errors(cfg.sensor, rng)
        if name in WHEEL_NAMES:
            side = SIDE[name]
            r_eff = geometry.wheel_radius_m * run_factor * (1.0 + vrng.uniform(-wheel_spread, wheel_spread))
            mounting = Mounting(name, tuple(geometry.hub_lever_arm_m(name)), tuple(spin_axis_s), radial)
            R_w_s_nominal = mounting.R_w_s()
            wspec = WheelSpec(
                lever_arm_b_m=geometry.hub_lever_arm_m(name),
                side=side,
                effective_radius_m=r_eff,
                effective_track_factor=float(sim.get("effective_track_factor", 1.0)),
                drive_slip_per_mps2=float(sim.get("drive_slip_per_mps2", 0.0)),
                turn_slip_per_radps=turn_slip,
                R_w_s=err.R_tilt @ R_w_s_nominal,
                offset_s_m=radial * mounting.radial_direction_s(),
                spin_angle0_rad=float(vrng.uniform(0.0, 2.0 * np.pi)),
            )
            kin = wheels[name] = WheelKinematics(motion, wspec)
            mounting = Mounting(
                name,
                mounting.lever_arm_m,
                mounting.spin_axis_sensor,
                radial,
                tuple(_rpy_of(mounting.R_b_w() @ R_w_s_nominal)),
            )
            truth["imus"][name] = {"effective_radius_m": r_eff, "spin_angle0_rad": wspec.spin_angle0_rad}
        else:
            lever = np.asarray(mount.get("chassis_imu_lever_arm_m", [0.0, 0.0, 0.0]), float)
            rpy = np.deg2rad(np.asarray(mount.get("chassis_imu_rpy_deg", [0.0, 0.0, 0.0]), float))
            kin = chassis = ChassisKinematics(motion, ChassisSpec(lever, rpy_matrix(rpy) @ err.R_tilt))
            mounting = Mounting(name, tuple(lever), None, 0.0, tuple(rpy))
            truth["imus"][name] = {}
        t_true = sample_times(t_nominal, err, cfg.sensor, rng)
        acc_ideal, gyr_ideal = kin.ideal(t_true)
        moving = (np.abs(motion.state(t_true).speed_mps) > 1e-3).astype(float)
        acc, gyr = corrupt(acc_ideal, gyr_ideal, cfg.imu_rate_hz, err, cfg.sensor, rng, moving)
        imus[name] = ImuStream(name, t_nominal.copy(), acc, gyr, mounting, cfg.imu_rate_hz)
        truth["imus"][name].update(err.to_dict())

    truth["rests_s"] = rest_intervals_s(spec.speed)
    defects = cfg.raw.get("defects") if cfg.defects else None
    if defects:
        at_rest = Rests(np.array(truth["rests_s"], float).reshape(-1, 2), "truth").mask
        # Its own child of the run's seed: presets without defects draw exactly as before.
        truth["defects"] = apply_defects(imus, at_rest, defects, np.random.default_rng(seed_seq.spawn(1)[0]))

    # Ground truth: the RTK fix transferred to the reference point; noise is time-correlated.
    grng = np.random.default_rng(gt_ss)
    n_gt = int(np.floor(duration * cfg.gt_rate_hz + 1e-9)) + 1
    t_gt = np.round(np.arange(n_gt) / cfg.gt_rate_hz, 6)
    st = motion.state(t_gt)
    dt_gt = 1.0 / cfg.gt_rate_hz
    tau = float(sim.get("rtk_noise_correlation_s", 1.0))
    sig_h, sig_v = float(sim.get("rtk_noise_m", 0.0)), float(sim.get("rtk_noise_vertical_m", 0.0))
    noise = (
        np.column_stack([_gauss_markov_1d(grng, n_gt, dt_gt, s, tau) for s in (sig_h, sig_h, sig_v)])
        if sig_h > 0 or sig_v > 0
        else np.zeros((n_gt, 3))
    )
    yaw = np.unwrap(st.yaw_rad) + grng.normal(0.0, np.deg2rad(float(sim.get("gt_yaw_noise_deg", 0.0))), n_gt)
    hubs = {w: kin.hub_position_n_m(t_gt)[:, :2] + noise[:, :2] for w, kin in wheels.items()}
    gt = GroundTruth(
        t_s=t_gt,
        pos_n_m=st.pos_n_m + noise,
        yaw_rad=yaw,
        hub_xy_n_m=hubs,
        exact_xy_n_m=st.pos_n_m[:, :2].copy(),
        exact_yaw_rad=np.unwrap(st.yaw_rad),
    )

    meta = {
        "source": "wmigraph simulator",
        "gt_rate_hz": cfg.gt_rate_hz,
        "rtk_lever_arm_m": mount.get("rtk_lever_arm_m", [0.0, 0.0, 0.0]),
        "vehicle": cfg.vehicle.get("name"),
        # The vehicle preset's graph settings travel with its recordings (as the WID adapter's do).
        **graph_settings(cfg.vehicle),
        "simulation": {
            "preset": cfg.name,
            "seed": cfg.seed,
            "run": spec.description,
            # Truth for checks and tests only; methods must never read it.
            "truth": truth,
        },
    }
    gnss = None
    if cfg.gnss is not None:
        # Its own seed (not a spawn of the run's): the IMUs and truth stay the same with any receiver.
        g_rng = np.random.default_rng(
            np.random.SeedSequence(seed_seq.entropy, spawn_key=tuple(seed_seq.spawn_key) + (1000,))
        )
        gnss, truth["gnss"] = simulate_fixes(
            cfg.gnss, duration, motion.state, mount.get("rtk_lever_arm_m", [0.0, 0.0, 0.0]), g_rng
        )
    rec = Recording(spec.name, imus, geometry, gt, spec.split, meta, gnss=gnss)
    return SimulatedRun(rec, motion, wheels, chassis)


def _rpy_of(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad] of ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(R[2, 1], R[2, 2]))
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    return roll, pitch, yaw


def simulate_recording(cfg: SimConfig, spec: RunSpec, seed_seq: np.random.SeedSequence):
    """One run's recording (the unit of work of :func:`simulate_preset`; its seed is its own, so
    the recording is the same whichever worker simulates it and in whatever order)."""
    return simulate_run(cfg, spec, seed_seq).recording


def simulate_preset(
    preset: str | Path,
    out_dir: str | Path,
    seed: int | None = None,
    overwrite: bool = False,
    progress: bool = True,
    defects: bool = True,
    gnss_receiver: str | None = None,
    executor=None,
) -> list[Path]:
    """Simulate every recording of ``preset`` into ``out_dir`` (atomically); return the folders.
    ``defects=False``: the same runs (same seed, same motion) without the preset's sensor defects;
    ``gnss_receiver``: the same runs with that GNSS receiver. ``executor``
    (:mod:`wmigraph.execution`; default in this process) simulates the runs, this process writes
    each as it arrives."""
    cfg = SimConfig.load(preset, seed, defects, gnss_receiver)
    runs = cfg.runs()
    # Longest runs first (a simulation's cost is linear in its duration): the last worker to finish
    # then waits on a short run. Only the order of work changes, never a recording.
    longest_first = sorted(runs, key=lambda r: -r[0].speed.t_end_s)
    units = [Unit(spec.name, simulate_recording, (cfg, spec, ss)) for spec, ss in longest_first]
    with atomic_dir(out_dir, overwrite=overwrite) as tmp:

        def write(outcome):
            if outcome.ok:
                folder = tmp / outcome.key
                folder.mkdir()
                write_recording_into(outcome.value, folder)

        outcomes = run_units(executor or InProcess(), units, f"simulate {cfg.name}", progress, write)
        failed = [o for o in outcomes if not o.ok]
        if failed:  # a simulation that fails is a bug or a bad preset: nothing is written
            raise ConfigError(
                f"{preset}: simulating {failed[0].key} failed: {failed[0].error}"
                + (f" (and {len(failed) - 1} more)" if len(failed) > 1 else "")
            )
        raw = cfg.raw if defects else {k: v for k, v in cfg.raw.items() if k != "defects"}
        if cfg.gnss is not None:
            raw = {**raw, "gnss": cfg.gnss}
        (tmp / "simulation.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    return [Path(out_dir) / spec.name for spec, _ in runs]
