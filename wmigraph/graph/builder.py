"""The two-chain factor graph: its inputs per epoch and the factors each epoch adds.

One front and one rear wheel IMU on the same side, states at every ground-truth epoch k (5 Hz):

- per chain: the wheel IMU's ``Pose3`` (keys x/y), velocity (v/u), IMU bias (b/c), the hub position
  ``Point3`` (p/q) and the hub in the sensor frame (h/g: a tight prior at the known radial offset, tied
  to pose and hub by ``ReferenceFrameFactorPoint3Pose3``);
- per vehicle and epoch (a ``Vector2`` key w, random walk): the effective-radius scale ``rho``
  (r_eff / nominal) and the skid-steer over-spin ``slip`` [1 per rad/s of yaw rate].

Factor families (each a :class:`GraphConfig` flag, so an ablation is one flag):

- ``priors``: the first pose levelled from the standstill (heading from the protocol), zero velocity,
  bias from the standstill mean; bias random walk between epochs;
- ``imu``: ``ImuFactor`` from each wheel's own IMU (:mod:`wmigraph.graph.preintegration`). Without it
  the chains are hub points only (no pose, velocity, bias);
- ``nn``: the network's displacement per 0.2 s as ``BetweenFactorPoint3`` on the hubs with a Huber
  kernel, unless it fails the gate against the rolling prediction (``nn_gate_chi2``). The heading-invariant net's wheel-frame displacement is rotated into the nav frame by the
  chassis-gyro heading at the interval's start (as it was trained), its predicted variance alike;
- ``wc``: ``RangeFactor3`` between the two hubs at every epoch (the wheelbase), and a linear tie of
  their heights (the chassis rides within ``level_sigma_rad`` of level: the range alone holds their
  height difference only to second order, which left it two-fold ambiguous);
- ``physics``: the hub rolls: its displacement per interval is the vehicle centre's rolled distance
  (all wheel IMUs' spin x nominal radius, rigid-body corrected), scaled by ``rho`` and reduced by
  ``slip`` x |yaw rate|, along the chassis heading, plus the lever arm's turn about the point that
  does not slide sideways (the centre; an Ackermann car's rear axle, ``GraphConfig.ackermann``); the wheel IMU's velocity
  has no component along the axle, and its forward/vertical components follow from rolling; at
  every rest :mod:`wmigraph.rest` detects, zero velocity and no rotation between rest epochs
  (where the gyro biases become observable; their random walk follows a warm-up drift);
- ``heading``: the axle of each wheel points left of the chassis-gyro heading (``AttitudeFactorPose3``:
  yaw and camber, not the spin angle).

The rolling factors are linear in (hub, hub, rho, slip) and (velocity, rho, slip): they are
``JacobianFactor``s wrapped in ``LinearContainerFactor`` (exact for vector-space keys, and C++: the notes
measure Python ``CustomFactor`` graphs 20x slower). Every direction they use comes from the chassis
gyro, never from the estimate, so batch and incremental solve the same graph.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from functools import cached_property

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, C, G, H, P, Q, U, V, X, Y

from wmigraph.errors import DataError, WmigraphError
from wmigraph.frames import rot_z
from wmigraph.gaps import covered, mean_where_covered
from wmigraph.graph.gnss_factors import (
    ANTENNA,
    HUB_ANTENNA,
    LEVER_X,
    R_ERR,
    SEEN,
    N,
    antenna_weights,
    fix_noise,
    fix_slots,
    with_track_sigmas,
)
from wmigraph.graph.preintegration import INTERVALS_PER_CALL, Preintegrator, imu_params
from wmigraph.heading import chassis_imu, chassis_yaw_at
from wmigraph.inertial import (
    R_b_s,
    cumulative_trapezoid,
    spin_rate_radps,
    wheel_spin_angle0_rad,
    wheel_spin_angles_rad,
)
from wmigraph.predictions import calibration_of, step_predictions
from wmigraph.protocol import Protocol
from wmigraph.recording import Recording
from wmigraph.rest import gyro_bias_radps, gyro_bias_std_radps, rest_specific_force_mps2, rests_of
from wmigraph.trajectory import point_to_reference

#: (pose, velocity, bias, hub, hub-in-sensor) key builders per chain role.
KEYS = {"front": (X, V, B, P, H), "rear": (Y, U, C, Q, G)}
#: The vehicle's [effective-radius scale r_eff / r_nominal, over-spin per rad/s of yaw rate] at
#: epoch k: a slow random walk, not one global key (a key every factor touches makes iSAM2's
#: back-substitution visit the whole tree on every update).
VEHICLE = gtsam.symbol_shorthand.W
FAMILIES = ("priors", "imu", "nn", "wc", "physics", "heading", "gnss")
#: Below this speed [m/s] an Ackermann car's steering angle is taken at this speed (GraphInputs._steer_rad).
STEER_MIN_SPEED_MPS = 0.5
#: Intermediate IMU states inside an epoch interval (fast wheels): pose / velocity keys per chain,
#: index k * MAX_SUBSTEPS + i.
SUB_KEYS = {
    "front": (gtsam.symbol_shorthand.J, gtsam.symbol_shorthand.L),
    "rear": (gtsam.symbol_shorthand.E, gtsam.symbol_shorthand.F),
}
MAX_SUBSTEPS = 16
#: Epochs whose inputs are computed together (vectorised); only the block in use is kept, so memory
#: does not grow with the recording's length.
BLOCK_EPOCHS = INTERVALS_PER_CALL
#: The sensor-to-hub tie: stiff, but not so stiff that iSAM2's Cholesky sees a singular system.
HUB_TIE_SIGMA_M = 1e-3
#: Without the IMU family: the hub's height change per interval (flat ground; horizontal unaffected).
HUB_HEIGHT_STEP_SIGMA_M = 0.01
#: Rows that pick a hub Point3's horizontal (x, y) and vertical (z) parts in a linear factor.
E_XY = np.eye(3)[:2]
E_Z = np.eye(3)[2:]
E_XY.setflags(write=False)
E_Z.setflags(write=False)
#: A wheel IMU state in a gap of its stream: a loose prior at the guess instead of the ImuFactor.
GAP_ROTATION_SIGMA_RAD = 3.0
GAP_POSITION_SIGMA_M = 10.0
#: A network without a calibration (older checkpoints): its predicted variance times this. Chosen on
#: the varied preset's training runs for the paper-trained net: PRMSE 0.47 m at x30, 0.30 at x100,
#: 0.24 at x300, 0.25 without the network.
UNCALIBRATED_VAR_INFLATE = 300.0


@dataclass
class GraphConfig:
    """Factor families (flags) and noise figures; units in the names."""

    priors: bool = True
    imu: bool = True
    nn: bool = True
    wc: bool = True
    physics: bool = True
    heading: bool = True
    # GNSS fixes of the antenna (wmigraph.graph.gnss_factors), and with them a heading state: the
    # vehicle vector grows by [yaw correction of the chassis-gyro heading [rad], residual chassis
    # gyro z bias [rad/s], its z scale-factor error]; every direction the factors use is the gyro
    # heading + the correction's running estimate (online) or previous pass's (batch: passes until
    # it settles), the rolling factors' correction columns first order about it; the radius scale's
    # prior is the tyres' spread (GNSS observes it).
    gnss: bool = False
    # The receiver's sigma x this, and its error as a Gauss-Markov state per fix with this
    # correlation time [s] (0: the fixes as independent), the fix then white at gnss_white_frac of
    # it. Chosen on six training runs of the outages preset (its three and three of another seed;
    # 60 s outages every 180 s, standard fixes; evaluation/gnss_settings.py, table in
    # evaluation/logs/gnss_outages.md): x1 with 60 s, in graph_gnss's configuration (methods._gnss_config),
    # smoothed and online alike. On its three alone the choice was noise (120 s, then 240 s with
    # the sigma x1.5, which the test runs scored 13 % worse).
    gnss_sigma_inflate: float = 1.0
    gnss_correlation_s: float = 60.0
    gnss_white_frac: float = 0.3
    gnss_sigma_floor_m: float = 0.01
    # Where the fixes carry no sigma (NaN): estimated from the track around each fix, or (True, an
    # online graph) from the fixes up to it.
    gnss_sigma_causal: bool = False
    gnss_huber_k: float = 1.345
    gnss_tie_sigma_m: float = 1e-3
    # The antenna's place along the car estimated too (a constant offset along the body x axis from
    # the recording's lever arm, with this prior sigma [m]; 0: the lever arm as stated).
    gnss_lever_x_sigma_m: float = 0.0
    gnss_heading_state: bool = True  # False: GNSS fixes only, the heading left to the chassis gyro
    heading0_sigma_rad: float = 0.02  # the protocol's initial heading
    heading_bias_sigma_radps: float = 0.003  # residual chassis z bias where no rest gives it (else the rests' own)
    heading_arw_radps: float = 3e-4  # chassis gyro angle random walk [rad/sqrt(s)] (DOT: 1.2e-4, x2.5)
    # The residual bias's random walk [rad/s/sqrt(s)]. Chosen on the outages preset's training runs
    # (evaluation/gnss_settings.py, six runs; gnss_calibration.py, six with RTK fixes): 2e-5 / 1e-5 /
    # 5e-6 / 2.5e-6 / 1.25e-6 gave smoothed 0.948 / 0.944 / 0.926 / 0.880 / 0.879 m, online 1.797 /
    # 1.538 / 1.447 / 1.424 / 1.417 m; 2.5e-6 is within 0.5 % of the smallest and is what the DOT's
    # datasheet wander (10 deg/h, 100 s) amounts to over a 10-minute run (sigma sqrt(2 / T)); a
    # smaller one would call the bias steadier than the datasheet does. WID trials: neutral.
    heading_bias_rw: float = 2.5e-6
    heading_scale_sigma: float = 0.01  # chassis gyro z scale-factor error (DOT: up to 1 %)
    heading_scale_rw: float = 1e-6  # [1/sqrt(s)]
    gnss_rho_sigma: float = 0.03  # radius scale prior with GNSS: the tyres' spread, not a calibration
    nn_model: str = "wminet_hi"
    wheels: tuple[str, str] = ("front_left", "rear_left")
    huber_k: float = 1.345
    nn_sigma_m: float = 0.015  # nav-frame WMINet (no predicted variance)
    nn_sigma_floor_m: float = 0.005
    # A network factor's covariance: the calibrated per-step variance (the checkpoint's calibration,
    # fitted on its validation recordings) x the checkpoint's graph inflation (its steps' errors are
    # correlated; chosen by running the graph on those recordings). None: the checkpoint's; a number
    # overrides the inflation. A checkpoint without a calibration: its raw variance x
    # UNCALIBRATED_VAR_INFLATE, the old fixed factor.
    nn_var_inflate: float | None = None
    # The gate on network steps (physics before trust): a step whose squared Mahalanobis distance
    # from the rolling prediction exceeds this is dropped (chi^2, 2 dof: 13.8 is the 99.9 %
    # quantile of a consistent step); 0 turns the gate off. Along track rolling is doubted by the
    # radius scale (the simulator's +-2 % per run, a car's tyre pressure).
    nn_gate_chi2: float = 13.8
    nn_gate_scale_rel: float = 0.03
    wheelbase_sigma_m: float = 0.005
    # The front hub's height above the rear's, over the wheelbase, at 1 sigma (the chassis's pitch,
    # both wheels of the one radius: a grade of about 10 %, what the rolling velocity's vertical sigma
    # already allows at 0.5 m/s; chosen on the varied and wide training runs, 0.03 and 0.3 alike:
    # evaluation/graph_setting.py). The wheelbase's range holds that height difference to second
    # order only: without this tie a 60-minute simulated run's two batch solutions had it at +13 and
    # -13 cm over a 17 cm wheelbase (mirror images; their tracks 2 cm apart). 0: no tie.
    level_sigma_rad: float = 0.1
    heading_sigma_rad: float = 0.02
    rolling_sigma_m: float = 0.001  # per interval, plus rolling_sigma_rel x distance
    rolling_sigma_rel: float = 0.01
    rolling_cross_rel: float = 0.02  # cross-track, x distance (chassis heading error)
    # Prior of the vehicle state at the start: radius scale r_eff / nominal (a calibration, where
    # one exists) and over-spin [1 per rad/s of yaw rate].
    rho_prior: float = 1.0
    slip_prior: float = 0.0
    rho_sigma: float = 0.003  # radius scale prior (see the closing note: looser lets IMU errors in)
    slip_sigma: float = 0.01
    rho_rw: float = 1e-4  # per sqrt(s)
    slip_rw: float = 1e-3  # per sqrt(s)
    # The over-spin grows with |yaw rate| smoothed at zero, sqrt(w^2 + c^2) - c: scrub builds up
    # gradually as a turn tightens. 0: |yaw rate| itself. A vehicle's preset may set it (and the
    # over-spin prior above) for its GNSS graphs, measured on its GNSS training runs
    # (gnss_graph_config; evaluation/vehicle_prior.py).
    over_spin_smoothing_radps: float = 0.0
    lateral_sigma_mps: float = 0.02
    # A front-steered car (its vehicle preset says so): the rear axle does not slide sideways, the
    # body turns about it, and the front wheels steer to roll along their own velocity (the
    # kinematic bicycle model). False: skid steer, the body turns about its centre and no wheel steers.
    ackermann: bool = False
    velocity_sigma_mps: float = 0.05
    zupt_sigma_mps: float = 0.003  # the wheel IMU's velocity at a detected rest
    zaru_sigma_rad: float = 1e-3  # rotation between two epochs of one rest
    zaru_sigma_m: float = 0.003  # translation between two epochs of one rest
    gyro_bias_uncalibrated_sigma_radps: float = 0.07  # first bias prior without any rest (DOT: up to 4 deg/s)
    bias_rw_acc: float = 2e-3
    bias_rw_gyr: float = 1e-3  # absorbs the spin-proportional cross-axis error as speed changes
    gyro_noise_inflate: float = 10.0  # x datasheet density: scale/misalignment errors on a spinning IMU
    acc_noise_inflate: float = 15.0  # measured at the simulator's truth: 5-7 mm/s per 0.2 s
    upsample: int = 2
    max_rotation_per_state_rad: float = 2.5
    lm_max_iterations: int = 100
    # Stop when an iteration gains less than 0.1 %: the last LM iteration otherwise spends as long
    # again failing to gain anything (measured: 3.7 -> 1.8 s on 5 minutes, same estimate).
    lm_relative_error_tol: float = 1e-3
    lm_diagonal_damping: bool = False
    fixed_lag_s: float | None = None  # iSAM2 only: marginalise states older than this
    # Each time's gyro biases from the rests begun by then only (rest.piecewise_bias_radps): what an
    # online run can know, and what the streaming smoother uses; False: from every rest of the
    # recording (a smoother's view; it also knows, between two rests, the second one's bias).
    causal_biases: bool = False
    # Batch: a recording longer than batch_max_s is smoothed in windows of window_s sharing
    # window_overlap_s (wmigraph.graph.windowed: memory bounded by one window and the Bayes nets,
    # forward then backward by back-substitution). Measured on simulated runs with the wheel IMUs'
    # clocks aligned (evaluation/bench_graph.py): 10-minute windows, 30 s shared, end 3.4 mm at most
    # from the whole batch at 20 minutes, 0.69 cm at 60; 120 minutes in 1.65 GB, 2.1 cm from the
    # whole batch there (evaluation/README.md, "Scale").
    batch_max_s: float = 1800.0
    window_s: float = 600.0
    window_overlap_s: float = 30.0
    # Each window's Bayes net is held for the backward pass (about 45 MB a 10-minute window; GTSAM
    # back-substitutes it) while this process's resident memory stays under this [MB], else it
    # goes to disk as arrays (about 1 s a window more to write them and to back-substitute them).
    # Checked with the window's graph still in memory, whose solve peaked about 0.25 GB above: so
    # that a long run stays near 2 GB (the 120-minute bench holds all twelve, peak 1.65 GB).
    window_hold_below_mb: float = 1750.0
    # iSAM2: relinearise every 150 updates (30 s of epochs), rotations past 0.03 rad (positions, velocities: see
    # smoother._threshold_map), checking only the cliques an update touches, and back-substitute only
    # where the change exceeds 0.1 (each update needs the newest states; final() does a full one).
    # Measured at 20 minutes (6001 epochs, 2 cores), p50 / p99: 6.1 / 189 ms with skip 10 and a full
    # check and back-substitution; 2.9 / 44 ms so; the same final estimate (2.0 / 2.1 cm from batch).
    # The partial check alone was slower (15.6 / 331 ms), a 0.1 rotation threshold left the final
    # estimate 12 cm from batch.
    isam2_relinearize_threshold: float = 0.03
    # 150, not 30: chosen on the paper preset's training runs (evaluation/isam2_relinearize.py:
    # running PRMSE the same to 0.1 % for 30, 60, 100, 150); a relinearising update costs ~5x an
    # ordinary one at 20 minutes, and with one every 30 updates they were the latency's p99.
    isam2_relinearize_skip: int = 150
    # QR instead of Cholesky: more robust, slower (p50 4.5 vs 3.2 ms at 5 minutes). None: QR with a
    # fixed lag, Cholesky without: on a simulated 120-minute run the 4 s fixed lag with Cholesky
    # called the system indeterminate at epoch 25,020 (83 minutes in; with a full relinearisation
    # check too), with QR it ran to the end (evaluation/README.md, "Scale"); a robot's loop runs
    # for hours.
    isam2_qr: bool | None = None
    isam2_partial_relinearization_check: bool = True
    isam2_wildfire_threshold: float = 0.1

    def to_dict(self) -> dict:
        d = asdict(self)
        d["wheels"] = list(self.wheels)
        return d

    @classmethod
    def for_recording(cls, rec: Recording, **overrides) -> "GraphConfig":
        """The defaults, then what the recording's vehicle preset sets for its sensors
        (``meta["graph_config"]``, e.g. the WID car's hub-gyro weight), then ``overrides``. Raises
        ``WmigraphError`` naming a field of the recording's that the configuration does not have."""
        return cls(**{**cls._vehicle_section(rec, "graph_config"), **overrides})

    @classmethod
    def for_gnss_recording(cls, rec: Recording, **overrides) -> "GraphConfig":
        """:meth:`for_recording`, then the vehicle's settings for the GNSS graphs only
        (``meta["gnss_graph_config"]``: what GNSS makes observable, as the ROSbot's over-spin
        model measured on its GNSS runs), then the receiver's error correlation time where the
        recording states it (``GnssFixes.error_correlation_s``), then ``overrides``."""
        vehicle = {**cls._vehicle_section(rec, "graph_config"), **cls._vehicle_section(rec, "gnss_graph_config")}
        if rec.gnss is not None and rec.gnss.error_correlation_s is not None:
            vehicle["gnss_correlation_s"] = float(rec.gnss.error_correlation_s)
        return cls(**{**vehicle, **overrides})

    @classmethod
    def _vehicle_section(cls, rec: Recording, section: str) -> dict:
        values = rec.meta.get(section) or {}
        unknown = sorted(set(values) - set(cls.__dataclass_fields__))
        if unknown:
            raise WmigraphError(f"{rec.name}: {section}.{unknown[0]} (meta.json or rig file): not a GraphConfig field")
        return dict(values)

    @classmethod
    def override(cls, text: str) -> dict:
        """A command line's ``FIELD=VALUE`` as ``{field: value}``, typed as the field's default (a
        bool from 1 / true / yes; a field whose default is None takes a float). Raises
        ``WmigraphError`` naming a field the configuration does not have."""
        key, _, value = text.partition("=")
        if key not in cls.__dataclass_fields__:
            raise WmigraphError(f"{text!r}: {key!r} is not a GraphConfig field")
        default = getattr(cls(), key)
        if isinstance(default, bool):
            return {key: value.lower() in ("1", "true", "yes")}
        return {key: type(default)(value) if default is not None else float(value)}

    def without(self, family: str) -> "GraphConfig":
        if family not in FAMILIES:
            raise WmigraphError(f"unknown factor family {family!r}; known: {', '.join(FAMILIES)}")
        d = asdict(self)
        d[family] = False
        return GraphConfig(**d)


@dataclass
class NNStep:
    """A network displacement of the hub over interval ``j -> j + 1``, already in the nav frame [m]."""

    j: int
    mean_n_m: np.ndarray  # (2,)
    cov_n_m2: np.ndarray  # (2, 2)


@dataclass
class ChainEpoch:
    pims: list  # preintegrated sub-intervals of k-1 -> k (empty at k = 0)
    alpha_rad: float  # spin angle guess from gravity's direction in the wheel plane
    gyr_s_radps: np.ndarray  # bias-corrected sensor rate at the epoch
    nn: list  # NNSteps that became available at this epoch
    sub_alpha_rad: list = field(default_factory=list)  # spin-angle guesses at the intermediate states
    gap: bool = False  # the wheel IMU has no data over k-1 -> k: no ImuFactor there (wmigraph.gaps)


@dataclass
class EpochInputs:
    """Everything epoch k adds to the graph; what a robot's loop hands the smoother every 0.2 s."""

    k: int
    t_s: float
    yaw_rad: float  # chassis-gyro heading
    yaw_rate_radps: float
    speed_mps: float  # centre rolling speed from the wheel spins, nominal radius, no slip
    dist_m: float  # centre rolled distance over k-1 -> k (0 at k = 0)
    slip_dist_m: float  # integral of speed x |yaw rate| (turn_rate_radps) over k-1 -> k
    chains: list  # ChainEpoch per chain (front, rear)
    sub_t_s: list = field(default_factory=list)  # times of the intermediate IMU states inside k-1 -> k
    sub_yaw_rad: list = field(default_factory=list)
    at_rest: bool = False  # epoch k lies in a detected rest (wmigraph.rest)
    rest_since_prev: bool = False  # ... and so does k - 1, in the same rest


class Chain:
    """One chain's wheel IMU: its mounting's constants, its gyro bias from the rests, its
    interpolated stream (``pre``)."""

    def __init__(self, role: str, rec: Recording, imu, cfg: GraphConfig, t0_s: float):
        self._mount(role, imu)
        self.bias_s = gyro_bias_radps(rec, imu, cfg.causal_biases)  # (N, 3) at the IMU's samples, from the rests
        # Contiguous per axis: np.interp copies a strided column on every call (O(samples) each).
        self._bias_axes = [np.ascontiguousarray(self.bias_s[:, i]) for i in range(3)]
        self.acc_rest = rest_specific_force_mps2(rec, imu, t0_s)
        self.pre = Preintegrator(imu, imu_params(cfg.gyro_noise_inflate, cfg.acc_noise_inflate), cfg.upsample)

    def _mount(self, role: str, imu) -> None:
        """The constants of the mounting (a streaming chain sets only these, its signals arrive later)."""
        m = imu.mounting
        self.role, self.imu, self.keys = role, imu, KEYS[role]
        self.hub_s = -m.radial_offset_m * m.radial_direction_s()
        self.lever = np.asarray(m.lever_arm_m, float)
        self.left_s = m.side * np.asarray(m.spin_axis_sensor, float)  # body-left axis seen by the sensor
        self.left_unit = gtsam.Unit3(self.left_s)

    def bias_at(self, t) -> np.ndarray:
        """Gyro bias [rad/s, sensor frame] at ``t``: (3,) for a time, (M, 3) for M times."""
        return np.stack([np.interp(t, self.imu.t_s, b) for b in self._bias_axes], axis=-1)

    def bias_guess(self, t: float):
        return gtsam.imuBias.ConstantBias(np.zeros(3), self.bias_at(t))

    def attitude(self, yaw: float, alpha: float) -> np.ndarray:
        m = self.imu.mounting
        return rot_z(yaw) @ m.R_b_w() @ rot_z(alpha) @ m.R_w_s()

    def alpha_at(self, t: np.ndarray, spin: np.ndarray) -> np.ndarray:
        """(M,) spin angles from the accelerometer at M times, spinning at ``spin`` [rad/s]: gravity's
        direction in the wheel plane, after removing the hub offset's centripetal term (drift-free;
        off by forward acceleration / g)."""
        m = self.imu.mounting
        f = self.pre.acc_at(t) + (np.asarray(spin) ** 2)[:, None] * (m.radial_offset_m * m.radial_direction_s())
        return wheel_spin_angles_rad(self.imu, f)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two 3-vectors, the same products and differences without its 50 us of
    argument handling (called per chain and epoch)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


class GraphInputs:
    """Inputs of the two-chain graph for one recording: ``epoch(k)`` gives epoch k's
    :class:`EpochInputs`, ``factors(inp, prev)`` the factors and new initial values."""

    #: No GNSS unless the config asks (class defaults: a subclass may skip ``__init__``).
    heading_state = False
    dpsi_ref: np.ndarray | None = None
    _fixes: dict = {}
    _last_fix: int | None = None
    _antennas: dict = {}
    _block: tuple[int, list] | None = None  # (block index, its EpochInputs): the one in use

    def __init__(self, rec: Recording, proto: Protocol, models: dict, cfg: GraphConfig | None = None):
        self.rec, self.proto, self.cfg = rec, proto, cfg or GraphConfig.for_recording(rec)
        cfg = self.cfg
        self.t = proto.t_s
        self.K = len(self.t)
        self.wheels = wheel_pair(rec, cfg.wheels)
        self.chains = [
            Chain(role, rec, rec.imu(name), cfg, float(self.t[0])) for role, name in zip(("front", "rear"), self.wheels)
        ]
        for ch in self.chains:  # the IMU splines must interpolate, never extrapolate
            slack = 1.5 / ch.imu.rate_hz
            if self.t[0] < ch.imu.t_s[0] - slack or self.t[-1] > ch.imu.t_s[-1] + slack:
                raise DataError(
                    rec.name,
                    f"imu_{ch.imu.name}",
                    f"covers {ch.imu.t_s[0]:.2f}-{ch.imu.t_s[-1]:.2f} s, "
                    f"not the epochs {self.t[0]:.2f}-{self.t[-1]:.2f} s",
                )
        # Heading and yaw rate come from the chassis gyro (a clear error when there is none).
        self.chassis = chassis_imu(rec)
        self.yaw = chassis_yaw_at(rec, self.t, proto.yaw0_rad, cfg.causal_biases)
        self.yaw_rate = np.gradient(self.yaw, self.t)
        self.geometry = rec.geometry
        rests = rests_of(rec)
        self.at_rest = rests.mask(self.t)
        # Epoch k and k - 1 in the same rest (not a stop, a move and another stop between).
        self.same_rest = np.concatenate([[False], rests.interval_mask(self.t)])
        self._centre_rolling()
        self._nn = self._network_steps(models) if cfg.nn else [dict() for _ in self.chains]
        # GNSS: the fixes by the epoch that completes them; with them the heading state.
        self.heading_state = bool(cfg.gnss and cfg.physics and cfg.gnss_heading_state)
        self.heading_bias_sigma_radps = self._heading_bias_sigma() if self.heading_state else None
        #: (K,) yaw corrections [rad] the factors' directions use (a batch's previous pass), else None.
        self.dpsi_ref: np.ndarray | None = None
        self._yaw_ref: dict[int, float] = {}  # epoch -> the heading its factors use [rad]
        self._epochs: dict[int, EpochInputs] = {}
        self._fixes = {}
        if cfg.gnss:
            if rec.gnss is None or not len(rec.gnss):
                raise DataError(rec.name, "gnss.csv", "missing: the GNSS-aided graph needs GNSS fixes")
            # Fixes the file gives no accuracy for: the track's own noise (the white share of the
            # Gauss-Markov model, or all of it with independent fixes); online from the past only.
            white_frac = cfg.gnss_white_frac if cfg.gnss_correlation_s > 0 else 1.0
            self.fixes = with_track_sigmas(rec.gnss, white_frac, cfg.gnss_sigma_causal, rec.name)
            self._fixes = fix_slots(self.t, self.fixes)
            self._antenna_w = antenna_weights(
                self.chains[0].lever, self.chains[1].lever, rec.gnss.lever_arm_b_m, self.geometry.wheelbase_m
            )

    @cached_property
    def _noise(self) -> dict:
        return _constant_noises(self.cfg)

    @property
    def vehicle_dim(self) -> int:
        """The vehicle vector: [radius scale, over-spin], + [yaw correction, chassis z bias, chassis z
        scale error] with GNSS."""
        return 5 if self.heading_state else 2

    # ------------------------------------------------------------ precomputed signals

    def _centre_rolling(self):
        """Centre speed from every wheel IMU: rolling rate x nominal radius, rigid-body corrected for
        the wheel's lever arm (:func:`body_speed_mps`; opposite sides' skid-steer turn slip then
        cancels)."""
        r = self.geometry.wheel_radius_m
        t_imu = self.chassis.t_s
        yaw_rate_imu = np.interp(t_imu, self.t, self.yaw_rate)
        speeds, has = [], []
        for imu in self.rec.wheel_imus.values():
            rate = np.interp(
                t_imu, imu.t_s, spin_rate_radps(imu, gyro_bias_radps(self.rec, imu, self.cfg.causal_biases))
            )
            speeds.append(body_speed_mps(rate * r, yaw_rate_imu, imu.mounting.lever_arm_m, self._steered_turn_x_m))
            has.append(covered(imu, t_imu, t_imu))
        # The wheels with data at each instant (a wheel in a gap is left out); none: bridged by all.
        speed = mean_where_covered(np.array(speeds), np.array(has))
        dist = cumulative_trapezoid(t_imu, speed)
        turn = turn_rate_radps(yaw_rate_imu, self.cfg.over_spin_smoothing_radps)
        slip_dist = cumulative_trapezoid(t_imu, speed * turn)
        self.speed = np.interp(self.t, t_imu, speed)
        self.dist = np.interp(self.t, t_imu, dist)
        self.slip_dist = np.interp(self.t, t_imu, slip_dist)
        self.spin = [np.interp(self.t, ch.imu.t_s, spin_rate_radps(ch.imu, ch.bias_s)) for ch in self.chains]

    def _network_steps(self, models) -> list[dict]:
        """Per chain: {epoch at which it becomes available: [NNStep, ...]}. A window's displacements
        arrive when the window ends (what an online run can know)."""
        kind = self.cfg.nn_model
        if kind not in models:
            raise WmigraphError(f"graph needs a {kind} checkpoint in the models folder")
        model, ckpt = models[kind]
        step_inflate, graph_inflate = self._nn_inflation(ckpt)
        out = []
        for ch in self.chains:
            disp, var, arrival = step_predictions(
                self.rec, ch.imu.name, model, ckpt, self.K, with_arrival=True, causal_bias=self.cfg.causal_biases
            )
            by_epoch: dict[int, list] = {}
            # A step whose predicted mean is not finite never becomes a factor.
            js = np.flatnonzero((arrival >= 0) & np.isfinite(disp).all(axis=1))
            steps = self._nn_steps(ch, js, disp[js], None if var is None else var[js], step_inflate, graph_inflate)
            for j, step in zip(js, steps):
                if step is not None:
                    by_epoch.setdefault(int(arrival[j]), []).append(step)
            gated = sum(step is None for step in steps)
            self.rec.derived.setdefault("gated_steps", {})[(ch.imu.name, kind)] = (gated, len(js))
            out.append(by_epoch)
        return out

    def _nn_steps(
        self, ch: Chain, js: np.ndarray, disp_m: np.ndarray, var_m2: np.ndarray | None, step_inflate, graph_inflate
    ) -> list[NNStep | None]:
        """Network steps ``js`` (M,) of ``ch``'s hub as factors' measurements: the heading-invariant
        net's wheel-frame displacements (M, 2) (variances ``var_m2`` (M, 2)) turned into the nav frame
        by the chassis heading at each step's start; the nav-frame net's (``var_m2`` None) as they
        are. None where the gate drops the step. All M at once: 12,000 steps at 20 minutes took
        0.8 s one by one."""
        cfg = self.cfg
        js = np.asarray(js, int)
        disp_m = np.asarray(disp_m, float).reshape(-1, 2)
        if var_m2 is not None:
            Rz = rot_z(self.yaw[js])[:, :2, :2]
            mean = np.einsum("mij,mj->mi", Rz, disp_m)
            var = np.asarray(var_m2, float).reshape(-1, 2) * step_inflate
            step_cov = np.einsum("mij,mj,mkj->mik", Rz, var, Rz)
            graph_var = np.maximum(var * graph_inflate, cfg.nn_sigma_floor_m**2)
            cov = np.einsum("mij,mj,mkj->mik", Rz, graph_var, Rz)
        else:
            mean = disp_m
            step_cov = cov = np.broadcast_to(
                np.eye(2) * max(cfg.nn_sigma_m, cfg.nn_sigma_floor_m) ** 2, (len(js), 2, 2)
            )
        # The gate tests one step: its own (calibrated) variance, not the graph's inflation for the
        # correlation between steps.
        keep = np.ones(len(js), bool)
        if cfg.nn_gate_chi2 and len(js):
            keep = self._gate_d2(ch, js, mean, step_cov) <= cfg.nn_gate_chi2
        return [NNStep(int(j), mean[m], cov[m]) if keep[m] else None for m, j in enumerate(js)]

    def _nn_inflation(self, ckpt) -> tuple[float, float]:
        """(per-step factor, graph factor) on the variances step_predictions gives: calibrated ones
        as they are and the checkpoint's graph inflation; raw ones x UNCALIBRATED_VAR_INFLATE."""
        cal = calibration_of(ckpt)
        if cal is None:
            return (self.cfg.nn_var_inflate or UNCALIBRATED_VAR_INFLATE), 1.0
        return 1.0, (self.cfg.nn_var_inflate or cal.graph_inflate)

    def _gate_d2(self, ch: Chain, js: np.ndarray, mean_n_m: np.ndarray, cov_n_m2: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distances (M,) of network steps of ``ch``'s hub over intervals ``js``
        (means (M, 2), covariances (M, 2, 2)) from what rolling says (the wheels' centre distance
        along the chassis heading, plus the lever arm's turn), with both uncertainties: the network's
        and rolling's (radius-scale doubt along, heading doubt across). A step beyond
        ``nn_gate_chi2`` disagrees with physics: dropped."""
        cfg = self.cfg
        fwd, rigid, Fm = _rolling_chords(self._roll_lever(ch), self.yaw[js], self.yaw[js + 1])
        d = np.abs(self.dist[js + 1] - self.dist[js])
        pred = fwd * (self.dist[js + 1] - self.dist[js])[:, None] + rigid
        sig = np.stack(
            [cfg.rolling_sigma_m + cfg.nn_gate_scale_rel * d, cfg.rolling_sigma_m + cfg.rolling_cross_rel * d], 1
        )
        S = cov_n_m2 + np.einsum("mij,mj,mkj->mik", Fm, sig**2, Fm)
        r = mean_n_m - pred
        return np.einsum("mi,mi->m", r, np.linalg.solve(S, r[:, :, None])[:, :, 0])

    # ------------------------------------------------------------ per epoch

    def substeps(self, ks: np.ndarray) -> np.ndarray:
        """IMU sub-intervals of the epoch intervals k - 1 -> k (:func:`substeps_for`; 1 at k = 0) at
        the faster wheel's spin at either end: a fast stretch adds states where it is, not to the
        whole recording (``bench_graph.py``'s two-hour recording had 3 on every interval because 75
        of its 36,000 needed them; 1.15 on average now)."""
        ks = np.asarray(ks, int)
        prev = np.maximum(ks - 1, 0)
        # fmax: a NaN spin (no data at that end) leaves the other end's; none at all gives 1.
        spin = np.fmax.reduce([np.fmax(np.abs(s[ks]), np.abs(s[prev])) for s in self.spin], axis=0)
        return substeps_for(self.cfg, spin, self.t[ks] - self.t[prev])

    def epoch(self, k: int) -> EpochInputs:
        """Epoch k's inputs; kept with the heading state (a batch rebuilds its factors each pass and
        the preintegration is the costly part)."""
        if self.heading_state:
            if k not in self._epochs:
                self._epochs[k] = self._epoch(k)
            return self._epochs[k]
        return self._epoch(k)

    def _epoch(self, k: int) -> EpochInputs:
        b = k // BLOCK_EPOCHS
        if self._block is None or self._block[0] != b:
            self._block = (b, self._block_inputs(b * BLOCK_EPOCHS, min(self.K, (b + 1) * BLOCK_EPOCHS)))
        return self._block[1][k - b * BLOCK_EPOCHS]

    def _block_inputs(self, k0: int, k1: int) -> list[EpochInputs]:
        """Epochs k0 .. k1 - 1's inputs, computed together: the splines, biases and spin angles of
        the block in one vectorised call each, the preintegration of its intervals in one batch."""
        cfg = self.cfg
        ks = np.arange(k0, k1)
        t = self.t[ks]
        tp = self.t[np.maximum(ks - 1, 0)]  # interval k - 1 -> k (empty at k = 0)
        # Epoch j's n_j sub-intervals are flat rows first[j] .. first[j + 1] - 1: (start, end) [s].
        n = self.substeps(ks)
        first = np.concatenate([[0], np.cumsum(n)])
        owner = np.repeat(np.arange(len(ks)), n)
        sub = np.arange(first[-1]) - first[owner]
        step = ((t - tp) / n)[owner]
        edges = np.stack([tp[owner] + sub * step, tp[owner] + (sub + 1) * step], 1)
        edges[first[1:] - 1, 1] = t
        sub_t = edges[sub > 0, 0]  # the starts inside the interval: the intermediate states' times
        sub_first = first - np.arange(len(ks) + 1)  # epoch j's intermediate states: sub_first[j] ..
        sub_yaw = np.interp(sub_t, self.t, self.yaw)
        per_chain = []
        for i, ch in enumerate(self.chains):
            gap = (ks > 0) & ~covered(ch.imu, tp, t)
            alpha = ch.alpha_at(t, self.spin[i][ks])
            if k0 == 0:
                alpha[0] = wheel_spin_angle0_rad(ch.imu, ch.acc_rest)
            gyr = ch.pre.gyr_at(t) - ch.bias_at(t)
            spin_sub = np.abs(ch.pre.gyr_at(sub_t) @ ch.imu.mounting.spin_axis_sensor) if len(sub_t) else sub_t
            sub_alpha = ch.alpha_at(sub_t, spin_sub) if len(sub_t) else sub_t
            pims: dict[int, list] = {}
            todo = np.flatnonzero((ks > 0) & ~gap) if cfg.imu else np.zeros(0, int)
            if len(todo):
                rows = np.isin(owner, todo)  # the sub-intervals of the epochs with IMU data, in order
                zero = np.zeros(3)
                bias_prev = np.repeat(ch.bias_at(tp[todo]), n[todo], axis=0)  # each on its interval's start
                biases = [gtsam.imuBias.ConstantBias(zero, b) for b in bias_prev]
                flat = ch.pre.intervals(edges[rows], biases)
                at = np.concatenate([[0], np.cumsum(n[todo])])
                pims = {int(j): flat[at[m] : at[m + 1]] for m, j in enumerate(todo)}
            per_chain.append((gap, alpha, gyr, sub_alpha, pims))
        out = []
        for j, k in enumerate(ks):
            k = int(k)
            chains = [
                ChainEpoch(
                    pims.get(j, []),
                    float(alpha[j]),
                    gyr[j],
                    self._nn[i].get(k, []),
                    [float(a) for a in sub_alpha[sub_first[j] : sub_first[j + 1]]],
                    bool(gap[j]),
                )
                for i, (gap, alpha, gyr, sub_alpha, pims) in enumerate(per_chain)
            ]
            out.append(
                EpochInputs(
                    k,
                    float(t[j]),
                    float(self.yaw[k]),
                    float(self.yaw_rate[k]),
                    float(self.speed[k]),
                    float(self.dist[k] - self.dist[k - 1]) if k > 0 else 0.0,
                    float(self.slip_dist[k] - self.slip_dist[k - 1]) if k > 0 else 0.0,
                    chains,
                    [float(x) for x in sub_t[sub_first[j] : sub_first[j + 1]]],
                    [float(x) for x in sub_yaw[sub_first[j] : sub_first[j + 1]]],
                    bool(self.at_rest[k]),
                    bool(self.same_rest[k]),
                )
            )
        return out

    def has_rest(self) -> bool:
        """Whether the first biases come from a detected rest (else they are uncalibrated): any of the
        recording's, or with causal biases one begun by the first epoch."""
        starts = rests_of(self.rec).intervals_s[:, 0]
        return bool((starts <= self.t[0]).any() if self.cfg.causal_biases else len(starts))

    def _heading_bias_sigma(self) -> float:
        """The heading state's prior on the residual chassis z bias [rad/s]: as uncertain as the
        rests left it at the first epoch (their bins' spread, the random walk to the first epoch),
        or ``heading_bias_sigma_radps`` where no rest informs it. A fixed loose prior let the online
        graph fit the bias to its first seconds of fixes (WID trial 02: 0.09 deg/s where the rests
        and the smoothed graph say 0.005; the outage after it ended 5.0 m off)."""
        imu, cfg = self.chassis, self.cfg
        std_s = gyro_bias_std_radps(self.rec, imu, float(self.t[0]), cfg.heading_bias_rw**2, cfg.causal_biases)
        if std_s is None:
            return cfg.heading_bias_sigma_radps
        R = R_b_s(imu)
        return float(np.sqrt(np.sum(R[2] ** 2 * std_s**2)))

    def hub0(self, ch: Chain) -> np.ndarray:
        xy = point_to_reference(self.proto.xy0_n_m[None], np.array([self.proto.yaw0_rad]), -ch.lever)[0]
        return np.array([xy[0], xy[1], 0.0])

    def factors(self, inp: EpochInputs, prev: dict | None):
        """Factors epoch ``inp.k`` adds and initial values for its new keys. ``prev`` holds the
        previous epoch's estimate per chain: {role: (hub Point3, yaw)}; None at k = 0."""
        cfg, k = self.cfg, inp.k
        g, vals = gtsam.NonlinearFactorGraph(), gtsam.Values()
        guess = {}
        ref = 0.0
        if cfg.physics:
            self._vehicle_factors(g, vals, k, prev)
            guess["vehicle"] = vals.atVector(VEHICLE(k))
            if self.heading_state:
                ref = float(self.dpsi_ref[k]) if self.dpsi_ref is not None else float(guess["vehicle"][2])
        # Every direction the factors use: the gyro heading corrected by the yaw correction's
        # estimate (a batch's previous pass, dpsi_ref, else the running one; 0 without GNSS), about
        # which the rolling factors' yaw-correction columns are the first-order rest.
        yaw_ref = inp.yaw_rad + ref
        if cfg.gnss and cfg.gnss_lever_x_sigma_m > 0:  # the antenna's offset is tied along it (_antenna_key)
            self._yaw_ref[k] = yaw_ref
        F = rot_z(yaw_ref)
        for ch, ce in zip(self.chains, inp.chains):
            kx, kv, kb, kp, kh = ch.keys
            if k == 0:
                hub = self.hub0(ch)
            else:
                p_prev, yaw_prev = prev[ch.role]
                rigid = (rot_z(yaw_ref) - rot_z(yaw_prev)) @ self._roll_lever(ch)
                hub = p_prev + rot_z(0.5 * (yaw_prev + yaw_ref))[:, 0] * inp.dist_m + rigid
                hub[2] = p_prev[2]
            guess[ch.role] = (hub, yaw_ref)
            vals.insert(kp(k), hub)
            if cfg.imu:
                R = ch.attitude(yaw_ref + self._steer_rad(ch, inp), ce.alpha_rad)
                v_roll = (
                    F[:, 0] * (inp.speed_mps - inp.yaw_rate_radps * ch.lever[1])
                    + F[:, 1] * inp.yaw_rate_radps * self._roll_lever(ch)[0]
                )
                lever_v = R @ _cross(ce.gyr_s_radps, -ch.hub_s)  # sensor = hub - R hub_s
                # Named: pybind tries Values.insert's 46 overloads in turn, a ConstantBias is the
                # 44th (57 us a call positional, 18 us named; a Pose3 9 and 5 us).
                vals.insert(kx(k), pose3=gtsam.Pose3(gtsam.Rot3(R), hub - R @ ch.hub_s))
                vals.insert(kv(k), v_roll + lever_v)
                vals.insert(kb(k), constant_bias=ch.bias_guess(inp.t_s))
                vals.insert(kh(k), ch.hub_s)
                tight = self._noise["tie"]
                g.add(gtsam.PriorFactorPoint3(kh(k), ch.hub_s, tight))
                g.add(gtsam.ReferenceFrameFactorPoint3Pose3(kh(k), kx(k), kp(k), tight))
            if k == 0:
                self._first_priors(g, ch, vals, hub)
            elif cfg.imu:
                dt = self.t[k] - self.t[k - 1]
                rw = gtsam.noiseModel.Diagonal.Sigmas(
                    np.sqrt(dt) * np.array([cfg.bias_rw_acc] * 3 + [cfg.bias_rw_gyr] * 3)
                )
                g.add(gtsam.BetweenFactorConstantBias(kb(k - 1), kb(k), gtsam.imuBias.ConstantBias(), rw))
                if ce.gap:
                    # No IMU data: the hub tie, heading and rolling factors hold this state; only the
                    # spin angle is left free, which a loose prior at the guess pins.
                    g.add(
                        gtsam.PriorFactorPose3(
                            kx(k),
                            vals.atPose3(kx(k)),
                            gtsam.noiseModel.Diagonal.Sigmas(
                                np.array([GAP_ROTATION_SIGMA_RAD] * 3 + [GAP_POSITION_SIGMA_M] * 3)
                            ),
                        )
                    )
                else:
                    self._imu_factors(g, vals, ch, ce, inp, prev[ch.role][0], hub, v_roll + lever_v)
            if cfg.heading and cfg.imu:
                self._heading_factor(g, ch, k, yaw_ref + self._steer_rad(ch, inp))
            if cfg.physics:
                if k > 0:
                    self._rolling_displacement(g, ch, inp, prev[ch.role][1], yaw_ref, ref)
                if cfg.imu:
                    self._rolling_velocity(
                        g, ch, inp, F, lever_v, abs(ce.gyr_s_radps @ ch.imu.mounting.spin_axis_sensor), ref
                    )
                    if inp.at_rest:
                        g.add(gtsam.PriorFactorVector(kv(k), np.zeros(3), self._noise["zupt"]))
                    if inp.rest_since_prev:
                        g.add(gtsam.BetweenFactorPose3(kx(k - 1), kx(k), gtsam.Pose3(), self._noise["still"]))
            if cfg.nn:
                for step in ce.nn:
                    cov = np.zeros((3, 3))
                    cov[:2, :2] = step.cov_n_m2
                    cov[2, 2] = 1.0  # vertical: not measured
                    noise = gtsam.noiseModel.Robust.Create(
                        self._noise["huber"], gtsam.noiseModel.Gaussian.Covariance(cov)
                    )
                    g.add(
                        gtsam.BetweenFactorPoint3(
                            kp(step.j), kp(step.j + 1), np.array([step.mean_n_m[0], step.mean_n_m[1], 0.0]), noise
                        )
                    )
        if cfg.wc:
            f, r = self.chains
            g.add(
                gtsam.RangeFactor3(
                    f.keys[3](k),
                    r.keys[3](k),
                    self.geometry.wheelbase_m,
                    self._noise["wheelbase"],
                )
            )
            if cfg.level_sigma_rad > 0:
                sig = self.geometry.wheelbase_m * cfg.level_sigma_rad
                _add_linear(g, [(f.keys[3](k), E_Z), (r.keys[3](k), -E_Z)], np.zeros(1), sqrt_info=np.eye(1) / sig)
        if cfg.gnss:
            if k == 0:  # each build starts the antenna keys and the fixes' Gauss-Markov chain again
                self._last_fix, self._antennas = None, {}
            self._gnss_factors(g, vals, k, guess, prev)
        return g, vals, guess

    def _vehicle_factors(self, g, vals, k: int, prev):
        """The vehicle vector's prior (k = 0) or its random walk k-1 -> k; with the heading state,
        the yaw correction integrates the residual bias and scale error: dpsi_k = dpsi_{k-1} - b_{k-1}
        dt - s_{k-1} (gyro heading change)."""
        cfg = self.cfg
        sig0 = [cfg.rho_sigma, cfg.slip_sigma]
        if self.heading_state:
            sig0 = [
                cfg.gnss_rho_sigma,
                cfg.slip_sigma,
                cfg.heading0_sigma_rad,
                self.heading_bias_sigma_radps,
                cfg.heading_scale_sigma,
            ]
        vehicle0 = np.zeros(self.vehicle_dim)
        vehicle0[:2] = [cfg.rho_prior, cfg.slip_prior]
        vals.insert(VEHICLE(k), vehicle0 if k == 0 else prev["vehicle"])
        if k == 0:
            g.add(gtsam.PriorFactorVector(VEHICLE(0), vehicle0, gtsam.noiseModel.Diagonal.Sigmas(np.array(sig0))))
            return
        dt = self.t[k] - self.t[k - 1]
        rw = np.sqrt(dt) * np.array([cfg.rho_rw, cfg.slip_rw])
        if not self.heading_state:
            g.add(
                gtsam.BetweenFactorVector(VEHICLE(k - 1), VEHICLE(k), np.zeros(2), gtsam.noiseModel.Diagonal.Sigmas(rw))
            )
            return
        Phi = np.eye(5)
        Phi[2, 3] = -dt
        Phi[2, 4] = -(self.yaw[k] - self.yaw[k - 1])
        sig = np.concatenate(
            [rw, np.sqrt(dt) * np.array([cfg.heading_arw_radps, cfg.heading_bias_rw, cfg.heading_scale_rw])]
        )
        _add_linear(g, [(VEHICLE(k), np.eye(5)), (VEHICLE(k - 1), -Phi)], np.zeros(5), np.diag(sig**2))

    def _gnss_factors(self, g, vals, k: int, guess, prev):
        """The fixes epoch k completes. The antenna at an epoch is a ``Point2`` key (a) tied to its
        two hubs; a fix between epochs a key (n) tied to the two antennas; with the Gauss-Markov
        error, the receiver's view (m) = antenna + error (r). The robust prior at the fix goes on
        the last of these. Every tie is an exact linear factor of at most three keys (the most
        GTSAM's Python JacobianFactor takes)."""
        cfg, fixes = self.cfg, self.fixes
        tie = np.eye(2) * cfg.gnss_tie_sigma_m**2
        tau = cfg.gnss_correlation_s
        for slot in self._fixes.get(k, []):
            at = self._antenna_key(g, vals, slot.k0, k, guess, prev)
            if slot.f > 0:
                nxt = self._antenna_key(g, vals, slot.k0 + 1, k, guess, prev)
                guess_n = (1 - slot.f) * self._antennas[slot.k0] + slot.f * self._antennas[slot.k0 + 1]
                vals.insert(N(slot.i), guess_n)
                _add_linear(
                    g,
                    [(N(slot.i), np.eye(2)), (at, -(1 - slot.f) * np.eye(2)), (nxt, -slot.f * np.eye(2))],
                    np.zeros(2),
                    tie,
                )
                at, at_guess = N(slot.i), guess_n
            else:
                at_guess = self._antennas[slot.k0]
            inflate = cfg.gnss_sigma_inflate
            if tau > 0:  # fix = antenna + e_i + white, e a Gauss-Markov process
                sigma = max(float(fixes.sigma_h_m[slot.i]) * inflate, cfg.gnss_sigma_floor_m)
                vals.insert(R_ERR(slot.i), np.zeros(2))
                if self._last_fix is None:
                    g.add(
                        gtsam.PriorFactorPoint2(R_ERR(slot.i), np.zeros(2), gtsam.noiseModel.Isotropic.Sigma(2, sigma))
                    )
                else:
                    phi = float(np.exp(-(fixes.t_s[slot.i] - fixes.t_s[self._last_fix]) / tau))
                    _add_linear(
                        g,
                        [(R_ERR(slot.i), np.eye(2)), (R_ERR(self._last_fix), -phi * np.eye(2))],
                        np.zeros(2),
                        np.eye(2) * max(sigma**2 * (1 - phi * phi), 1e-8),
                    )
                self._last_fix = slot.i
                vals.insert(SEEN(slot.i), at_guess)
                _add_linear(
                    g, [(SEEN(slot.i), np.eye(2)), (at, -np.eye(2)), (R_ERR(slot.i), -np.eye(2))], np.zeros(2), tie
                )
                at = SEEN(slot.i)
                inflate *= cfg.gnss_white_frac
            g.add(
                gtsam.PriorFactorPoint2(
                    at,
                    fixes.pos_n_m[slot.i, :2],
                    fix_noise(fixes, slot.i, inflate, cfg.gnss_sigma_floor_m, cfg.gnss_huber_k),
                )
            )

    def _antenna_key(self, g, vals, kk: int, k: int, guess, prev) -> int:
        """The antenna key of epoch kk (k or k - 1), added with its tie to the hubs when first needed
        (``self._antennas``: epoch -> its initial guess)."""
        key = ANTENNA(kk)
        if kk in self._antennas:
            return key
        terms, ant = [(key, np.eye(2))], np.zeros(2)
        for ch, W in zip(self.chains, self._antenna_w):
            hub = guess[ch.role][0] if kk == k else prev[ch.role][0]
            terms.append((ch.keys[3](kk), -W @ E_XY))
            ant += W @ np.asarray(hub)[:2]
        tie = np.eye(2) * self.cfg.gnss_tie_sigma_m**2
        lever_sigma = self.cfg.gnss_lever_x_sigma_m
        if lever_sigma > 0:  # the hubs' map gives the hubs' antenna, the antenna is offset from it
            terms[0] = (HUB_ANTENNA(kk), np.eye(2))
            vals.insert(HUB_ANTENNA(kk), ant)
        _add_linear(g, terms, np.zeros(2), tie)
        vals.insert(key, ant)
        if lever_sigma > 0:
            if not self._antennas:  # the offset, one key for the whole run
                vals.insert(LEVER_X, np.zeros(1))
                g.add(gtsam.PriorFactorVector(LEVER_X, np.zeros(1), gtsam.noiseModel.Isotropic.Sigma(1, lever_sigma)))
            # antenna = the hubs' antenna + x offset along the heading the epoch's factors use (a
            # linear tie of three keys; first order in the heading, as the rolling factors are).
            yaw = self._yaw_ref[kk]
            d = np.array([[np.cos(yaw)], [np.sin(yaw)]])
            _add_linear(g, [(key, np.eye(2)), (HUB_ANTENNA(kk), -np.eye(2)), (LEVER_X, -d)], np.zeros(2), tie)
        self._antennas[kk] = ant
        return key

    def _imu_factors(self, g, vals, ch: Chain, ce: ChainEpoch, inp: EpochInputs, hub_prev, hub, v_guess):
        """ImuFactors k-1 -> k through the intermediate states (if any), all on bias k-1. Intermediate
        guesses: attitude from the chassis heading and gravity, position between the hub guesses."""
        kx, kv, kb = ch.keys[:3]
        sx, sv = SUB_KEYS[ch.role]
        k = inp.k
        chain = [(kx(k - 1), kv(k - 1))]
        for i, (ts, yaw, alpha) in enumerate(zip(inp.sub_t_s, inp.sub_yaw_rad, ce.sub_alpha_rad), start=1):
            key = k * MAX_SUBSTEPS + i
            f = (ts - self.t[k - 1]) / (inp.t_s - self.t[k - 1])
            R = ch.attitude(yaw, alpha)
            vals.insert(sx(key), pose3=gtsam.Pose3(gtsam.Rot3(R), (1 - f) * hub_prev + f * hub - R @ ch.hub_s))
            vals.insert(sv(key), v_guess)
            chain.append((sx(key), sv(key)))
        chain.append((kx(k), kv(k)))
        for (x0, v0), (x1, v1), pim in zip(chain[:-1], chain[1:], ce.pims):
            g.add(gtsam.ImuFactor(x0, v0, x1, v1, kb(k - 1), pim))

    def _first_priors(self, g, ch: Chain, vals, hub):
        kx, kv, kb, kp, _ = ch.keys
        if self.cfg.imu:
            sig = [0.02, 0.02, 0.02, 0.01, 0.01, 0.01] if self.cfg.priors else [1.0] * 6
            g.add(gtsam.PriorFactorPose3(kx(0), vals.atPose3(kx(0)), gtsam.noiseModel.Diagonal.Sigmas(np.array(sig))))
            if self.cfg.priors:
                g.add(gtsam.PriorFactorVector(kv(0), vals.atVector(kv(0)), gtsam.noiseModel.Isotropic.Sigma(3, 0.01)))
                # Gyro bias: known to the rests' noise where the recording has a rest, else only to
                # the turn-on spread (the guess is zero then).
                gyr_sig = 0.005 if self.has_rest() else self.cfg.gyro_bias_uncalibrated_sigma_radps
                g.add(
                    gtsam.PriorFactorConstantBias(
                        kb(0),
                        ch.bias_guess(self.t[0]),
                        gtsam.noiseModel.Diagonal.Sigmas(np.array([0.1, 0.1, 0.1] + [gyr_sig] * 3)),
                    )
                )
            else:  # the first velocity and bias still need an anchor (the notes: never leave them free)
                g.add(gtsam.PriorFactorVector(kv(0), vals.atVector(kv(0)), gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
                g.add(
                    gtsam.PriorFactorConstantBias(
                        kb(0), ch.bias_guess(self.t[0]), gtsam.noiseModel.Isotropic.Sigma(6, 1.0)
                    )
                )
        else:
            sig = 0.01 if self.cfg.priors else 1.0
            g.add(gtsam.PriorFactorPoint3(kp(0), hub, gtsam.noiseModel.Isotropic.Sigma(3, sig)))

    @property
    def _turn_x_m(self) -> float:
        """Body x [m] of the point the body turns about: the reference point, or an Ackermann car's
        rear axle (the rear chain's hub x)."""
        return float(self.chains[1].lever[0]) if self.cfg.ackermann else 0.0

    @property
    def _steered_turn_x_m(self) -> float | None:
        """:func:`body_speed_mps`'s ``turn_x_m``: the rear axle's x for an Ackermann car, else None."""
        return self._turn_x_m if self.cfg.ackermann else None

    def _roll_lever(self, ch: Chain) -> np.ndarray:
        """The chain's hub from the point the body turns about (body FLU) [m]."""
        return ch.lever - np.array([self._turn_x_m, 0.0, 0.0])

    def _steer_rad(self, ch: Chain, inp: EpochInputs) -> float:
        """The wheel's steering angle [rad]: an Ackermann car's front wheel lies along its hub's
        velocity (x from the rear axle times the yaw rate, across; the speed along: forward or
        reversing, the same wheel plane), else 0. Below STEER_MIN_SPEED_MPS the curvature from yaw
        rate / speed is noise: the speed is held there (its sign kept)."""
        if not (self.cfg.ackermann and ch.role == "front"):
            return 0.0
        lever = self._roll_lever(ch)
        along = inp.speed_mps - inp.yaw_rate_radps * lever[1]
        along = np.copysign(max(abs(along), STEER_MIN_SPEED_MPS), along)
        return float(np.arctan(inp.yaw_rate_radps * lever[0] / along))

    def _heading_factor(self, g, ch: Chain, k: int, yaw: float):
        left_n = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
        g.add(gtsam.AttitudeFactorPose3(ch.keys[0](k), gtsam.Unit3(left_n), self._noise["heading"], ch.left_unit))

    def _rolling_displacement(self, g, ch: Chain, inp: EpochInputs, yaw_prev: float, yaw: float, ref: float = 0.0):
        """hub_k - hub_{k-1} = fwd_mid (rho D - slip E) + (R(yaw_k) - R(yaw_{k-1})) lever   (x, y);
        with the heading state, + J step (dpsi - ref): the headings are the gyro's + ref."""
        cfg, k = self.cfg, inp.k
        fwd, rigid, Fm = _rolling_chord(self._roll_lever(ch), yaw_prev, yaw)
        sig_along = cfg.rolling_sigma_m + cfg.rolling_sigma_rel * abs(inp.dist_m)
        sig_cross = cfg.rolling_sigma_m + cfg.rolling_cross_rel * abs(inp.dist_m)
        A_w = -np.column_stack([fwd * inp.dist_m, -fwd * inp.slip_dist_m])
        b = rigid
        if self.heading_state:  # a yaw correction turns the step: + (dpsi - ref) J step (first order)
            step = fwd * inp.dist_m + rigid
            col = -np.array([-step[1], step[0]])
            A_w = np.column_stack([A_w, col, np.zeros((2, 2))])
            b = rigid + col * ref
        kp = ch.keys[3]
        # cov = Fm diag(sig^2) Fm^T with Fm orthonormal: diag(1 / sig) Fm^T whitens it.
        W = Fm.T / np.array([[sig_along], [sig_cross]])
        _add_linear(g, [(kp(k), E_XY), (kp(k - 1), -E_XY), (VEHICLE(k), A_w)], b, sqrt_info=W)
        if not cfg.imu:  # hub points only: nothing else holds their height (iSAM2 would call it indeterminate)
            _add_linear(
                g, [(kp(k), E_Z), (kp(k - 1), -E_Z)], np.zeros(1), sqrt_info=np.eye(1) / HUB_HEIGHT_STEP_SIGMA_M
            )

    def _rolling_velocity(self, g, ch: Chain, inp: EpochInputs, F, lever_v, spin_radps: float, ref: float = 0.0):
        """The wheel IMU's velocity: rolling forward, nothing along the axle, vertical from rolling
        only through the hub offset's lever-arm term (whose spin-angle guess may be off: widened)."""
        cfg = self.cfg
        lever = self._roll_lever(ch)
        b = np.array([-inp.yaw_rate_radps * lever[1], inp.yaw_rate_radps * lever[0], 0.0]) + F.T @ lever_v
        turn = float(turn_rate_radps(inp.yaw_rate_radps, cfg.over_spin_smoothing_radps))  # as slip_dist_m's
        A_w = -np.array([[inp.speed_mps, -inp.speed_mps * turn], [0.0, 0.0], [0.0, 0.0]])
        if self.heading_state:
            # F(yaw + d)^T v = F^T v - d Jz F^T v (first order at the rolling guess, F at the gyro
            # heading + ref, d = dpsi - ref): the left-hand side gains -Jz v_b (dpsi - ref).
            v_b = np.array([inp.speed_mps, 0.0, 0.0]) + b
            col = np.array([v_b[1], -v_b[0], 0.0])
            A_w = np.column_stack([A_w, col, np.zeros((3, 2))])
            b = b + col * ref
        lever_sig = 0.2 * spin_radps * ch.imu.mounting.radial_offset_m  # 0.2 rad of spin-angle doubt
        sig = np.array(
            [
                cfg.velocity_sigma_mps + cfg.rolling_sigma_rel * abs(inp.speed_mps) + lever_sig,
                cfg.lateral_sigma_mps,
                cfg.velocity_sigma_mps + lever_sig,
            ]
        )
        _add_linear(g, [(ch.keys[1](inp.k), F.T), (VEHICLE(inp.k), A_w)], b, sqrt_info=np.diag(1.0 / sig))


def body_speed_mps(rolling_mps, yaw_rate_radps, lever_m, turn_x_m: float | None = None):
    """The body's forward speed [m/s] from one wheel's rolling speed (spin x radius), the wheel at
    body ``lever_m`` (from the reference point). ``turn_x_m`` None (skid steer): the wheel rolls at
    the body's forward speed there, v - yaw_rate y. Else (Ackermann) the body turns about (turn_x, 0),
    the wheel moves at (v - yaw_rate y, yaw_rate (x - turn_x)) and rolls at that velocity's magnitude
    (a steered wheel; 0 across on the rear axle). Arrays or scalars; the across part is held at the
    rolling speed where it would exceed it (a spin-rate outlier)."""
    roll = np.asarray(rolling_mps, float)
    along = roll
    if turn_x_m is not None:
        across = np.asarray(yaw_rate_radps) * (float(lever_m[0]) - turn_x_m)
        along = np.sign(roll) * np.sqrt(np.maximum(roll * roll - across * across, 0.0))
    return along + np.asarray(yaw_rate_radps) * float(lever_m[1])


def turn_rate_radps(yaw_rate_radps, smoothing_radps: float = 0.0):
    """The over-spin's regressor [rad/s]: |yaw rate|, smoothed at zero by ``smoothing_radps``
    (sqrt(w^2 + c^2) - c; 0: |w| exactly)."""
    w = np.asarray(yaw_rate_radps, float)
    if smoothing_radps <= 0.0:
        return np.abs(w)
    return np.sqrt(w * w + smoothing_radps**2) - smoothing_radps


def substeps_for(cfg: GraphConfig, spin_radps, dt_s):
    """IMU sub-intervals per epoch interval of ``dt_s`` for a wheel spinning at up to ``spin_radps``
    (scalars, or arrays of intervals):
    GTSAM's tangent-space preintegration degrades as one interval's rotation grows (the notes: 0.02
    deg at 2 rad, 0.9 deg at 5.6 rad), so a fast wheel gets intermediate pose/velocity states, each
    spanning at most ``max_rotation_per_state_rad``."""
    rot = np.nan_to_num(np.asarray(spin_radps, float) * dt_s, nan=0.0)  # NaN: unknown, 1
    n = np.clip(np.ceil(rot / cfg.max_rotation_per_state_rad), 1, MAX_SUBSTEPS).astype(int)
    if not cfg.imu:
        n = np.ones_like(n)
    return int(n) if n.ndim == 0 else n


def _rolling_chord(lever_b_m: np.ndarray, yaw0_rad: float, yaw1_rad: float):
    """A rolling hub's step geometry over one interval (x, y): the forward direction at the mean
    heading, the lever arm's turn ``(R(yaw1) - R(yaw0)) lever``, and the (forward, left) axes as
    columns (to place along- and cross-track uncertainty)."""
    fwd = rot_z(0.5 * (yaw0_rad + yaw1_rad))[:2, 0]
    rigid = ((rot_z(yaw1_rad) - rot_z(yaw0_rad)) @ lever_b_m)[:2]
    return fwd, rigid, np.column_stack([fwd, [-fwd[1], fwd[0]]])


def _rolling_chords(lever_b_m: np.ndarray, yaw0_rad: np.ndarray, yaw1_rad: np.ndarray):
    """:func:`_rolling_chord` of M intervals at once: (M, 2), (M, 2), (M, 2, 2)."""
    mid = 0.5 * (yaw0_rad + yaw1_rad)
    fwd = np.stack([np.cos(mid), np.sin(mid)], 1)
    rigid = ((rot_z(yaw1_rad) - rot_z(yaw0_rad)) @ lever_b_m)[:, :2]
    return fwd, rigid, np.stack([fwd, np.stack([-fwd[:, 1], fwd[:, 0]], 1)], 2)


def _add_linear(g, terms, b, cov=None, sqrt_info=None):
    """Add sum_i A_i x_i = b with covariance ``cov`` as an exact linear factor on vector keys
    (pre-whitened: Python's JacobianFactor takes a diagonal noise model only). ``sqrt_info``: a
    whitening L with L^T L = cov^-1 where the caller has one (a diagonal, a rotated diagonal) in
    place of ``cov``."""
    L = np.linalg.cholesky(np.linalg.inv(cov)).T if sqrt_info is None else sqrt_info  # L^T L = cov^-1
    args = []
    for key, A in terms:
        args += [key, L @ A]
    jf = gtsam.JacobianFactor(*args, L @ b, gtsam.noiseModel.Unit.Create(len(b)))
    lin = gtsam.Values()
    for key, A in terms:
        lin.insert(key, np.zeros(A.shape[1]))
    g.add(gtsam.LinearContainerFactor(jf, lin))


def _constant_noises(cfg: GraphConfig) -> dict:
    """The noise models every epoch shares, made once (a GTSAM noise model costs microseconds to
    build, and the graph adds several per epoch)."""
    return {
        "tie": gtsam.noiseModel.Isotropic.Sigma(3, HUB_TIE_SIGMA_M),
        "zupt": gtsam.noiseModel.Isotropic.Sigma(3, cfg.zupt_sigma_mps),
        "still": gtsam.noiseModel.Diagonal.Sigmas(np.array([cfg.zaru_sigma_rad] * 3 + [cfg.zaru_sigma_m] * 3)),
        "huber": gtsam.noiseModel.mEstimator.Huber.Create(cfg.huber_k),
        "wheelbase": gtsam.noiseModel.Isotropic.Sigma(1, cfg.wheelbase_sigma_m),
        "heading": gtsam.noiseModel.Isotropic.Sigma(2, cfg.heading_sigma_rad),
    }


def wheel_pair(rec: Recording, wanted: tuple[str, str]) -> tuple[str, str]:
    """The (front, rear) wheel IMUs the two chains run on: ``wanted`` when the recording has both,
    else the first side that has its front and rear (a trial without the left wheels' DOTs runs
    on the right pair); a clear error when no side has both."""
    if all(w in rec.imus for w in wanted):
        return tuple(wanted)
    for side in ("left", "right"):
        pair = (f"front_{side}", f"rear_{side}")
        if all(w in rec.imus for w in pair):
            return pair
    raise DataError(rec.name, "imus", f"graph needs a front and a rear wheel IMU on one side; has {sorted(rec.imus)}")
