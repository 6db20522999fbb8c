"""IMU error model: white noise, bias instability, turn-on bias, scale factor, misalignment, clock.

Units inside: rad/s, m/s^2, s. The YAML sensor presets (``data/sensors/*.yaml``) are in datasheet
units and converted by :func:`SensorErrorModel.from_dict`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy.signal import lfilter

from wmigraph.errors import ConfigError
from wmigraph.frames import G_MPS2, rodrigues


@dataclass(frozen=True)
class SensorErrorModel:
    """Error parameters of one IMU type (all SI; densities per sqrt(Hz))."""

    gyro_noise_density_radps_rthz: float
    acc_noise_density_mps2_rthz: float
    gyro_bias_instability_radps: float
    acc_bias_instability_mps2: float
    bias_correlation_time_s: float
    gyro_turn_on_bias_min_radps: float
    gyro_turn_on_bias_max_radps: float
    acc_turn_on_bias_max_mps2: float
    gyro_scale_factor_std: float
    acc_scale_factor_std: float
    misalignment_std_rad: float
    mounting_tilt_std_rad: float
    clock_offset_std_s: float
    clock_drift_std_ppm: float
    jitter_std_s: float
    gyro_range_radps: float
    acc_range_mps2: float
    vibration_acc_std_mps2: float = 0.0

    @classmethod
    def from_dict(cls, d: dict, source: str = "sensor preset") -> "SensorErrorModel":
        """Build from a sensor preset in datasheet units (see ``data/sensors/xsens_dot.yaml``)."""
        try:
            g, a, c = d["gyroscope"], d["accelerometer"], d["clock"]
            return cls(
                gyro_noise_density_radps_rthz=np.deg2rad(g["noise_density_dps_rthz"]),
                acc_noise_density_mps2_rthz=a["noise_density_ug_rthz"] * 1e-6 * G_MPS2,
                gyro_bias_instability_radps=np.deg2rad(g["bias_instability_dph"] / 3600.0),
                acc_bias_instability_mps2=a["bias_instability_mg"] * 1e-3 * G_MPS2,
                bias_correlation_time_s=float(d["bias_correlation_time_s"]),
                gyro_turn_on_bias_min_radps=np.deg2rad(g["turn_on_bias_dps"][0]),
                gyro_turn_on_bias_max_radps=np.deg2rad(g["turn_on_bias_dps"][1]),
                acc_turn_on_bias_max_mps2=a["turn_on_bias_mg"] * 1e-3 * G_MPS2,
                gyro_scale_factor_std=float(g["scale_factor_std"]),
                acc_scale_factor_std=float(a["scale_factor_std"]),
                misalignment_std_rad=np.deg2rad(d["misalignment_std_deg"]),
                mounting_tilt_std_rad=np.deg2rad(d["mounting_tilt_std_deg"]),
                clock_offset_std_s=c["offset_std_ms"] * 1e-3,
                clock_drift_std_ppm=float(c["drift_std_ppm"]),
                jitter_std_s=c["jitter_std_us"] * 1e-6,
                gyro_range_radps=np.deg2rad(g["range_dps"]),
                acc_range_mps2=a["range_g"] * G_MPS2,
                vibration_acc_std_mps2=float(d.get("vibration_acc_std_mps2", 0.0)),
            )
        except (KeyError, TypeError, IndexError) as exc:
            raise ConfigError(f"{source}: missing or malformed field {exc}") from None

    def scaled(self, factor: float) -> "SensorErrorModel":
        """All error magnitudes times ``factor`` (0 gives a perfect sensor); ranges unchanged."""
        keep = {"bias_correlation_time_s", "gyro_range_radps", "acc_range_mps2"}
        return SensorErrorModel(
            **{f.name: getattr(self, f.name) * (1.0 if f.name in keep else factor) for f in fields(self)}
        )


@dataclass
class ImuErrorRealization:
    """One IMU's drawn errors. ``M_*`` map true to measured axes (scale factor and non-orthogonality)."""

    gyro_bias_radps: np.ndarray
    acc_bias_mps2: np.ndarray
    M_gyro: np.ndarray
    M_acc: np.ndarray
    R_tilt: np.ndarray
    clock_offset_s: float
    clock_drift_ppm: float

    def to_dict(self) -> dict:
        return {
            "gyro_turn_on_bias_radps": self.gyro_bias_radps.tolist(),
            "acc_turn_on_bias_mps2": self.acc_bias_mps2.tolist(),
            "gyro_error_matrix": self.M_gyro.tolist(),
            "acc_error_matrix": self.M_acc.tolist(),
            "mounting_tilt_matrix": self.R_tilt.tolist(),
            "clock_offset_s": self.clock_offset_s,
            "clock_drift_ppm": self.clock_drift_ppm,
        }


def _error_matrix(rng, scale_std, misalign_std):
    off = rng.normal(0.0, misalign_std, (3, 3))
    np.fill_diagonal(off, 0.0)
    return np.diag(1.0 + rng.normal(0.0, scale_std, 3)) @ (np.eye(3) + off)


def draw_errors(model: SensorErrorModel, rng: np.random.Generator) -> ImuErrorRealization:
    """Draw one IMU's turn-on errors."""
    mag = rng.uniform(model.gyro_turn_on_bias_min_radps, model.gyro_turn_on_bias_max_radps, 3)
    gyro_bias = mag * rng.choice([-1.0, 1.0], 3)
    acc_bias = rng.uniform(-model.acc_turn_on_bias_max_mps2, model.acc_turn_on_bias_max_mps2, 3)
    return ImuErrorRealization(
        gyro_bias_radps=gyro_bias,
        acc_bias_mps2=acc_bias,
        M_gyro=_error_matrix(rng, model.gyro_scale_factor_std, model.misalignment_std_rad),
        M_acc=_error_matrix(rng, model.acc_scale_factor_std, model.misalignment_std_rad),
        R_tilt=rodrigues(rng.normal(0.0, model.mounting_tilt_std_rad, 3)),
        clock_offset_s=float(rng.normal(0.0, model.clock_offset_std_s)),
        clock_drift_ppm=float(rng.normal(0.0, model.clock_drift_std_ppm)),
    )


def sample_times(t_nominal_s: np.ndarray, err: ImuErrorRealization, model: SensorErrorModel, rng) -> np.ndarray:
    """True sampling instants of samples stamped ``t_nominal_s`` on the IMU's own clock."""
    jitter = rng.normal(0.0, model.jitter_std_s, t_nominal_s.shape) if model.jitter_std_s > 0 else 0.0
    return t_nominal_s * (1.0 + 1e-6 * err.clock_drift_ppm) + err.clock_offset_s + jitter


def _gauss_markov(rng, n, dt, sigma, tau):
    """First-order Gauss-Markov process (n, 3), stationary std ``sigma``, correlation time ``tau``."""
    if sigma <= 0:
        return np.zeros((n, 3))
    phi = np.exp(-dt / tau)
    w = rng.normal(0.0, sigma * np.sqrt(1.0 - phi * phi), (n, 3))
    w[0] = rng.normal(0.0, sigma, 3)  # start in the stationary distribution
    return lfilter([1.0], [1.0, -phi], w, axis=0)


def corrupt(
    acc_true: np.ndarray,
    gyr_true: np.ndarray,
    rate_hz: float,
    err: ImuErrorRealization,
    model: SensorErrorModel,
    rng: np.random.Generator,
    moving: np.ndarray | None = None,
):
    """Apply the error model to ideal signals sampled at ``rate_hz``; return measured (acc, gyr)."""
    n = acc_true.shape[0]
    dt = 1.0 / rate_hz
    root_rate = np.sqrt(rate_hz)
    gyr = gyr_true @ err.M_gyro.T + err.gyro_bias_radps
    acc = acc_true @ err.M_acc.T + err.acc_bias_mps2
    gyr += _gauss_markov(rng, n, dt, model.gyro_bias_instability_radps, model.bias_correlation_time_s)
    acc += _gauss_markov(rng, n, dt, model.acc_bias_instability_mps2, model.bias_correlation_time_s)
    gyr += rng.normal(0.0, model.gyro_noise_density_radps_rthz * root_rate, (n, 3))
    acc += rng.normal(0.0, model.acc_noise_density_mps2_rthz * root_rate, (n, 3))
    if model.vibration_acc_std_mps2 > 0 and moving is not None:
        acc += rng.normal(0.0, model.vibration_acc_std_mps2, (n, 3)) * moving[:, None]
    np.clip(gyr, -model.gyro_range_radps, model.gyro_range_radps, out=gyr)
    np.clip(acc, -model.acc_range_mps2, model.acc_range_mps2, out=acc)
    return acc, gyr
