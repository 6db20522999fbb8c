"""The one navigation frame of wmigraph, and the rotation helpers every module shares.

Navigation frame ``n``: a local-level East-North-Up (ENU) frame, x east, y north, z up, origin at
the vehicle reference point at the first ground-truth epoch (or at the dataset's local origin).
Gravity points along -z, so a level IMU at rest measures specific force ``+G_MPS2`` along its z
axis; this is the convention of ``gtsam.PreintegrationParams.MakeSharedU``. Yaw is measured
counter-clockwise from east (x) about +z. Dataset adapters convert NED or geodetic inputs into this
frame; no other module converts frames.

Body frame ``b`` (vehicle): x forward, y left, z up (FLU), origin at the vehicle reference point.

Wheel frame ``w``: origin at the hub, z along the axle pointing out of the vehicle (+y_b for a
left wheel, -y_b for a right wheel), x and y in the wheel plane, rotating with the wheel.

Sensor frame ``s``: the IMU's own axes. A rotation matrix named ``R_a_b`` maps vectors expressed in
frame b into frame a: ``v_a = R_a_b @ v_b``.
"""

from __future__ import annotations

import numpy as np

#: Standard gravity [m/s^2]; the magnitude used everywhere (simulator, levelling, preintegration).
G_MPS2 = 9.80665

#: Gravity vector in the navigation frame [m/s^2].
GRAVITY_N_MPS2 = np.array([0.0, 0.0, -G_MPS2])

NAV_FRAME = "ENU"

#: Wheel frame in the body frame at spin angle 0, by side (+1 left, -1 right): x forward, z along
#: the axle out of the vehicle, y = z x x (down for a left wheel, up for a right wheel).
R_B_W = {
    +1: np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    -1: np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
}


def rot_x(angle_rad):
    """Rotation matrix (or stack) about x by ``angle_rad``."""
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    if a.ndim == 0:  # one angle: the graph builder's per-epoch case, 10x cheaper than the stacks
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_y(angle_rad):
    """Rotation matrix (or stack) about y by ``angle_rad``."""
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    if a.ndim == 0:  # one angle: the graph builder's per-epoch case, 10x cheaper than the stacks
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def rot_z(angle_rad):
    """Rotation matrix (or stack) about z by ``angle_rad``."""
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    if a.ndim == 0:  # one angle: the graph builder's per-epoch case, 10x cheaper than the stacks
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def skew(v):
    """Skew-symmetric matrix ``[v]x`` so that ``skew(a) @ b == cross(a, b)``."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rodrigues(axis_angle):
    """Rotation matrix of a rotation vector [rad] (axis times angle)."""
    v = np.asarray(axis_angle, dtype=float)
    theta = np.linalg.norm(v)
    if theta < 1e-12:
        return np.eye(3) + skew(v)
    k = skew(v / theta)
    return np.eye(3) + np.sin(theta) * k + (1.0 - np.cos(theta)) * (k @ k)


def rotation_between(a, b):
    """Smallest rotation matrix taking unit direction ``a`` onto unit direction ``b``."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # Opposite vectors: turn by pi about any axis normal to a.
        ortho = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(ortho) < 1e-6:
            ortho = np.cross(a, [0.0, 1.0, 0.0])
        return rodrigues(np.pi * ortho / np.linalg.norm(ortho))
    return rodrigues(axis / s * np.arctan2(s, c))


def wrap_angle_rad(angle_rad):
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi
