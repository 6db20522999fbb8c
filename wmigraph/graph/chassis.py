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
- zero velocity and no rotation between states inside a detected rest (:mod:`wmigraph.rest`; for
  chassis IMUs alone: every axis of their mean quiet over 0.2 s): there the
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

from wmigraph.errors import WmigraphError
from wmigraph.graph.gnss_factors import with_track_sigmas
from wmigraph.graph.preintegration import INTERVALS_PER_CALL, Preintegrator, imu_params
from wmigraph.graph.smoother import (
    Estimate,
    GraphSolveError,
    _check_constrained,
    _explain,
    isam2_params,
    lm_params,
    qr_bayes_tree,
    qr_marginal,
)
from wmigraph.inertial import (
    cumulative_trapezoid,
    level_body_attitude,
    mean_body_stream,
    same_clock,
)
from wmigraph.protocol import Protocol
from wmigraph.recording import ImuStream, Recording
from wmigraph.rest import rests_of
from wmigraph.trajectory import Trajectory, point_to_reference
from wmigraph.windows import epoch_window_starts

X, V, B = gtsam.symbol_shorthand.X, gtsam.symbol_shorthand.V, gtsam.symbol_shorthand.B
#: Key character -> (what it is, factor families that touch it), for error messages.
_KEY_ROLES = {
    "x": ("chassis IMU pose", "priors/imu/dnet chords/standstill"),
    "v": ("chassis IMU velocity", "priors/imu/standstill"),
    "b": ("chassis IMU bias", "priors/imu"),
}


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
    zupt_sigma_mps: float = 0.002
    zaru_sigma_rad: float = 1e-3  # no rotation between two standstill states
    #: Body x [m] (from the reference point, forward) of the point without lateral velocity. On the
    #: MoRPINet training missions the RTK track's direction follows the gyro heading with a fitted
    #: lever of 0.00-0.03 m (travel - body heading = c + k omega / v): the antenna's point, not the
    #: rear axle (-0.127 m), is the one that does not slip sideways on this 4WD car.
    nhc_point_x_m: float = 0.0
    lm_max_iterations: int = 100
    lm_relative_error_tol: float = 1e-4
    # iSAM2 (solve_incremental): relinearise every 50 updates, rotations past 0.1 rad (positions
    # past 1 m), checking only the cliques an update touches, back-substituting only where the
    # change exceeds 0.1. Measured per update (preintegration included), p50 / p99 [ms] on missions
    # b / i / r (38 / 252 / 680 s): 0.35 / 0.8, 0.76 / 3.2, 2.1 / 15; every 10 updates with full
    # checks (preintegration not timed) 0.35 / 2.5, 2.0 / 67, 7.1 / 236 (r 236 -> 174 with the
    # partial check and wildfire alone); online estimates within 0.8 m PRMSE of each other on i, n, b.
    isam2_relinearize_threshold: float = 0.1
    isam2_relinearize_skip: int = 50
    isam2_partial_relinearization_check: bool = True
    isam2_wildfire_threshold: float = 0.1
    #: D-Net's chords; off: an ordinary INS (states every epoch; with GNSS, a GNSS/INS).
    dnet: bool = True
    #: GNSS fixes of the antenna: ``GPSFactorArm`` at the nearest state (robust; sigma widened by the
    #: distance the vehicle moves between fix and state), the receiver's sigma x ``gnss_sigma_inflate``
    #: (3: a first figure, not yet chosen on training data; the fixes as independent). Fixes without
    #: a sigma take the track's white noise from the fixes up to them (one graph serves both solves).
    gnss: bool = False
    gnss_sigma_inflate: float = 3.0
    gnss_sigma_floor_m: float = 0.01
    gnss_huber_k: float = 1.345

    def to_dict(self) -> dict:
        return asdict(self)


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
    return same_clock(first, chassis)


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
    """One chassis-IMU chain with D-Net chords: ``solve()`` by Levenberg-Marquardt,
    ``solve_incremental()`` by iSAM2 (:class:`IncrementalChassisSmoother`)."""

    def __init__(self, rec: Recording, proto: Protocol, models: dict, cfg: ChassisGraphConfig | None = None):
        self.rec, self.proto, self.cfg = rec, proto, cfg or ChassisGraphConfig()
        if self.cfg.dnet:
            if "dnet" not in models:
                raise WmigraphError("graph_chassis needs a dnet checkpoint in the models folder")
            model, ckpt = models["dnet"]
            tc = ckpt["train_config"]
            streams = _chassis_streams(rec, list(tc["imus"]), self.cfg.imus)
            self.imu = mean_body_stream(streams)
            self.window = int(tc["window"])
            dist, epochs, steps = _dnet_distances(rec, streams, model, self.window, proto.t_s)
            keep = np.concatenate([[True], np.diff(epochs) == steps])
            if not keep.all():  # a gap in the windows: smooth up to it
                cut = int(np.argmin(keep))
                dist, epochs = dist[:cut], epochs[:cut]
            self.dist_m = dist
            self.knots = np.concatenate([epochs, [epochs[-1] + steps]])  # protocol epochs of the states
        else:  # an INS: a state at every epoch the chassis IMU covers
            self.imu = mean_body_stream(_chassis_streams(rec, [], self.cfg.imus))
            inside = (proto.t_s >= self.imu.t_s[0]) & (proto.t_s <= self.imu.t_s[-1])
            self.knots = np.flatnonzero(inside)
            self.dist_m = np.zeros(len(self.knots) - 1)
        self.t_knot_s = proto.t_s[self.knots]
        self.fixes_at = self._fix_states()
        # Sample index bounds of each state interval: [first, end) and [first, end] (once, not a mask
        # over the whole recording per interval).
        self._first = np.searchsorted(self.imu.t_s, self.t_knot_s[:-1], side="left")
        self._end_open = np.searchsorted(self.imu.t_s, self.t_knot_s[1:], side="left")
        self._end_closed = np.searchsorted(self.imu.t_s, self.t_knot_s[1:], side="right")

    def _window_motion(self, i: int):
        """Window i under rolling without side-slip: (IMU chord length [m], its direction in the body
        frame at the window start [rad], the reference point's slip angle [rad])."""
        dt = self.t_knot_s[i + 1] - self.t_knot_s[i]
        rate_z = self.imu.gyr_radps[self._first[i] : self._end_open[i], 2]
        omega = float(rate_z.mean()) if len(rate_z) else 0.0
        x_nhc = self.cfg.nhc_point_x_m
        l_ref, l_imu = 0.0 - x_nhc, self.imu.mounting.lever_arm_m[0] - x_nhc
        # D-Net measures the RTK antenna's (reference point's) distance; the no-slip point's follows.
        along = np.sqrt(max(self.dist_m[i] ** 2 - (l_ref * omega * dt) ** 2, 0.0))
        if along < 1e-4:
            return float(self.dist_m[i]), 0.0, 0.0
        across = l_imu * omega * dt
        return (
            float(np.hypot(along, across)),
            0.5 * omega * dt + np.arctan2(across, along),
            float(np.arctan2(l_ref * omega * dt, along)),
        )

    def _fix_states(self) -> dict[int, list[tuple[int, float]]]:
        """{state: [(fix index, |fix time - state time| [s]), ...]}: each fix at its nearest state."""
        out: dict[int, list] = {}
        if not self.cfg.gnss:
            return out
        if self.rec.gnss is None or not len(self.rec.gnss):
            raise WmigraphError(f"{self.rec.name}: the GNSS-aided chassis graph needs GNSS fixes (gnss.csv)")
        self.fixes = fixes = with_track_sigmas(self.rec.gnss, 1.0, True, self.rec.name)
        t = self.t_knot_s
        for i, tf in enumerate(fixes.t_s):
            if t[0] - 0.1 <= tf <= t[-1] + 0.1:
                j = int(np.argmin(np.abs(t - tf)))
                out.setdefault(j, []).append((i, float(abs(tf - t[j]))))
        return out

    def _gnss_factors(self, j: int, g: gtsam.NonlinearFactorGraph, speed_mps: float) -> None:
        """The fixes nearest state j: the antenna (IMU pose + body lever arm) at the fix."""
        if j not in self.fixes_at:
            return
        cfg, fixes = self.cfg, self.fixes
        lever = fixes.lever_arm_b_m - np.asarray(self.imu.mounting.lever_arm_m, float)
        for i, dt in self.fixes_at[j]:
            sh = np.hypot(max(fixes.sigma_h_m[i] * cfg.gnss_sigma_inflate, cfg.gnss_sigma_floor_m), speed_mps * dt)
            sv = max(fixes.sigma_v_m[i] * cfg.gnss_sigma_inflate, cfg.gnss_sigma_floor_m)
            noise = gtsam.noiseModel.Robust.Create(
                gtsam.noiseModel.mEstimator.Huber.Create(cfg.gnss_huber_k),
                gtsam.noiseModel.Diagonal.Sigmas(np.array([sh, sh, sv])),
            )
            g.add(gtsam.GPSFactorArm(X(j), fixes.pos_n_m[i], lever, noise))

    def _chord(self, i: int, pim) -> gtsam.Pose3:
        """The IMU point's expected motion over window i, in the body frame at its start."""
        d_imu, theta, _ = self._window_motion(i)
        return gtsam.Pose3(pim.deltaRij(), np.array([d_imu * np.cos(theta), d_imu * np.sin(theta), 0.0]))

    def standstill(self) -> np.ndarray:
        """(n-1,) bool: window i lies in one rest that :mod:`wmigraph.rest` detected (both ends)."""
        return rests_of(self.rec).interval_mask(self.t_knot_s)

    def _initial_guess(self):
        """Poses and velocities from the raw gyro heading and D-Net's chords (causal: state i uses
        data up to state i only); tilt from the first half second."""
        imu, t, n = self.imu, self.t_knot_s, len(self.knots)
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
        if not self.cfg.dnet and self.cfg.gnss:
            # An INS has no chords to guess from: the fixes, interpolated (a batch guess, not a factor).
            f = self.rec.gnss
            for i in range(n):
                ant = np.array([np.interp(t[i], f.t_s, f.pos_n_m[:, a]) for a in range(3)])
                R = poses[i].rotation().matrix()
                poses[i] = gtsam.Pose3(poses[i].rotation(), ant - R @ (f.lever_arm_b_m - lever))
        vel = [
            np.array(poses[min(i + 1, n - 1)].translation() - poses[max(i - 1, 0)].translation())
            / (t[min(i + 1, n - 1)] - t[max(i - 1, 0)])
            for i in range(n)
        ]
        return poses, vel

    def _prior_factors(self, pose0, vel0) -> gtsam.NonlinearFactorGraph:
        cfg, g = self.cfg, gtsam.NonlinearFactorGraph()
        g.add(
            gtsam.PriorFactorPose3(
                X(0),
                pose0,
                gtsam.noiseModel.Diagonal.Sigmas(
                    np.array(
                        [
                            cfg.tilt_sigma_rad,
                            cfg.tilt_sigma_rad,
                            cfg.yaw0_sigma_rad,
                            cfg.xy0_sigma_m,
                            cfg.xy0_sigma_m,
                            cfg.z0_sigma_m,
                        ]
                    )
                ),
            )
        )
        g.add(gtsam.PriorFactorVector(V(0), vel0, gtsam.noiseModel.Isotropic.Sigma(3, cfg.velocity0_sigma_mps)))
        g.add(
            gtsam.PriorFactorConstantBias(
                B(0),
                gtsam.imuBias.ConstantBias(),
                gtsam.noiseModel.Diagonal.Sigmas(
                    np.array([cfg.acc_bias_sigma_mps2] * 3 + [cfg.gyro_bias_sigma_radps] * 3)
                ),
            )
        )
        self._gnss_factors(0, g, 0.0)
        return g

    def _interval_factors(self):
        """Yields, per state interval i: (factors between states i and i + 1 (GNSS fixes at state
        i + 1 included), the IMU point's expected motion over it (:meth:`_chord`), or None at a
        standstill or without D-Net, the interval's preintegration, whether it is a standstill)."""
        cfg = self.cfg
        pre = Preintegrator(self.imu, imu_params(cfg.gyro_noise_inflate, cfg.acc_noise_inflate), upsample=1)
        huber = gtsam.noiseModel.mEstimator.Huber.Create(cfg.huber_k)
        chord_noise = gtsam.noiseModel.Robust.Create(
            huber,
            gtsam.noiseModel.Diagonal.Sigmas(
                np.array(
                    [cfg.chord_rotation_sigma_rad] * 3 + [cfg.dnet_sigma_m, cfg.lateral_sigma_m, cfg.vertical_sigma_m]
                )
            ),
        )
        still_noise = gtsam.noiseModel.Diagonal.Sigmas(
            np.array([cfg.zaru_sigma_rad] * 3 + [cfg.zupt_sigma_mps * 0.2] * 3)
        )
        zupt_noise = gtsam.noiseModel.Isotropic.Sigma(3, cfg.zupt_sigma_mps)
        zero_bias = gtsam.imuBias.ConstantBias()
        t, still = self.t_knot_s, self.standstill()
        for i in range(len(self.knots) - 1):
            if i % INTERVALS_PER_CALL == 0:  # the next intervals' preintegration in one batch
                j = min(len(t) - 1, i + INTERVALS_PER_CALL)
                block = pre.intervals(np.column_stack([t[i:j], t[i + 1 : j + 1]]))
            g = gtsam.NonlinearFactorGraph()
            pim = block[i % INTERVALS_PER_CALL]
            g.add(gtsam.ImuFactor(X(i), V(i), X(i + 1), V(i + 1), B(i), pim))
            g.add(
                gtsam.BetweenFactorConstantBias(
                    B(i),
                    B(i + 1),
                    zero_bias,
                    gtsam.noiseModel.Diagonal.Sigmas(
                        np.sqrt(t[i + 1] - t[i]) * np.array([cfg.bias_rw_acc] * 3 + [cfg.bias_rw_gyr] * 3)
                    ),
                )
            )
            chord = None
            if still[i]:  # zero velocity and no rotation: the gyro's reading is its bias
                g.add(gtsam.BetweenFactorPose3(X(i), X(i + 1), gtsam.Pose3(), still_noise))
                for j in (i, i + 1):
                    g.add(gtsam.PriorFactorVector(V(j), np.zeros(3), zupt_noise))
            elif cfg.dnet:
                chord = self._chord(i, pim)
                g.add(gtsam.BetweenFactorPose3(X(i), X(i + 1), chord, chord_noise))
            self._gnss_factors(i + 1, g, float(self.dist_m[i]) / (t[i + 1] - t[i]))
            yield g, chord, pim, bool(still[i])

    def build(self):
        poses, vel = self._initial_guess()
        graph, values = self._prior_factors(poses[0], vel[0]), gtsam.Values()
        for i, (pose, v) in enumerate(zip(poses, vel)):
            values.insert(X(i), pose3=pose)
            values.insert(V(i), v)
            values.insert(B(i), constant_bias=gtsam.imuBias.ConstantBias())
        for g, *_ in self._interval_factors():
            graph.push_back(g)
        return graph, values

    def solve(self, covariance: bool = False) -> Trajectory:
        """The reference-point trajectory at the protocol's epochs (linear between the 0.2 s states),
        with, if asked, each state's horizontal position covariance [m^2] (the IMU point's, in the
        navigation frame; interpolated likewise)."""
        t_start = time.perf_counter()
        graph, values = self.build()
        name = f"{self.rec.name}: graph_chassis"
        _check_constrained(graph, values, name, _KEY_ROLES)
        try:
            est = self._lm(graph, values)
        except RuntimeError as exc:
            raise _explain(exc, name, _KEY_ROLES) from None
        self.graph = graph
        poses = self._take(est, len(self.knots))
        knot_cov = None
        if covariance:
            knot_cov = self._position_covariances(graph, est, [p.rotation().matrix() for p in poses], name)
        return self._trajectory(poses, knot_cov, name, time.perf_counter() - t_start)

    def _lm(self, graph, values) -> gtsam.Values:
        params = lm_params(self.cfg.lm_max_iterations, self.cfg.lm_relative_error_tol)
        return gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()

    def _take(self, est: gtsam.Values, n: int) -> list:
        """Keep a solved estimate of states 0..n-1 (``estimate``, ``gyro_bias_radps``); their poses."""
        self.estimate = est
        self.gyro_bias_radps = np.array([est.atConstantBias(B(i)).gyroscope() for i in range(n)])
        return [est.atPose3(X(i)) for i in range(n)]

    def solve_incremental(self, covariance: bool = False, progress=None) -> tuple[Trajectory, Trajectory, np.ndarray]:
        """iSAM2 over the whole recording (:class:`IncrementalChassisSmoother`, one push per state):
        (each state's estimate when it was added, with, if asked, its horizontal position covariance
        [m^2] then; the final smoothed trajectory; update latencies [s])."""
        t_start = time.perf_counter()
        inc = IncrementalChassisSmoother(self, covariance)
        steps = range(len(self.knots) - 1)
        for i in progress(steps) if progress else steps:
            inc.push(i)
        final = inc.final()
        runtime = time.perf_counter() - t_start
        cov = np.array([e.cov_xy_m2 for e in inc.running_knots]) if covariance else None
        running = self._trajectory(inc.running_poses, cov, inc.name, runtime)
        return running, self._trajectory(final, None, inc.name, runtime), np.array(inc.latency_s)

    def _trajectory(self, poses, knot_cov, name, runtime_s) -> Trajectory:
        """State poses (and position covariances) -> the reference point at the protocol's epochs,
        linear in time between the states and held at the ends."""
        pos = np.array([p.translation() for p in poses])
        yaw = np.unwrap([np.arctan2(R[1, 0], R[0, 0]) for R in (p.rotation().matrix() for p in poses)])
        if not (np.isfinite(pos).all() and np.isfinite(yaw).all()):
            raise GraphSolveError(f"{name}: non-finite estimate")
        ref = point_to_reference(pos[:, :2], yaw, self.imu.mounting.lever_arm_m)
        t_out = self.proto.t_s
        xy = np.column_stack([np.interp(t_out, self.t_knot_s, ref[:, j]) for j in (0, 1)])
        cov = None
        if knot_cov is not None:
            cov = np.stack(
                [np.interp(t_out, self.t_knot_s, knot_cov[:, a, b]) for a in (0, 1) for b in (0, 1)], axis=-1
            ).reshape(-1, 2, 2)
        return Trajectory(t_out, xy, np.interp(t_out, self.t_knot_s, yaw), cov_xy_m2=cov, runtime_s=runtime_s)

    @staticmethod
    def _position_covariances(graph, est, rot, name) -> np.ndarray:
        """(n, 2, 2) horizontal covariance [m^2] of each state's position, navigation frame. QR
        elimination: GTSAM's Cholesky-based Marginals calls these well-posed systems indeterminate
        (the gyro-stiff rotations beside the loose accelerometers, measured on mission l)."""
        try:
            tree = qr_bayes_tree(graph, est)
            # Pose3 tangent order is (rotation, translation), the translation in the body frame.
            return np.array([(R @ qr_marginal(tree, X(i))[3:, 3:] @ R.T)[:2, :2] for i, R in enumerate(rot)])
        except (RuntimeError, np.linalg.LinAlgError) as exc:
            raise _explain(exc, f"{name} marginals", _KEY_ROLES) from None


class IncrementalChassisSmoother:
    """iSAM2 on the chassis graph, one update per 0.2 s state as the data arrives:
    ``push(i)`` adds state interval i (states i -> i + 1) and returns the newest state's
    :class:`~wmigraph.graph.smoother.Estimate` (reference point, heading, and its online position
    covariance when asked). Each new state's guess is the previous estimate moved by the interval's
    chord; nothing later is used. ``final()``: LM on the same factors from iSAM2's last estimate
    (forcing iSAM2 to relinearise still only moves the variables past the thresholds, positions
    past 1 m: it left the test sample's cost 47 % above LM's optimum)."""

    def __init__(self, smoother: ChassisSmoother, covariance: bool = False):
        self.sm, self.cfg, self.covariance = smoother, smoother.cfg, covariance
        self.name = f"{smoother.rec.name}: graph_chassis iSAM2"
        # The two-chain graph's per-type thresholds (poses x, velocities v, biases b: positions
        # relinearise past 1 m, a heading correction moving far positions by metres). QR: the
        # gyro-stiff rotations beside the loose accelerometers are what Cholesky calls indeterminate
        # here (see ChassisSmoother._position_covariances).
        self.isam = gtsam.ISAM2(
            isam2_params(
                self.cfg.isam2_relinearize_threshold,
                self.cfg.isam2_relinearize_skip,
                self.cfg.isam2_partial_relinearization_check,
                self.cfg.isam2_wildfire_threshold,
                qr=True,
            )
        )
        poses, vel = smoother._initial_guess()
        self._first = (smoother._prior_factors(poses[0], vel[0]), poses[0], vel[0])
        self._intervals = smoother._interval_factors()
        self.pose, self.vel, self.bias = poses[0], np.asarray(vel[0], float), gtsam.imuBias.ConstantBias()
        self.i = -1
        self.latency_s: list[float] = []
        self.running_poses: list = [poses[0]]
        self.running_knots: list[Estimate] = []

    def push(self, i: int) -> Estimate:
        if i != self.i + 1 or i >= len(self.sm.knots) - 1:
            raise WmigraphError(
                f"IncrementalChassisSmoother.push: expected interval {self.i + 1} "
                f"(of {len(self.sm.knots) - 1}), got {i}"
            )
        t = self.sm.t_knot_s
        t0 = time.perf_counter()  # the latency includes preintegrating the interval
        g, chord, pim, still = next(self._intervals)
        vals = gtsam.Values()
        if i == 0:
            prior, pose0, vel0 = self._first
            g.push_back(prior)
            vals.insert(X(0), pose3=pose0)
            vals.insert(V(0), vel0)
            vals.insert(B(0), constant_bias=gtsam.imuBias.ConstantBias())
        if still:
            nxt, v_next = self.pose, np.zeros(3)
        elif chord is None:  # an INS: the IMU's own prediction
            pred = pim.predict(gtsam.NavState(self.pose, self.vel), self.bias)
            nxt, v_next = pred.pose(), pred.velocity()
        else:
            nxt = self.pose.compose(chord)
            v_next = (nxt.translation() - self.pose.translation()) / (t[i + 1] - t[i])
        vals.insert(X(i + 1), pose3=nxt)
        vals.insert(V(i + 1), v_next)
        vals.insert(B(i + 1), constant_bias=self.bias)
        try:
            self.isam.update(g, vals)
            self.pose = self.isam.calculateEstimatePose3(X(i + 1))
            self.vel = np.asarray(self.isam.calculateEstimateVector(V(i + 1)))
            self.bias = self.isam.calculateEstimateConstantBias(B(i + 1))
            self.latency_s.append(time.perf_counter() - t0)
            # The newest state sits at the Bayes tree's root: its marginal is cheap.
            for j in [0, 1] if i == 0 else [i + 1]:
                self.running_knots.append(self._estimate(j))
        except RuntimeError as exc:
            raise _explain(exc, f"{self.name} state {i + 1}", _KEY_ROLES) from None
        self.running_poses.append(self.pose)
        self.i = i
        return self.running_knots[-1]

    def _estimate(self, j: int) -> Estimate:
        pose = self.isam.calculateEstimatePose3(X(j))
        R = pose.rotation().matrix()
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        cov = (
            (R @ self.isam.marginalCovariance(X(j))[3:, 3:] @ R.T)[:2, :2]
            if self.covariance
            else np.full((2, 2), np.nan)
        )
        xy = point_to_reference(
            np.asarray(pose.translation())[None, :2], np.array([yaw]), self.sm.imu.mounting.lever_arm_m
        )[0]
        return Estimate(j, float(self.sm.t_knot_s[j]), xy, yaw, cov)

    def final(self) -> list:
        """The smoothed state poses after the last push (LM from iSAM2's estimate)."""
        try:
            est = self.sm._lm(self.isam.getFactorsUnsafe(), self.isam.calculateBestEstimate())
        except RuntimeError as exc:
            raise _explain(exc, f"{self.name} final", _KEY_ROLES) from None
        return self.sm._take(est, self.i + 2)
