"""IMU preintegration between ground-truth epochs for a spinning wheel IMU.

GTSAM's ``PreintegratedImuMeasurements`` loses accuracy on a spinning sensor fed at 120 Hz (see
``../shared/notes/gtsam-facts.md``): the per-step rotation is large. Here the samples are first
upsampled ``UPSAMPLE`` times by cubic interpolation (scipy's ``CubicSpline``, per axis), and each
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
    """Cubic interpolation of one IMU stream; ``between(t0, t1, bias)`` preintegrates that interval."""

    def __init__(self, imu: ImuStream, params=None, upsample: int = UPSAMPLE):
        self.imu = imu
        self.params = params or imu_params()
        self.substep_s = 1.0 / (imu.rate_hz * upsample)
        self._acc = CubicSpline(imu.t_s, imu.acc_mps2, axis=0)
        self._gyr = CubicSpline(imu.t_s, imu.gyr_radps, axis=0)

    def between(self, t0: float, t1: float, bias: gtsam.imuBias.ConstantBias | None = None):
        pim = gtsam.PreintegratedImuMeasurements(self.params, bias or gtsam.imuBias.ConstantBias())
        n = max(1, int(round((t1 - t0) / self.substep_s)))
        edges = np.linspace(t0, t1, n + 1)
        mids = 0.5 * (edges[1:] + edges[:-1])
        acc, gyr = self._acc(mids), self._gyr(mids)
        dt = (t1 - t0) / n
        for a, w in zip(acc, gyr):
            pim.integrateMeasurement(gtsam.Rot3.Expmap(0.5 * dt * w).rotate(a), w, dt)
        return pim

    def acc_at(self, t: float) -> np.ndarray:
        """Interpolated specific force at ``t`` [m/s^2, sensor frame]."""
        return self._acc(t)

    def gyr_at(self, t: float) -> np.ndarray:
        """Interpolated rate at ``t`` [rad/s, sensor frame]."""
        return self._gyr(t)
