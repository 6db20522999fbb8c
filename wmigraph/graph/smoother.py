"""Batch smoother over two wheel-IMU chains (a front and a rear wheel on one side).

Work in progress (factor-graph issue): builds and solves, not yet wired into ``evaluate`` and not
yet better than wheel odometry on the simulator; see the issue's note for where it stands.

States per chain and ground-truth epoch k: the wheel IMU's ``Pose3`` (x/y), velocity (v/u), IMU bias
(b/c), the hub position ``Point3`` (p/q) and the hub in the sensor frame (h/g, a tight prior at the
known radial offset; tied by ``ReferenceFrameFactorPoint3Pose3``, which keeps every factor in C++).

Factor families (each switchable, see :class:`GraphConfig`):

- ``priors``: first pose levelled from the standstill (heading from the protocol), zero velocity,
  bias from the standstill mean; bias random walk between epochs;
- ``imu``: ``ImuFactor`` from each wheel's own IMU (:mod:`wmigraph.graph.preintegration`);
- ``nn``: the network's displacement per 0.2 s as ``BetweenFactorPoint3`` on the hub positions, with
  a Huber kernel. The heading-invariant net's wheel-frame displacement is rotated into the nav frame
  with the chain's current heading estimate, its variance rotated alike;
- ``wc``: ``RangeFactor3`` between the two hubs at every epoch (wheelbase);
- ``physics``: the sensor velocity is the hub's rolling velocity (spin rate x radius along the
  heading, lateral scrub from the yaw rate, no vertical motion) plus the spin's lever-arm term.

The direction-dependent measurements (rotated displacements, rolling velocity) are rebuilt from the
current estimate and re-solved a few times (``outer_iterations``): every factor stays a C++ factor
(the notes measure Python ``CustomFactor`` graphs 20x slower).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, C, G, H, P, Q, U, V, X, Y

from wmigraph.baselines import Protocol
from wmigraph.baselines.networks import step_predictions
from wmigraph.baselines.odometry import chassis_yaw_at
from wmigraph.errors import WmigraphError
from wmigraph.frames import rot_z
from wmigraph.graph.preintegration import Preintegrator, imu_params
from wmigraph.inertial import cumulative_trapezoid, spin_rate_radps, standstill_mask, wheel_spin_angle0_rad
from wmigraph.recording import Recording
from wmigraph.trajectory import point_to_reference

KEYS = {"front": (X, V, B, P, H), "rear": (Y, U, C, Q, G)}


@dataclass
class GraphConfig:
    priors: bool = True
    imu: bool = True
    nn: bool = True
    wc: bool = True
    physics: bool = True
    heading: bool = True  # chassis-gyro heading prior on each wheel pose (yaw only)
    heading_sigma_rad: float = 0.01
    nn_model: str = "wminet_hi"
    wheels: tuple[str, str] = ("front_left", "rear_left")
    huber_k: float = 1.345
    nn_sigma_floor_m: float = 0.005
    wheelbase_sigma_m: float = 0.005
    rolling_sigma_rel: float = 0.05
    rolling_sigma_mps: float = 0.01
    turn_slip_sigma: float = 0.7  # skid-steer: |effective track factor - 1| the rolling model may be off by
    lateral_sigma_mps: float = 0.03
    vertical_sigma_mps: float = 0.02
    bias_rw_acc: float = 2e-3
    bias_rw_gyr: float = 2e-4
    gyro_noise_inflate: float = 50.0
    acc_noise_inflate: float = 10.0
    outer_iterations: int = 3
    upsample: int = 2
    lm_max_iterations: int = 100
    extra: dict = field(default_factory=dict)


@dataclass
class Chain:
    name: str
    imu: object
    keys: tuple
    pre: Preintegrator
    bias0: np.ndarray
    hub_s: np.ndarray  # hub position in the sensor frame [m]
    spin_at_epoch: np.ndarray  # rolling rate [rad/s] at each epoch
    gyr_at_epoch: np.ndarray  # sensor-frame rate [rad/s] at each epoch
    disp: np.ndarray | None = None  # (K-1, 2) network displacement per interval
    var: np.ndarray | None = None  # (K-1, 2) its variance [m^2] (heading-invariant net)
    wheel_frame: bool = False


def _heading_from_rotation(R: np.ndarray, spin_axis_s, side: int) -> float:
    left = side * (R @ np.asarray(spin_axis_s, float))
    return float(np.arctan2(-left[0], left[1]))


class BatchSmoother:
    """Build the two-chain graph for one recording and solve it with Levenberg-Marquardt."""

    def __init__(self, rec: Recording, proto: Protocol, models: dict, cfg: GraphConfig | None = None):
        self.rec, self.proto, self.cfg = rec, proto, cfg or GraphConfig()
        self.t = proto.t_s
        self.K = len(self.t)
        self.chains = [self._chain(role, name, models) for role, name in zip(("front", "rear"), self.cfg.wheels)]
        try:
            self.chassis_yaw = chassis_yaw_at(self.rec, self.t, proto.yaw0_rad)
        except Exception:  # no chassis IMU: no heading prior, no scrub model
            self.chassis_yaw = None
        # Body yaw rate at each epoch [rad/s], for the lateral scrub of the hubs.
        self.yaw_rate = np.zeros(self.K) if self.chassis_yaw is None else np.gradient(self.chassis_yaw, self.t)

    # ------------------------------------------------------------ inputs

    def _chain(self, role, name, models) -> Chain:
        imu = self.rec.imu(name)
        m = imu.mounting
        rest = standstill_mask(imu)
        bias0 = imu.gyr_radps[rest].mean(axis=0)
        hub_s = -m.radial_offset_m * m.radial_direction_s()
        spin = spin_rate_radps(imu, bias0)
        chain = Chain(
            role, imu, KEYS[role],
            Preintegrator(imu, imu_params(self.cfg.gyro_noise_inflate, self.cfg.acc_noise_inflate), self.cfg.upsample),
            bias0, hub_s,
            np.interp(self.t, imu.t_s, spin),
            np.column_stack([np.interp(self.t, imu.t_s, imu.gyr_radps[:, i] - bias0[i]) for i in range(3)]),
        )
        if self.cfg.nn:
            kind = self.cfg.nn_model
            if kind not in models:
                raise WmigraphError(f"graph needs a {kind} checkpoint in the models folder")
            model, ckpt = models[kind]
            chain.disp, chain.var = step_predictions(self.rec, name, model, ckpt, self.K)
            chain.wheel_frame = kind == "wminet_hi"
        return chain

    # ------------------------------------------------------------ initial values

    def _initial(self) -> gtsam.Values:
        """Drift-free start: heading from the chassis gyro (else the protocol's), spin angle from the
        integrated axle gyro, positions from the network's (or rolling) displacements."""
        vals = gtsam.Values()
        yaw = self.chassis_yaw if self.chassis_yaw is not None else np.full(self.K, self.proto.yaw0_rad)
        for ch in self.chains:
            m = ch.imu.mounting
            rest = standstill_mask(ch.imu)
            alpha0 = wheel_spin_angle0_rad(ch.imu, ch.imu.acc_mps2[rest].mean(axis=0))
            spin = m.side * spin_rate_radps(ch.imu, ch.bias0)
            alpha = alpha0 + np.interp(self.t, ch.imu.t_s, cumulative_trapezoid(ch.imu.t_s, spin))
            hub0 = point_to_reference(self.proto.xy0_n_m[None], np.array([self.proto.yaw0_rad]), -np.asarray(m.lever_arm_m))[0]
            steps = self._displacements_nav(ch, yaw)
            hub = np.vstack([hub0, hub0 + np.cumsum(steps, axis=0)])
            kx, kv, kb, kp, kh = ch.keys
            for k in range(self.K):
                R = rot_z(yaw[k]) @ m.R_b_w() @ rot_z(alpha[k]) @ m.R_w_s()
                p_hub = np.array([hub[k, 0], hub[k, 1], 0.0])
                pose = gtsam.Pose3(gtsam.Rot3(R), p_hub - R @ ch.hub_s)
                vals.insert(kx(k), pose)
                vals.insert(kv(k), self._rolling_velocity(ch, k, R, yaw[k]))
                vals.insert(kb(k), gtsam.imuBias.ConstantBias(np.zeros(3), ch.bias0))
                vals.insert(kp(k), p_hub)
                vals.insert(kh(k), ch.hub_s)
        return vals

    def _displacements_nav(self, ch: Chain, yaw: np.ndarray) -> np.ndarray:
        if ch.disp is None:
            r = self.rec.geometry.wheel_radius_m
            dist = 0.5 * (ch.spin_at_epoch[1:] + ch.spin_at_epoch[:-1]) * np.diff(self.t) * r
            return np.column_stack([dist * np.cos(yaw[:-1]), dist * np.sin(yaw[:-1])])
        if not ch.wheel_frame:
            return ch.disp
        c, s = np.cos(yaw[:-1]), np.sin(yaw[:-1])
        return np.column_stack([c * ch.disp[:, 0] - s * ch.disp[:, 1], s * ch.disp[:, 0] + c * ch.disp[:, 1]])

    def _rolling_velocity(self, ch: Chain, k: int, R: np.ndarray, yaw: float) -> np.ndarray:
        """Expected sensor velocity [m/s]: hub rolling + lateral scrub + the spin's lever-arm term."""
        c, s = np.cos(yaw), np.sin(yaw)
        fwd, left = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
        v_hub = fwd * ch.spin_at_epoch[k] * self.rec.geometry.wheel_radius_m
        v_hub = v_hub + left * self.yaw_rate[k] * ch.imu.mounting.lever_arm_m[0]
        # sensor = hub - R hub_s  ->  v_sensor = v_hub + R (w x (-hub_s))
        return v_hub + R @ np.cross(ch.gyr_at_epoch[k], -ch.hub_s)

    # ------------------------------------------------------------ factors

    def _static_factors(self) -> gtsam.NonlinearFactorGraph:
        cfg = self.cfg
        g = gtsam.NonlinearFactorGraph()
        init = self._init_vals
        hub_tight = gtsam.noiseModel.Isotropic.Sigma(3, 1e-4)
        for ch in self.chains:
            kx, kv, kb, kp, kh = ch.keys
            for k in range(self.K):
                g.add(gtsam.PriorFactorPoint3(kh(k), ch.hub_s, hub_tight))
                g.add(gtsam.ReferenceFrameFactorPoint3Pose3(kh(k), kx(k), kp(k), gtsam.noiseModel.Isotropic.Sigma(3, 1e-4)))
            if cfg.priors:
                g.add(gtsam.PriorFactorPose3(kx(0), init.atPose3(kx(0)), gtsam.noiseModel.Diagonal.Sigmas(np.array([0.02, 0.02, 0.02, 0.01, 0.01, 0.01]))))
                g.add(gtsam.PriorFactorVector(kv(0), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 0.01)))
                g.add(gtsam.PriorFactorConstantBias(kb(0), gtsam.imuBias.ConstantBias(np.zeros(3), ch.bias0),
                                                    gtsam.noiseModel.Diagonal.Sigmas(np.array([0.1, 0.1, 0.1, 0.005, 0.005, 0.005]))))
            else:  # still anchor the chain somewhere, loosely
                g.add(gtsam.PriorFactorPose3(kx(0), init.atPose3(kx(0)), gtsam.noiseModel.Isotropic.Sigma(6, 1.0)))
            for k in range(self.K - 1):
                dt = self.t[k + 1] - self.t[k]
                rw = gtsam.noiseModel.Diagonal.Sigmas(np.sqrt(dt) * np.array([cfg.bias_rw_acc] * 3 + [cfg.bias_rw_gyr] * 3))
                g.add(gtsam.BetweenFactorConstantBias(kb(k), kb(k + 1), gtsam.imuBias.ConstantBias(), rw))
                if cfg.imu:
                    pim = ch.pre.between(self.t[k], self.t[k + 1], gtsam.imuBias.ConstantBias(np.zeros(3), ch.bias0))
                    g.add(gtsam.ImuFactor(kx(k), kv(k), kx(k + 1), kv(k + 1), kb(k), pim))
        if cfg.wc:
            f, r = self.chains
            noise = gtsam.noiseModel.Isotropic.Sigma(1, cfg.wheelbase_sigma_m)
            for k in range(self.K):
                g.add(gtsam.RangeFactor3(f.keys[3](k), r.keys[3](k), self.rec.geometry.wheelbase_m, noise))
        return g

    def _directional_factors(self, est: gtsam.Values) -> gtsam.NonlinearFactorGraph:
        cfg = self.cfg
        g = gtsam.NonlinearFactorGraph()
        for ch in self.chains:
            kx, kv, kb, kp, kh = ch.keys
            m = ch.imu.mounting
            R = [est.atPose3(kx(k)).rotation().matrix() for k in range(self.K)]
            yaw = np.unwrap([_heading_from_rotation(Rk, m.spin_axis_sensor, m.side) for Rk in R])
            if cfg.nn and ch.disp is not None:
                for k in range(self.K - 1):
                    d = ch.disp[k]
                    if not np.any(d) and (ch.var is None or np.isnan(ch.var[k]).all()):
                        continue  # interval not covered by a window
                    if ch.wheel_frame:
                        c, s = np.cos(yaw[k]), np.sin(yaw[k])
                        Rz2 = np.array([[c, -s], [s, c]])
                        mean = Rz2 @ d
                        var = np.maximum(ch.var[k], cfg.nn_sigma_floor_m**2)
                        cov2 = Rz2 @ np.diag(var) @ Rz2.T
                    else:
                        mean = d
                        cov2 = np.eye(2) * max(cfg.extra.get("nn_sigma_m", 0.015), cfg.nn_sigma_floor_m) ** 2
                    cov = np.zeros((3, 3))
                    cov[:2, :2] = cov2
                    cov[2, 2] = 1.0  # vertical displacement: not measured
                    noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(cfg.huber_k),
                                                           gtsam.noiseModel.Gaussian.Covariance(cov))
                    g.add(gtsam.BetweenFactorPoint3(kp(k), kp(k + 1), np.array([mean[0], mean[1], 0.0]), noise))
            if cfg.heading and self.chassis_yaw is not None:
                for k in range(self.K):
                    # Rotate the estimate about nav z onto the chassis-gyro heading; constrain only
                    # that axis (expressed in the pose's local tangent space).
                    target = rot_z(self.chassis_yaw[k] - yaw[k]) @ R[k]
                    rot_cov = R[k].T @ np.diag([1.0, 1.0, cfg.heading_sigma_rad**2]) @ R[k]
                    cov = np.zeros((6, 6))
                    cov[:3, :3] = rot_cov
                    cov[3:, 3:] = np.eye(3) * 1e4
                    pose = gtsam.Pose3(gtsam.Rot3(target), est.atPose3(kx(k)).translation())
                    g.add(gtsam.PriorFactorPose3(kx(k), pose, gtsam.noiseModel.Gaussian.Covariance(cov)))
            if cfg.physics:
                r = self.rec.geometry.wheel_radius_m
                for k in range(self.K):
                    v = self._rolling_velocity(ch, k, R[k], yaw[k])
                    c, s = np.cos(yaw[k]), np.sin(yaw[k])
                    axes = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]).T  # columns: fwd, left, up
                    speed = abs(ch.spin_at_epoch[k]) * r
                    # In turns a skid-steer wheel's spin says little about its hub's speed: widen.
                    turn = cfg.turn_slip_sigma * abs(self.yaw_rate[k]) * abs(m.lever_arm_m[1])
                    sig = np.array([cfg.rolling_sigma_mps + cfg.rolling_sigma_rel * speed + turn, cfg.lateral_sigma_mps,
                                    cfg.vertical_sigma_mps])
                    # The lever-arm term uses the estimated attitude: add its uncertainty isotropically.
                    cov = axes @ np.diag(sig**2) @ axes.T + np.eye(3) * 1e-6
                    g.add(gtsam.PriorFactorVector(kv(k), v, gtsam.noiseModel.Gaussian.Covariance(cov)))
        return g

    # ------------------------------------------------------------ solve

    def solve(self):
        self._init_vals = self._initial()
        static = self._static_factors()
        est = self._init_vals
        for it in range(max(1, self.cfg.outer_iterations)):
            graph = gtsam.NonlinearFactorGraph(static)
            graph.push_back(self._directional_factors(est))
            params = gtsam.LevenbergMarquardtParams()
            params.setMaxIterations(self.cfg.lm_max_iterations)
            est = gtsam.LevenbergMarquardtOptimizer(graph, est, params).optimize()
        self.graph, self.estimate = graph, est
        return est

    def hub_tracks(self, est=None):
        est = est or self.estimate
        return [np.array([est.atPoint3(ch.keys[3](k)) for k in range(self.K)]) for ch in self.chains]

    def reference_xy(self, est=None):
        from wmigraph.baselines.networks import _pair_to_reference

        front, rear = self.hub_tracks(est)
        levers = [ch.imu.mounting.lever_arm_m for ch in self.chains]
        xy, yaw = _pair_to_reference(self.proto, front[:, :2], rear[:, :2], levers[0], levers[1])
        return xy, yaw
