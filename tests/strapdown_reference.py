"""An independent strapdown integrator for the physics tests (shares no code with the simulator).

Quaternion attitude (Hamilton, scalar first, body-to-nav), ENU navigation frame with gravity
(0, 0, -9.80665). Classical RK4 over each sample interval; the mid-interval IMU values come from
4-point Lagrange interpolation of the samples, so the integrator is 4th-order accurate.
"""

import numpy as np

G = np.array([0.0, 0.0, -9.80665])


def matrix_to_quat(R):
    # Shepperd's method, robust for any rotation.
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.zeros(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q, float)
    return q / np.linalg.norm(q)


def _midpoints(x):
    """Values halfway between samples, 4-point Lagrange (ends: 3-point)."""
    mid = np.empty((len(x) - 1,) + x.shape[1:])
    mid[1:-1] = (-x[:-3] + 9 * x[1:-2] + 9 * x[2:-1] - x[3:]) / 16.0
    mid[0] = (3 * x[0] + 6 * x[1] - x[2]) / 8.0
    mid[-1] = (3 * x[-1] + 6 * x[-2] - x[-3]) / 8.0
    return mid


def integrate(t, acc, gyr, R0, v0, p0):
    """Positions (N, 3) from specific force / angular rate samples and the initial state."""
    # The loop runs on plain floats: numpy's per-call overhead on 3- and 4-vectors made this
    # reference most of the physics tests' time.
    acc_mid, gyr_mid = _midpoints(acc).tolist(), _midpoints(gyr).tolist()
    acc, gyr, t = np.asarray(acc).tolist(), np.asarray(gyr).tolist(), np.asarray(t).tolist()
    gz = float(G[2])

    def deriv(q, v, f, w):
        qw, qx, qy, qz = q
        wx, wy, wz = w
        # dq = 0.5 * q (x) (0, w)
        dq = (
            0.5 * (-qx * wx - qy * wy - qz * wz),
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy - qx * wz + qz * wx),
            0.5 * (qw * wz + qx * wy - qy * wx),
        )
        n = (qw * qw + qx * qx + qy * qy + qz * qz) ** 0.5
        qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
        fx, fy, fz = f
        a = (
            (1 - 2 * (qy * qy + qz * qz)) * fx + 2 * (qx * qy - qw * qz) * fy + 2 * (qx * qz + qw * qy) * fz,
            2 * (qx * qy + qw * qz) * fx + (1 - 2 * (qx * qx + qz * qz)) * fy + 2 * (qy * qz - qw * qx) * fz,
            2 * (qx * qz - qw * qy) * fx + 2 * (qy * qz + qw * qx) * fy + (1 - 2 * (qx * qx + qy * qy)) * fz + gz,
        )
        return dq, a, v

    def step(x, dx, s):
        return tuple(xi + s * di for xi, di in zip(x, dx, strict=True))

    q = tuple(matrix_to_quat(R0).tolist())
    v, p = tuple(np.asarray(v0, float).tolist()), tuple(np.asarray(p0, float).tolist())
    out = np.empty((len(t), 3))
    out[0] = p
    for k in range(len(t) - 1):
        h = t[k + 1] - t[k]
        f0, fm, f1 = acc[k], acc_mid[k], acc[k + 1]
        w0, wm, w1 = gyr[k], gyr_mid[k], gyr[k + 1]
        k1 = deriv(q, v, f0, w0)
        k2 = deriv(step(q, k1[0], 0.5 * h), step(v, k1[1], 0.5 * h), fm, wm)
        k3 = deriv(step(q, k2[0], 0.5 * h), step(v, k2[1], 0.5 * h), fm, wm)
        k4 = deriv(step(q, k3[0], h), step(v, k3[1], h), f1, w1)
        q = tuple(q[i] + h / 6 * (k1[0][i] + 2 * k2[0][i] + 2 * k3[0][i] + k4[0][i]) for i in range(4))
        n = sum(c * c for c in q) ** 0.5
        q = tuple(c / n for c in q)
        v_next = tuple(v[i] + h / 6 * (k1[1][i] + 2 * k2[1][i] + 2 * k3[1][i] + k4[1][i]) for i in range(3))
        p = tuple(p[i] + h / 6 * (k1[2][i] + 2 * k2[2][i] + 2 * k3[2][i] + k4[2][i]) for i in range(3))
        v = v_next
        out[k + 1] = p
    return out
