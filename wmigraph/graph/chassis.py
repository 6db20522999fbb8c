"""The chassis-only smoother (method ``graph_chassis``): one chain of chassis-IMU states for a vehicle
without wheel IMUs (the MoRPINet RC car).

States at the D-Net window boundaries (every 0.2 s): the chassis IMU's ``Pose3`` (body FLU axes at
the IMU), velocity and bias. Factors, all GTSAM C++:

- priors: position and yaw from the protocol, roll/pitch from gravity over the first half second
  (loose: the car already moves), turn-on bias ~ 0 with the DOT's spread, bias random walk;
- IMU preintegration (``ImuFactor``) of the body-frame samples between states;
- **D-Net + non-holonomic chord**: one ``BetweenFactorPose3`` per window whose translation is the
  chord the IMU point travels if the vehicle rolls without side-slip about the zero-lateral-velocity
  point (``nhc_point_x_m``): length from D-Net's distance, direction half the gyro's heading change plus
  the lever arm's slip angle, vertical zero; Huber. Its rotation part is left loose (the gyro is in
  the ``ImuFactor``);
- zero velocity and no rotation between states where the IMU alone shows a standstill: there the
  gyro bias is observable. In motion a yaw-rate bias shows only through the lateral acceleration it
  implies (speed x bias, ~0.002 m/s^2 on the RC car), below what an accelerometer bias or a tilt
  error makes: the accelerometers are weighted down (``acc_noise_inflate``) rather than trusted.

The reference-point trajectory follows from the IMU poses and the mounting's lever arm.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import gtsam
import numpy as np
import torch

from wmigraph.baselines import Protocol
from wmigraph.errors import WmigraphError
from wmigraph.graph.preintegration import Preintegrator, imu_params
from wmigraph.graph.smoother import GraphSolveError, _check_constrained, _explain
from wmigraph.inertial import R_b_s, cumulative_trapezoid, level_body_attitude
from wmigraph.recording import ImuStream, Mounting, Recording
from wmigraph.trajectory import Trajectory, point_to_reference
from wmigraph.windows import epoch_window_starts

X, V, B = gtsam.symbol_shorthand.X, gtsam.symbol_shorthand.V, gtsam.symbol_shorthand.B
#: Key character -> (what it is, factor families that touch it), for error messages.
_KEY_ROLES = {"x": ("chassis IMU pose", "priors/imu/dnet chords/standstill"),
              "v": ("chassis IMU velocity", "priors/imu/standstill"), "b": ("chassis IMU bias", "priors/imu")}


@dataclass(frozen=True)
class ChassisGraphConfig:
    """Noise figures (units in the names) and choices of the chassis-only graph."""

    #: "mean": the average of every chassis IMU with the same clock (a rigid plate of DOTs: noise and
    #: independent turn-on biases shrink) and D-Net's mean distance over them; "first": the D-Net
    #: checkpoint's first IMU, as MoRPINet.
    imus: str = "mean"
    dnet_sigma_m: float = 0.03  # per 0.2 s window (D-Net's error on held-out missions: 2-5 cm)
    lateral_sigma_m: float = 0.01  # chord off the no-side-slip direction, per window
    vertical_sigma_m: float = 0.01
    chord_rotation_sigma_rad: float = 1.0  # loose: the ImuFactor carries the rotation
    huber_k: float = 1.345
    gyro_noise_inflate: float = 10.0
    # The accelerometers of the RC car's DOTs barely help: on the k, h, m segments (25 m) the mean
    # PRMSE was 6.9 / 2.5 / 1.18 / 1.21 m at x30 / x300 / x1000 / x3000 (MoRPINet: 1.76 m). x1000
    # leaves the ImuFactor mostly a gyro (rotation) factor. On four simulated paper training runs:
    # mean 11.3 / 7.6 / 6.0 m at x30 / x100 / x1000 (the median favours x30: 3.9 against 6.6 m).
    acc_noise_inflate: float = 1000.0
    gyro_bias_sigma_radps: float = 0.07  # DOT turn-on bias up to 4 deg/s
    acc_bias_sigma_mps2: float = 0.2
    bias_rw_gyr: float = 1e-4  # per sqrt(s)
    bias_rw_acc: float = 1e-3
    tilt_sigma_rad: float = 0.1
    yaw0_sigma_rad: float = 0.02
    xy0_sigma_m: float = 0.02
    z0_sigma_m: float = 0.05
    velocity0_sigma_mps: float = 0.5
    #: Standstill (from the IMU alone): every axis's sample spread over a state interval below these.
    #: DOT noise at rest is ~0.001 rad/s and ~0.01 m/s^2; a moving car's vibration is far above.
    still_gyr_std_radps: float = 0.005
    still_acc_std_mps2: float = 0.05
    zupt_sigma_mps: float = 0.002
    zaru_sigma_rad: float = 1e-3  # no rotation between two standstill states
    #: Body x [m] (from the reference point, forward) of the point without lateral velocity. On the
    #: MoRPINet training missions the RTK track's direction follows the gyro heading with a fitted
    #: lever of 0.00-0.03 m (travel - body heading = c + k omega / v): the antenna's point, not the
    #: rear axle (-0.127 m), is the one that does not slip sideways on this 4WD car.
    nhc_point_x_m: float = 0.0
    lm_max_iterations: int = 100
    lm_relative_error_tol: float = 1e-4

    def to_dict(self) -> dict:
        return asdict(self)


def _body_frame(imu: ImuStream) -> ImuStream:
    """The stream with its samples rotated into the body frame (FLU), mounting point unchanged."""
    R = R_b_s(imu)
    m = imu.mounting
    return ImuStream(imu.name, imu.t_s, imu.acc_mps2 @ R.T, imu.gyr_radps @ R.T,
                     Mounting(m.location, m.lever_arm_m), imu.rate_hz)


def _chassis_streams(rec: Recording, ckpt_imus: list[str], how: str) -> list[ImuStream]:
    chassis = [s for s in rec.imus.values() if s.mounting.location == "chassis"]
    if not chassis:
        raise WmigraphError(f"{rec.name}: graph_chassis needs a chassis IMU; it has {sorted(rec.imus)}")
    preferred = [rec.imus[n] for n in ckpt_imus if n in rec.imus and rec.imus[n].mounting.location == "chassis"]
    first = (preferred or chassis)[0]
    if how == "first":
        return [first]
    if how != "mean":
        raise WmigraphError(f"graph_chassis: imus must be 'mean' or 'first', got {how!r}")
    return [s for s in chassis if len(s) == len(first) and np.allclose(s.t_s, first.t_s, atol=1e-6)]


def _mean_stream(streams: list[ImuStream]) -> ImuStream:
    body = [_body_frame(s) for s in streams]
    levers = np.array([s.mounting.lever_arm_m for s in streams])
    return ImuStream("chassis_mean", body[0].t_s, np.mean([s.acc_mps2 for s in body], axis=0),
                     np.mean([s.gyr_radps for s in body], axis=0),
                     Mounting("chassis", tuple(levers.mean(axis=0))), body[0].rate_hz)


def _dnet_distances(rec, streams, model, window: int, t_s: np.ndarray):
    """D-Net distance [m] per non-overlapping window starting at every ``steps``-th of the epochs
    ``t_s`` (:func:`wmigraph.windows.epoch_window_starts`, as training picks them; no ground truth
    needed), averaged over the streams, and the windows' first epochs."""
    imu = streams[0]
    steps = window // int(round(imu.rate_hz * float(np.median(np.diff(t_s)))))
    if steps < 1:
        raise WmigraphError(f"{rec.name}: D-Net window of {window} samples is shorter than one epoch interval")
    j, first = epoch_window_starts(imu, t_s, window, steps, steps)
    if not len(j):
        raise WmigraphError(f"{rec.name}: no complete D-Net window of {window} samples inside the epochs")
    idx = first[:, None] + np.arange(window)
    dists = []
    for s in streams:
        x = np.concatenate([s.acc_mps2[idx], s.gyr_radps[idx]], axis=-1).astype(np.float32)
        with torch.inference_mode():
            dists.append(model(torch.from_numpy(x)).numpy().astype(float).reshape(-1))
    return np.mean(dists, axis=0), j, steps


class ChassisSmoother:
    """Batch (Levenberg-Marquardt) smoothing of one chassis-IMU chain with D-Net chords."""

    def __init__(self, rec: Recording, proto: Protocol, models: dict, cfg: ChassisGraphConfig | None = None):
        if "dnet" not in models:
            raise WmigraphError("graph_chassis needs a dnet checkpoint in the models folder")
        self.rec, self.proto, self.cfg = rec, proto, cfg or ChassisGraphConfig()
        model, ckpt = models["dnet"]
        tc = ckpt["train_config"]
        streams = _chassis_streams(rec, list(tc["imus"]), self.cfg.imus)
        self.imu = _mean_stream(streams)
        self.window = int(tc["window"])
        dist, epochs, steps = _dnet_distances(rec, streams, model, self.window, proto.t_s)
        keep = np.concatenate([[True], np.diff(epochs) == steps])
        if not keep.all():  # a gap in the windows: smooth up to it
            cut = int(np.argmin(keep))
            dist, epochs = dist[:cut], epochs[:cut]
        self.dist_m = dist
        self.knots = np.concatenate([epochs, [epochs[-1] + steps]])  # protocol epochs of the states
        self.t_knot_s = proto.t_s[self.knots]
        # Sample index bounds of each state interval: [first, end) and [first, end] (once, not a mask
        # over the whole recording per interval).
        self._first = np.searchsorted(self.imu.t_s, self.t_knot_s[:-1], side="left")
        self._end_open = np.searchsorted(self.imu.t_s, self.t_knot_s[1:], side="left")
        self._end_closed = np.searchsorted(self.imu.t_s, self.t_knot_s[1:], side="right")

    def _window_motion(self, i: int):
        """Window i under rolling without side-slip: (IMU chord length [m], its direction in the body
        frame at the window start [rad], the reference point's slip angle [rad])."""
        dt = self.t_knot_s[i + 1] - self.t_knot_s[i]
        rate_z = self.imu.gyr_radps[self._first[i]:self._end_open[i], 2]
        omega = float(rate_z.mean()) if len(rate_z) else 0.0
        x_nhc = self.cfg.nhc_point_x_m
        l_ref, l_imu = 0.0 - x_nhc, self.imu.mounting.lever_arm_m[0] - x_nhc
        # D-Net measures the RTK antenna's (reference point's) distance; the no-slip point's follows.
        along = np.sqrt(max(self.dist_m[i] ** 2 - (l_ref * omega * dt) ** 2, 0.0))
        if along < 1e-4:
            return float(self.dist_m[i]), 0.0, 0.0
        across = l_imu * omega * dt
        return float(np.hypot(along, across)), 0.5 * omega * dt + np.arctan2(across, along), \
            float(np.arctan2(l_ref * omega * dt, along))

    def _chord(self, i: int, pim) -> gtsam.Pose3:
        """The IMU point's expected motion over window i, in the body frame at its start."""
        d_imu, theta, _ = self._window_motion(i)
        return gtsam.Pose3(pim.deltaRij(), np.array([d_imu * np.cos(theta), d_imu * np.sin(theta), 0.0]))

    def standstill(self) -> np.ndarray:
        """(n-1,) bool: the IMU is at rest over window i (all axes quiet)."""
        imu = self.imu
        out = np.zeros(len(self.t_knot_s) - 1, bool)
        for i, (a, b) in enumerate(zip(self._first, self._end_closed)):
            if b - a >= 3:
                out[i] = (imu.gyr_radps[a:b].std(axis=0).max() < self.cfg.still_gyr_std_radps
                          and imu.acc_mps2[a:b].std(axis=0).max() < self.cfg.still_acc_std_mps2)
        return out

    def build(self):
        cfg, imu = self.cfg, self.imu
        params = imu_params(cfg.gyro_noise_inflate, cfg.acc_noise_inflate)
        pre = Preintegrator(imu, params, upsample=1)
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        n = len(self.knots)
        # Initial guess: heading from the raw gyro, chords from D-Net, tilt from the first half second.
        t = self.t_knot_s
        turned = cumulative_trapezoid(imu.t_s, imu.gyr_radps[:, 2])
        # The protocol's yaw is the direction of travel (an RTK chord): the body is turned by the
        # reference point's slip angle from it.
        yaw0 = self.proto.yaw0_rad - self._window_motion(0)[2]
        yaw = yaw0 + np.interp(t, imu.t_s, turned) - np.interp(t[0], imu.t_s, turned)
        early = (imu.t_s >= t[0]) & (imu.t_s < t[0] + 0.5)
        R0 = level_body_attitude(imu.acc_mps2[early].mean(axis=0), 0.0)
        lever = np.asarray(imu.mounting.lever_arm_m, float)
        p = np.append(point_to_reference(self.proto.xy0_n_m[None], yaw[:1], -lever)[0], 0.0)  # the IMU's point
        poses = []
        for i in range(n):
            Ri = gtsam.Rot3(np.array(gtsam.Rot3.Yaw(yaw[i]).matrix()) @ R0)
            poses.append(gtsam.Pose3(Ri, p.copy()))
            if i < n - 1:
                mid = 0.5 * (yaw[i] + yaw[i + 1])
                p = p + self.dist_m[i] * np.array([np.cos(mid), np.sin(mid), 0.0])
        dt = np.diff(t)
        vel = [np.array(poses[min(i + 1, n - 1)].translation() - poses[max(i - 1, 0)].translation())
               / (t[min(i + 1, n - 1)] - t[max(i - 1, 0)]) for i in range(n)]
        zero_bias = gtsam.imuBias.ConstantBias()
        for i in range(n):
            values.insert(X(i), poses[i])
            values.insert(V(i), vel[i])
            values.insert(B(i), zero_bias)
        # Priors.
        graph.add(gtsam.PriorFactorPose3(X(0), poses[0], gtsam.noiseModel.Diagonal.Sigmas(np.array(
            [cfg.tilt_sigma_rad, cfg.tilt_sigma_rad, cfg.yaw0_sigma_rad, cfg.xy0_sigma_m, cfg.xy0_sigma_m, cfg.z0_sigma_m]))))
        graph.add(gtsam.PriorFactorVector(V(0), vel[0], gtsam.noiseModel.Isotropic.Sigma(3, cfg.velocity0_sigma_mps)))
        graph.add(gtsam.PriorFactorConstantBias(B(0), zero_bias, gtsam.noiseModel.Diagonal.Sigmas(np.array(
            [cfg.acc_bias_sigma_mps2] * 3 + [cfg.gyro_bias_sigma_radps] * 3))))
        huber = gtsam.noiseModel.mEstimator.Huber.Create(cfg.huber_k)
        chord_noise = gtsam.noiseModel.Robust.Create(huber, gtsam.noiseModel.Diagonal.Sigmas(np.array(
            [cfg.chord_rotation_sigma_rad] * 3 + [cfg.dnet_sigma_m, cfg.lateral_sigma_m, cfg.vertical_sigma_m])))
        still = self.standstill()
        self.still = still
        still_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([cfg.zaru_sigma_rad] * 3 + [cfg.zupt_sigma_mps * 0.2] * 3))
        zupt_noise = gtsam.noiseModel.Isotropic.Sigma(3, cfg.zupt_sigma_mps)
        for i in range(n - 1):
            pim = pre.between(t[i], t[i + 1])
            graph.add(gtsam.ImuFactor(X(i), V(i), X(i + 1), V(i + 1), B(i), pim))
            graph.add(gtsam.BetweenFactorConstantBias(B(i), B(i + 1), zero_bias, gtsam.noiseModel.Diagonal.Sigmas(
                np.sqrt(dt[i]) * np.array([cfg.bias_rw_acc] * 3 + [cfg.bias_rw_gyr] * 3))))
            if still[i]:  # zero velocity and no rotation: the gyro's reading is its bias
                graph.add(gtsam.BetweenFactorPose3(X(i), X(i + 1), gtsam.Pose3(), still_noise))
                for j in (i, i + 1):
                    graph.add(gtsam.PriorFactorVector(V(j), np.zeros(3), zupt_noise))
            else:
                graph.add(gtsam.BetweenFactorPose3(X(i), X(i + 1), self._chord(i, pim), chord_noise))
        return graph, values

    def solve(self, covariance: bool = False) -> Trajectory:
        """The reference-point trajectory at the protocol's epochs (linear between the 0.2 s states),
        with, if asked, each state's horizontal position covariance [m^2] (the IMU point's, in the
        navigation frame; interpolated likewise)."""
        t_start = time.perf_counter()
        graph, values = self.build()
        name = f"{self.rec.name}: graph_chassis"
        _check_constrained(graph, values, name, _KEY_ROLES)
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(self.cfg.lm_max_iterations)
        params.setRelativeErrorTol(self.cfg.lm_relative_error_tol)
        try:
            est = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
        except RuntimeError as exc:
            raise _explain(exc, name, _KEY_ROLES) from None
        n = len(self.knots)
        pos = np.array([est.atPose3(X(i)).translation() for i in range(n)])
        rot = [est.atPose3(X(i)).rotation().matrix() for i in range(n)]
        yaw = np.unwrap([np.arctan2(R[1, 0], R[0, 0]) for R in rot])
        if not (np.isfinite(pos).all() and np.isfinite(yaw).all()):
            raise GraphSolveError(f"{name}: non-finite estimate")
        ref = point_to_reference(pos[:, :2], yaw, self.imu.mounting.lever_arm_m)
        self.estimate, self.graph = est, graph
        self.gyro_bias_radps = np.array([est.atConstantBias(B(i)).gyroscope() for i in range(n)])
        # Protocol epochs between (and beyond) the states: linear in time, held at the ends.
        t_out = self.proto.t_s
        xy = np.column_stack([np.interp(t_out, self.t_knot_s, ref[:, j]) for j in (0, 1)])
        cov = None
        if covariance:
            knot_cov = self._position_covariances(graph, est, rot, name)
            cov = np.stack([np.interp(t_out, self.t_knot_s, knot_cov[:, a, b]) for a in (0, 1) for b in (0, 1)],
                           axis=-1).reshape(-1, 2, 2)
        return Trajectory(t_out, xy, np.interp(t_out, self.t_knot_s, yaw), cov_xy_m2=cov,
                          runtime_s=time.perf_counter() - t_start)


    @staticmethod
    def _position_covariances(graph, est, rot, name) -> np.ndarray:
        """(n, 2, 2) horizontal covariance [m^2] of each state's position, navigation frame. QR
        elimination: GTSAM's Cholesky-based Marginals calls these well-posed systems indeterminate
        (the gyro-stiff rotations beside the loose accelerometers, measured on mission l)."""
        try:
            lin = graph.linearize(est)
            tree = lin.eliminateMultifrontal(gtsam.Ordering.ColamdGaussianFactorGraph(lin), gtsam.EliminateQR)
            # Pose3 tangent order is (rotation, translation), the translation in the body frame.
            return np.array([(R @ np.linalg.inv(tree.marginalFactor(X(i), gtsam.EliminateQR).information())[3:, 3:]
                              @ R.T)[:2, :2] for i, R in enumerate(rot)])
        except (RuntimeError, np.linalg.LinAlgError) as exc:
            raise _explain(exc, f"{name} marginals", _KEY_ROLES) from None


def graph_chassis(rec: Recording, proto: Protocol, models: dict) -> Trajectory:
    return ChassisSmoother(rec, proto, models).solve()
