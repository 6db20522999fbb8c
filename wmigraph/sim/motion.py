"""Smooth vehicle motion for the simulator: speed profile, heading path, ground roughness.

Everything a sensor needs (attitude, body rates, accelerations) is evaluated in closed form at any
time, so the simulated IMUs follow exact rigid-body kinematics; only the horizontal position (the
integral of a velocity with sideslip) and the wheel spin angles are integrated numerically, by
composite Simpson on a fine grid with cubic-Hermite evaluation in between (error far below 1 um).
Frames: navigation ENU z-up, body FLU (see :mod:`wmigraph.frames`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmigraph.frames import rot_x, rot_y, rot_z

GRID_DT_S = 2e-3


def smootherstep(u):
    """Quintic smootherstep on [0, 1] and its first two derivatives (C2 at both ends)."""
    u = np.clip(u, 0.0, 1.0)
    f = u**3 * (10.0 + u * (-15.0 + 6.0 * u))
    df = 30.0 * u**2 * (1.0 - u) ** 2
    ddf = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return f, df, ddf


def smootherstep_integral(u):
    """Integral of smootherstep from 0 to ``u`` (0.5 at ``u = 1``)."""
    u = np.clip(u, 0.0, 1.0)
    return u**4 * (2.5 + u * (-3.0 + u))


class SpeedProfile:
    """Forward speed v(t) [m/s]: constant levels joined by smootherstep transitions.

    ``levels``: list of (duration_s, speed_mps) holds; ``transition_s``: duration of each change.
    Time 0 to ``levels[0]`` is the first hold; typically a standstill (speed 0).
    """

    def __init__(self, levels: list[tuple[float, float]], transition_s: float):
        self.segments = []  # (t0, t1, v0, v1, s0)
        t, s = 0.0, 0.0
        for i, (dur, v) in enumerate(levels):
            if i > 0:
                v_prev = levels[i - 1][1]
                self.segments.append((t, t + transition_s, v_prev, v, s))
                s += transition_s * 0.5 * (v_prev + v)
                t += transition_s
            self.segments.append((t, t + dur, v, v, s))
            s += dur * v
            t += dur
        self.t_end_s = t
        self.distance_m = s
        self._t0 = np.array([seg[0] for seg in self.segments])

    def evaluate(self, t):
        """Return speed [m/s], acceleration [m/s^2], jerk [m/s^3] and distance s(t) [m]."""
        t = np.asarray(t, dtype=float)
        idx = np.clip(np.searchsorted(self._t0, t, side="right") - 1, 0, len(self.segments) - 1)
        seg = np.array(self.segments)[idx]
        t0, t1, v0, v1, s0 = seg.T
        dur = np.maximum(t1 - t0, 1e-12)
        tau = np.clip(t - t0, 0.0, None)
        u = tau / dur
        f, df, ddf = smootherstep(u)
        dv = v1 - v0
        v = v0 + dv * f
        a = np.where(u < 1.0, dv * df / dur, 0.0)
        j = np.where(u < 1.0, dv * ddf / dur**2, 0.0)
        # Beyond the last segment the last speed holds.
        over = np.maximum(tau - dur, 0.0)
        s = s0 + v0 * np.minimum(tau, dur) + dv * dur * smootherstep_integral(u) + v1 * over
        return v, a, j, s


@dataclass(frozen=True)
class LegPiece:
    """A leg of mean heading ``heading_rad`` with an optional slalom (snake) on top.

    The slalom swings the heading by ``swing_rad`` with spatial period ``wavelength_m``; its envelope
    rises and falls over half a wavelength so that curvature stays continuous.
    """

    length_m: float
    heading_rad: float
    swing_rad: float = 0.0
    wavelength_m: float = 1.0

    def heading(self, u):
        k = 2.0 * np.pi / self.wavelength_m
        g, dg, ddg = (
            self.swing_rad * np.sin(k * u),
            self.swing_rad * k * np.cos(k * u),
            -self.swing_rad * k * k * np.sin(k * u),
        )
        ramp = max(min(0.5 * self.wavelength_m, 0.5 * self.length_m), 1e-6)
        f_in, df_in, ddf_in = smootherstep(u / ramp)
        f_out, df_out, ddf_out = smootherstep((self.length_m - u) / ramp)
        w = f_in * f_out
        dw = df_in / ramp * f_out - f_in * df_out / ramp
        ddw = ddf_in / ramp**2 * f_out - 2.0 * df_in * df_out / ramp**2 + f_in * ddf_out / ramp**2
        return self.heading_rad + g * w, dg * w + g * dw, ddg * w + 2.0 * dg * dw + g * ddw

    @property
    def end_heading_rad(self) -> float:
        return self.heading_rad


@dataclass(frozen=True)
class TurnPiece:
    """A smooth heading change of ``delta_rad`` over ``length_m`` (U-turns, arcs, circles)."""

    length_m: float
    heading_rad: float
    delta_rad: float

    def heading(self, u):
        f, df, ddf = smootherstep(u / self.length_m)
        return (
            self.heading_rad + self.delta_rad * f,
            self.delta_rad * df / self.length_m,
            self.delta_rad * ddf / self.length_m**2,
        )

    @property
    def end_heading_rad(self) -> float:
        return self.heading_rad + self.delta_rad


class HeadingPath:
    """Heading as a C2 function of travelled distance: psi(s), dpsi/ds, d2psi/ds2."""

    def __init__(self, pieces: list):
        if not pieces:
            raise ValueError("a path needs at least one piece")
        self.pieces = pieces
        self._s0 = np.concatenate([[0.0], np.cumsum([p.length_m for p in pieces])])
        self.length_m = float(self._s0[-1])

    def evaluate(self, s):
        s = np.asarray(s, dtype=float)
        psi, dpsi, ddpsi = np.empty_like(s), np.zeros_like(s), np.zeros_like(s)
        idx = np.clip(np.searchsorted(self._s0, s, side="right") - 1, 0, len(self.pieces) - 1)
        for i, piece in enumerate(self.pieces):
            m = idx == i
            if np.any(m):
                u = np.clip(s[m] - self._s0[i], 0.0, piece.length_m)
                psi[m], dpsi[m], ddpsi[m] = piece.heading(u)
                beyond = (s[m] - self._s0[i]) > piece.length_m
                dpsi[m] = np.where(beyond, 0.0, dpsi[m])
                ddpsi[m] = np.where(beyond, 0.0, ddpsi[m])
        return psi, dpsi, ddpsi


@dataclass(frozen=True)
class Roughness:
    """Ground roughness as body heave, roll and pitch oscillations, scaled by speed / ``speed_ref``.

    Each of ``heave``, ``roll``, ``pitch`` is a tuple of (amplitude, frequency_hz, phase_rad) with
    amplitude in m (heave) or rad (roll, pitch). Zero at standstill, so rest is truly at rest.
    """

    heave: tuple = ()
    roll: tuple = ()
    pitch: tuple = ()
    speed_ref_mps: float = 1.0


def _oscillation(components, t, m, dm, ddm):
    x, dx, ddx = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    for amp, freq, phase in components:
        w = 2.0 * np.pi * freq
        sin, cos = np.sin(w * t + phase), np.cos(w * t + phase)  # once each: most of a run's simulation time
        x += amp * sin
        dx += amp * w * cos
        ddx += -amp * w * w * sin
    return x * m, dx * m + x * dm, ddx * m + 2.0 * dx * dm + x * ddm


class CumulativeIntegral:
    """F(t) = integral of f from ``t0``: Simpson on a grid, cubic Hermite between nodes."""

    def __init__(self, f, t0: float, t1: float, dt: float = GRID_DT_S):
        n = int(np.ceil((t1 - t0) / dt)) + 1
        self.t0, self.dt = t0, dt
        nodes = t0 + dt * np.arange(n + 1)
        mids = nodes[:-1] + 0.5 * dt
        f_nodes, f_mids = f(nodes), f(mids)
        steps = dt / 6.0 * (f_nodes[:-1] + 4.0 * f_mids + f_nodes[1:])
        self.F = np.concatenate([np.zeros((1,) + steps.shape[1:]), np.cumsum(steps, axis=0)])
        self.f = f_nodes

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        x = (t - self.t0) / self.dt
        k = np.clip(np.floor(x).astype(int), 0, len(self.F) - 2)
        u = x - k
        shape = (-1,) + (1,) * (self.F.ndim - 1)
        u = u.reshape(shape)
        h00 = 2 * u**3 - 3 * u**2 + 1
        h10 = u**3 - 2 * u**2 + u
        h01 = -2 * u**3 + 3 * u**2
        h11 = u**3 - u**2
        return h00 * self.F[k] + h10 * self.dt * self.f[k] + h01 * self.F[k + 1] + h11 * self.dt * self.f[k + 1]


@dataclass
class BodyState:
    """Vehicle state at a batch of times (arrays with leading dimension N).

    pos_n_m, vel_n_mps, acc_n_mps2: reference point in the navigation frame.
    R_n_b: body-to-navigation rotations (N, 3, 3). omega_b_radps / omegadot_b_radps2: body angular
    velocity and acceleration in the body frame. yaw_rad, speed_mps: heading and forward speed.
    """

    t_s: np.ndarray
    pos_n_m: np.ndarray
    vel_n_mps: np.ndarray
    acc_n_mps2: np.ndarray
    R_n_b: np.ndarray
    omega_b_radps: np.ndarray
    omegadot_b_radps2: np.ndarray
    yaw_rad: np.ndarray
    speed_mps: np.ndarray
    accel_fwd_mps2: np.ndarray


class Motion:
    """Closed-form vehicle motion built from a speed profile, a heading path and roughness.

    ``icr_offset_m``: skid-steer instantaneous-centre-of-rotation offset ahead of the reference point;
    the reference point then slides sideways at ``-icr_offset_m * yaw_rate``.
    """

    FD_STEP_S = 1e-4

    def __init__(self, speed: SpeedProfile, path: HeadingPath, roughness: Roughness, icr_offset_m: float = 0.0):
        self.speed, self.path, self.roughness, self.icr_offset_m = speed, path, roughness, icr_offset_m
        self.t_end_s = speed.t_end_s
        self._pos_xy = CumulativeIntegral(lambda t: self._kinematics(t)["vel_xy"], 0.0, self.t_end_s + 1.0)

    def _kinematics(self, t):
        v, a, j, s = self.speed.evaluate(t)
        psi, dpsi_ds, ddpsi_ds = self.path.evaluate(s)
        r = dpsi_ds * v
        rdot = ddpsi_ds * v * v + dpsi_ds * a
        v_lat = -self.icr_offset_m * r
        a_lat = -self.icr_offset_m * rdot
        c, sn = np.cos(psi), np.sin(psi)
        vel_xy = np.stack([c * v - sn * v_lat, sn * v + c * v_lat], -1)
        # d/dt [Rz(psi) (v, v_lat)] = Rz(psi) ((a, a_lat) + r * (-v_lat, v))
        ax_l, ay_l = a - r * v_lat, a_lat + r * v
        acc_xy = np.stack([c * ax_l - sn * ay_l, sn * ax_l + c * ay_l], -1)
        return {"v": v, "a": a, "j": j, "psi": psi, "r": r, "rdot": rdot, "vel_xy": vel_xy, "acc_xy": acc_xy}

    def _angles(self, t, kin):
        rough = self.roughness
        m, dm, ddm = kin["v"] / rough.speed_ref_mps, kin["a"] / rough.speed_ref_mps, kin["j"] / rough.speed_ref_mps
        z = _oscillation(rough.heave, t, m, dm, ddm)
        roll = _oscillation(rough.roll, t, m, dm, ddm)
        pitch = _oscillation(rough.pitch, t, m, dm, ddm)
        return z, roll, pitch

    def _omega_b(self, t):
        kin = self._kinematics(t)
        _, (phi, dphi, _), (theta, dtheta, _) = self._angles(t, kin)
        r = kin["r"]
        # ZYX Euler rates to body angular velocity.
        wx = dphi - r * np.sin(theta)
        wy = dtheta * np.cos(phi) + r * np.cos(theta) * np.sin(phi)
        wz = -dtheta * np.sin(phi) + r * np.cos(theta) * np.cos(phi)
        return np.stack([wx, wy, wz], -1)

    def state(self, t) -> BodyState:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        kin = self._kinematics(t)
        (z, dz, ddz), (phi, _, _), (theta, _, _) = self._angles(t, kin)
        pos = np.column_stack([self._pos_xy(t), z])
        vel = np.column_stack([kin["vel_xy"], dz])
        acc = np.column_stack([kin["acc_xy"], ddz])
        R_n_b = rot_z(kin["psi"]) @ rot_y(theta) @ rot_x(phi)
        h = self.FD_STEP_S
        omegadot = (self._omega_b(t + h) - self._omega_b(t - h)) / (2.0 * h)
        return BodyState(
            t_s=t,
            pos_n_m=pos,
            vel_n_mps=vel,
            acc_n_mps2=acc,
            R_n_b=R_n_b,
            omega_b_radps=self._omega_b(t),
            omegadot_b_radps2=omegadot,
            yaw_rad=kin["psi"],
            speed_mps=kin["v"],
            accel_fwd_mps2=kin["a"],
        )
