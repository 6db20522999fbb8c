"""Exact rigid-body kinematics of wheel-mounted and chassis IMUs on a skid-steer vehicle.

A wheel IMU rotates with its wheel: its attitude is ``R_n_s = R_n_b R_b_w Rz(alpha) R_w_s``, with the
spin angle ``alpha`` integrated from the wheel's rolling rate (hub forward speed over effective
radius, plus skid-steer turn slip and drive slip). Its angular rate is body rate plus spin, seen in
the spinning sensor frame; its specific force holds gravity, the hub's acceleration, and the
tangential and centripetal terms of the sensor's offset from the hub.
Frames as in :mod:`wmigraph.frames`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmigraph.frames import GRAVITY_N_MPS2, R_B_W, rot_z
from wmigraph.sim.motion import CumulativeIntegral, Motion

TURN_RATE_SMOOTHING_RADPS = 0.05


def _matvec(R, v):
    return np.einsum("...ij,...j->...i", R, v)


def _transpose(R):
    return np.swapaxes(R, -1, -2)


@dataclass
class WheelSpec:
    """True (simulated) parameters of one wheel and its IMU.

    lever_arm_b_m: hub position in the body frame. side: +1 left, -1 right. effective_radius_m: true
    rolling radius. effective_track_factor: skid-steer wheel-speed difference in turns relative to a
    rigid body (1 = no turn slip). drive_slip_per_mps2: longitudinal slip ratio per m/s^2 of
    acceleration. turn_slip_per_radps: longitudinal slip ratio per rad/s of yaw rate (skid-steer
    wheels spin faster than the ground moves while they scrub through a turn). R_w_s: sensor-to-wheel rotation (mounting, with tilt error). offset_s_m: sensor
    position relative to the hub in the sensor frame (the radial offset). spin_angle0_rad: spin
    angle at t = 0.
    """

    lever_arm_b_m: np.ndarray
    side: int
    effective_radius_m: float
    effective_track_factor: float
    drive_slip_per_mps2: float
    turn_slip_per_radps: float
    R_w_s: np.ndarray
    offset_s_m: np.ndarray
    spin_angle0_rad: float = 0.0


class WheelKinematics:
    """Ideal (error-free) signals and true poses of one wheel IMU."""

    FD_STEP_S = 1e-4

    def __init__(self, motion: Motion, spec: WheelSpec):
        self.motion, self.spec = motion, spec
        self._spin_angle = CumulativeIntegral(self.spin_rate_radps, -1.0, motion.t_end_s + 1.0)

    def rolling_rate_radps(self, t, state=None):
        """Rolling rate of the wheel about its axle [rad/s], positive when rolling forward."""
        st = state if state is not None else self.motion.state(t)
        spec = self.spec
        v_ref_b = _matvec(_transpose(st.R_n_b), st.vel_n_mps)
        v_hub_fwd = (
            v_ref_b[:, 0]
            - st.omega_b_radps[:, 2] * spec.lever_arm_b_m[1]
            + st.omega_b_radps[:, 1] * spec.lever_arm_b_m[2]
        )
        # Skid-steer: in a turn each side's wheels spin faster/slower than a rigid body would need.
        turn_slip = -(spec.effective_track_factor - 1.0) * st.omega_b_radps[:, 2] * spec.lever_arm_b_m[1]
        # |yaw rate|, smoothed at zero (slip builds up continuously, and the signals stay smooth).
        turn_rate = np.sqrt(st.omega_b_radps[:, 2] ** 2 + TURN_RATE_SMOOTHING_RADPS**2) - TURN_RATE_SMOOTHING_RADPS
        slip = spec.drive_slip_per_mps2 * st.accel_fwd_mps2 + spec.turn_slip_per_radps * turn_rate
        v_roll = (v_hub_fwd + turn_slip) * (1.0 + slip)
        return v_roll / spec.effective_radius_m

    def spin_rate_radps(self, t):
        """d(alpha)/dt about the wheel frame's z axis (outward axle)."""
        return self.spec.side * self.rolling_rate_radps(t)

    def spin_angle_rad(self, t):
        return self.spec.spin_angle0_rad + self._spin_angle(t)

    def hub_position_n_m(self, t):
        st = self.motion.state(t)
        return st.pos_n_m + _matvec(st.R_n_b, np.broadcast_to(self.spec.lever_arm_b_m, st.pos_n_m.shape))

    def R_n_s(self, t, state=None):
        st = state if state is not None else self.motion.state(t)
        R_n_w = st.R_n_b @ R_B_W[self.spec.side] @ rot_z(self.spin_angle_rad(st.t_s))
        return R_n_w @ self.spec.R_w_s

    def sensor_position_n_m(self, t):
        st = self.motion.state(t)
        R_n_s = self.R_n_s(t, st)
        hub = st.pos_n_m + _matvec(st.R_n_b, np.broadcast_to(self.spec.lever_arm_b_m, st.pos_n_m.shape))
        return hub + _matvec(R_n_s, np.broadcast_to(self.spec.offset_s_m, hub.shape))

    def ideal(self, t):
        """Return (specific force [m/s^2], angular rate [rad/s]) in the sensor frame at times ``t``."""
        st = self.motion.state(t)
        spec = self.spec
        n = st.t_s.shape[0]
        omega_n = _matvec(st.R_n_b, st.omega_b_radps)
        omegadot_n = _matvec(st.R_n_b, st.omegadot_b_radps2)
        lever_n = _matvec(st.R_n_b, np.broadcast_to(spec.lever_arm_b_m, (n, 3)))
        acc_hub = st.acc_n_mps2 + np.cross(omegadot_n, lever_n) + np.cross(omega_n, np.cross(omega_n, lever_n))
        roll = self.rolling_rate_radps(st.t_s, st)
        h = self.FD_STEP_S
        roll_dot = (self.rolling_rate_radps(st.t_s + h) - self.rolling_rate_radps(st.t_s - h)) / (2.0 * h)
        y_b_n = st.R_n_b[:, :, 1]
        # Wheel angular velocity = body rate + rolling about the body y axis (whatever the side).
        Omega_n = omega_n + roll[:, None] * y_b_n
        Omegadot_n = omegadot_n + roll_dot[:, None] * y_b_n + roll[:, None] * np.cross(omega_n, y_b_n)
        R_n_s = self.R_n_s(st.t_s, st)
        d_n = _matvec(R_n_s, np.broadcast_to(spec.offset_s_m, (n, 3)))
        acc_sensor = acc_hub + np.cross(Omegadot_n, d_n) + np.cross(Omega_n, np.cross(Omega_n, d_n))
        R_s_n = _transpose(R_n_s)
        return _matvec(R_s_n, acc_sensor - GRAVITY_N_MPS2), _matvec(R_s_n, Omega_n)


@dataclass
class ChassisSpec:
    """True chassis-IMU mounting: lever arm in the body frame, sensor-to-body rotation."""

    lever_arm_b_m: np.ndarray
    R_b_s: np.ndarray


class ChassisKinematics:
    """Ideal signals and true pose of a chassis IMU."""

    def __init__(self, motion: Motion, spec: ChassisSpec):
        self.motion, self.spec = motion, spec

    def ideal(self, t):
        st = self.motion.state(t)
        n = st.t_s.shape[0]
        omega_n = _matvec(st.R_n_b, st.omega_b_radps)
        omegadot_n = _matvec(st.R_n_b, st.omegadot_b_radps2)
        lever_n = _matvec(st.R_n_b, np.broadcast_to(self.spec.lever_arm_b_m, (n, 3)))
        acc = st.acc_n_mps2 + np.cross(omegadot_n, lever_n) + np.cross(omega_n, np.cross(omega_n, lever_n))
        R_s_n = _transpose(st.R_n_b @ self.spec.R_b_s)
        return _matvec(R_s_n, acc - GRAVITY_N_MPS2), _matvec(_transpose(self.spec.R_b_s), st.omega_b_radps)
