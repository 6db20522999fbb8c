"""IMU preintegration between ground-truth epochs for a spinning wheel IMU.

GTSAM's ``PreintegratedImuMeasurements`` loses accuracy on a spinning sensor fed at 120 Hz (see
``../shared/notes/gtsam-facts.md``): the per-step rotation is large. Here the samples are first
upsampled ``UPSAMPLE`` times by cubic interpolation (scipy's ``CubicSpline``, per axis, through
the pieces of the stream that a query needs: ``PiecewiseSpline``), and each
sub-step is fed its mid-point values, the specific force rotated back by half the step's rotation:
GTSAM applies a step's acceleration in the frame at the start of the step, and a spinning frame has
turned by w dt / 2 by the middle (without this the error is first order in dt). Epoch boundaries
fall between samples: the spline is evaluated exactly there.
"""

from __future__ import annotations

import gtsam
import numpy as np
from scipy.interpolate import CubicSpline

from wmigraph.frames import G_MPS2
from wmigraph.recording import ImuStream

UPSAMPLE = 4
#: Intervals a caller preintegrates per ``intervals`` call: few enough to keep memory flat.
INTERVALS_PER_CALL = 250
#: Xsens DOT white-noise densities (paper Table 2), continuous-time, per sqrt(Hz).
GYRO_NOISE_RADPS_RTHZ = np.deg2rad(0.007)
ACC_NOISE_MPS2_RTHZ = 120e-6 * G_MPS2
#: The notes: integration covariance below 1e-7 made iSAM2-Cholesky fail and LM slow.
INTEGRATION_COV = 1e-7


def imu_params(
    gyro_inflate: float = 3.0, acc_inflate: float = 3.0, gyro_noise=GYRO_NOISE_RADPS_RTHZ, acc_noise=ACC_NOISE_MPS2_RTHZ
):
    """Preintegration parameters for the ENU z-up frame.

    The white-noise densities are inflated to cover what the bias model does not: scale-factor and
    misalignment errors, which on a wheel spinning at several rad/s dwarf the datasheet noise.
    """
    p = gtsam.PreintegrationParams.MakeSharedU(G_MPS2)
    p.setGyroscopeCovariance(np.eye(3) * (gyro_inflate * gyro_noise) ** 2)
    p.setAccelerometerCovariance(np.eye(3) * (acc_inflate * acc_noise) ** 2)
    p.setIntegrationCovariance(np.eye(3) * INTEGRATION_COV)
    return p


class Preintegrator:
    """Cubic interpolation of one IMU stream; ``intervals(edges, biases)`` preintegrates intervals of it."""

    def __init__(self, imu: ImuStream, params=None, upsample: int = UPSAMPLE):
        self.imu = imu
        self.params = params or imu_params()
        self.substep_s = 1.0 / (imu.rate_hz * upsample)
        self._acc = PiecewiseSpline(imu.t_s, imu.acc_mps2)
        self._gyr = PiecewiseSpline(imu.t_s, imu.gyr_radps)

    def intervals(self, edges_s: np.ndarray, biases: list | None = None) -> list:
        """Preintegrated measurements of the M intervals ``edges_s`` (M, 2) [s], each on its bias
        estimate (``biases``, M ``ConstantBias``; None: zero). The sub-steps' inputs of all intervals
        come from one spline evaluation and one vectorised half-step rotation; only GTSAM's
        per-sample ``integrateMeasurement`` stays a loop (its batch form is not wrapped)."""
        edges_s = np.asarray(edges_s, float).reshape(-1, 2)
        t0, t1 = edges_s[:, 0], edges_s[:, 1]
        n = np.maximum(1, np.round((t1 - t0) / self.substep_s).astype(np.int64))
        dt = (t1 - t0) / n
        start = np.concatenate([[0], np.cumsum(n)])
        owner = np.repeat(np.arange(len(n)), n)
        j = np.arange(start[-1]) - start[owner]
        mids = t0[owner] + (j + 0.5) * dt[owner]
        acc, gyr = self._acc(mids), self._gyr(mids)
        acc = rotate_by_rotation_vector(0.5 * dt[owner, None] * gyr, acc)
        zero = gtsam.imuBias.ConstantBias()
        out = []
        for m in range(len(n)):
            pim = gtsam.PreintegratedImuMeasurements(self.params, zero if biases is None else biases[m])
            step = float(dt[m])
            for a, w in zip(acc[start[m] : start[m + 1]], gyr[start[m] : start[m + 1]]):
                pim.integrateMeasurement(a, w, step)
            out.append(pim)
        return out

    def acc_at(self, t) -> np.ndarray:
        """Interpolated specific force at ``t`` (a time or an array of them) [m/s^2, sensor frame]."""
        return self._acc(t)

    def gyr_at(self, t) -> np.ndarray:
        """Interpolated rate at ``t`` (a time or an array of them) [rad/s, sensor frame]."""
        return self._gyr(t)


class PiecewiseSpline:
    """scipy's cubic spline (not-a-knot, along the first axis) through a whole stream, evaluated
    from splines through pieces of it: a two-hour stream's coefficients are 83 MB an array, and a
    piece reaching ``MARGIN`` samples past the queried span on each side gives the same values
    (a spline's dependence on a sample decays by 2 - sqrt(3), about 0.27, per knot: at 64 knots
    by 1e-36, far below rounding; at the stream's ends the piece ends where the stream does, with
    the same end conditions). The last piece is kept: the graph's blocks query in time order."""

    MARGIN = 64
    #: Samples a new piece covers at least: one spline per 30 s or so of a 120 Hz stream.
    PIECE = 4096

    def __init__(self, t_s: np.ndarray, y: np.ndarray):
        self.t_s, self.y = np.asarray(t_s, float), np.asarray(y, float)
        self._piece = (0, 0, None)  # samples [a, b) and their spline

    def __call__(self, tq):
        tq = np.asarray(tq, float)
        if tq.size == 0:
            return np.empty(tq.shape + self.y.shape[1:])
        n = len(self.t_s)
        lo = int(np.searchsorted(self.t_s, tq.min(), side="right")) - 1
        hi = int(np.searchsorted(self.t_s, tq.max(), side="left"))
        a, b = max(0, lo - self.MARGIN), min(n, hi + 1 + self.MARGIN)
        a0, b0, spline = self._piece
        if spline is None or a < a0 or b > b0:
            b = min(n, max(b, a + self.PIECE))
            spline = CubicSpline(self.t_s[a:b], self.y[a:b], axis=0)
            self._piece = (a, b, spline)
        return spline(tq)


def rotate_by_rotation_vector(phi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``Rot3.Expmap(phi_i).rotate(v_i)`` for every row (Rodrigues' formula, the series where the
    angle is tiny)."""
    th2 = np.einsum("ij,ij->i", phi, phi)
    th = np.sqrt(th2)
    small = th2 < 1e-12
    safe = np.where(small, 1.0, th)
    s = np.where(small, 1.0 - th2 / 6.0, np.sin(safe) / safe)
    c = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    pxv = np.cross(phi, v)
    return v + s[:, None] * pxv + c[:, None] * np.cross(phi, pxv)
