"""An independent strapdown integrator for the physics tests (shares no code with the simulator).

Quaternion attitude (Hamilton, scalar first, body-to-nav), ENU navigation frame with gravity
(0, 0, -9.80665). Classical RK4 over each sample interval; the mid-interval IMU values come from
4-point Lagrange interpolation of the samples, so the integrator is 4th-order accurate.
"""

import numpy as np

G = np.array([0.0, 0.0, -9.80665])


def quat_mult(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def quat_to_matrix(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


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
    acc_mid, gyr_mid = _midpoints(acc), _midpoints(gyr)

    def deriv(q, v, f, w):
        dq = 0.5 * quat_mult(q, np.concatenate([[0.0], w]))
        return dq, quat_to_matrix(q) @ f + G, v

    q, v, p = matrix_to_quat(R0), np.array(v0, float), np.array(p0, float)
    out = np.empty((len(t), 3))
    out[0] = p
    for k in range(len(t) - 1):
        h = t[k + 1] - t[k]
        f0, fm, f1 = acc[k], acc_mid[k], acc[k + 1]
        w0, wm, w1 = gyr[k], gyr_mid[k], gyr[k + 1]
        k1 = deriv(q, v, f0, w0)
        k2 = deriv(q + 0.5 * h * k1[0], v + 0.5 * h * k1[1], fm, wm)
        k3 = deriv(q + 0.5 * h * k2[0], v + 0.5 * h * k2[1], fm, wm)
        k4 = deriv(q + h * k3[0], v + h * k3[1], f1, w1)
        q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        q /= np.linalg.norm(q)
        v = v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        p = p + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        out[k + 1] = p
    return out
