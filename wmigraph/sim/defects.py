"""Sensor defects of real logs, added to a simulated run (a preset's ``defects:`` section; the
``robust`` preset): what held-back car recordings showed and the seed presets never had.

- ``idle_vibration_acc_mps2`` / ``idle_vibration_gyr_radps``: white vibration on every IMU while the
  vehicle stands (an idling engine; the WID car's chassis DOT: 0.7 m/s^2 norm std parked);
- ``warmup_drift_dps`` [lo, hi] and ``warmup_tau_s`` [lo, hi]: each gyro axis's bias drifts by that
  much (random sign), as ``d (1 - exp(-t / tau))``, over the first minutes (a sensor warming up);
- ``gaps``: ``count`` [lo, hi] packet dropouts per run, each ``length_s`` [lo, hi] long in one IMU
  drawn at random (not within ``margin_s`` of the ends); the samples are removed, so the
  recording's CSV has a hole in its time column.

Each draw comes from the run's own seed; :func:`apply_defects` returns what it did, for the truth.
"""

from __future__ import annotations

import numpy as np

from wmigraph.errors import ConfigError
from wmigraph.recording import ImuStream


def _range(spec: dict, key: str, default=None) -> tuple[float, float]:
    value = spec.get(key, default)
    if value is None:
        raise ConfigError(f"simulator defects: missing {key!r}")
    lo, hi = (float(value), float(value)) if isinstance(value, (int, float)) else (float(value[0]), float(value[1]))
    return lo, hi


def apply_defects(imus: dict[str, ImuStream], at_rest, spec: dict, rng: np.random.Generator) -> dict:
    """Add ``spec``'s defects to ``imus`` in place (``at_rest(t)``: bool array, the truth's rest);
    returns the truth of what was added."""
    truth: dict = {"warmup_drift_radps": {}, "gaps_s": {}}
    for name, s in imus.items():
        rest = at_rest(s.t_s)
        acc_std, gyr_std = (
            float(spec.get("idle_vibration_acc_mps2", 0.0)),
            float(spec.get("idle_vibration_gyr_radps", 0.0)),
        )
        if acc_std > 0:
            s.acc_mps2 = s.acc_mps2 + rng.normal(0.0, acc_std, s.acc_mps2.shape) * rest[:, None]
        if gyr_std > 0:
            s.gyr_radps = s.gyr_radps + rng.normal(0.0, gyr_std, s.gyr_radps.shape) * rest[:, None]
        if "warmup_drift_dps" in spec:
            lo, hi = _range(spec, "warmup_drift_dps")
            d = np.deg2rad(rng.uniform(lo, hi, 3)) * rng.choice([-1.0, 1.0], 3)
            tau = rng.uniform(*_range(spec, "warmup_tau_s", [60.0, 180.0]))
            s.gyr_radps = s.gyr_radps + np.outer(1.0 - np.exp(-(s.t_s - s.t_s[0]) / tau), d)
            truth["warmup_drift_radps"][name] = {"drift_radps": d.tolist(), "tau_s": float(tau)}
    gaps = spec.get("gaps")
    if gaps:
        names = sorted(imus)
        count = int(round(rng.uniform(*_range(gaps, "count"))))
        margin = float(gaps.get("margin_s", 5.0))
        for _ in range(count):
            name = names[int(rng.integers(len(names)))]
            s = imus[name]
            length = rng.uniform(*_range(gaps, "length_s"))
            t0 = rng.uniform(s.t_s[0] + margin, s.t_s[-1] - margin - length)
            keep = (s.t_s < t0) | (s.t_s > t0 + length)
            s.t_s, s.acc_mps2, s.gyr_radps = s.t_s[keep], s.acc_mps2[keep], s.gyr_radps[keep]
            truth["gaps_s"].setdefault(name, []).append([float(t0), float(t0 + length)])
    return truth
