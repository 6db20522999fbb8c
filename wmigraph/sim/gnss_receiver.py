"""A simulated GNSS receiver: fixes of the antenna from the exact motion, with a receiver's errors.

Two receiver kinds (a preset's ``gnss:`` section picks one and may override any figure):

- ``rtk``: 2 cm horizontal, Gauss-Markov in time (1 s), no outliers;
- ``standard``: a single-frequency receiver, 1-3 m horizontal per run (drawn), Gauss-Markov with a
  60 s correlation time (atmosphere, orbits), and multipath episodes: a 5-20 m offset in a random
  direction held for 1-5 s, which the receiver's reported sigma does not show.

Both can drop out (episodes of no fix). The receiver reports its nominal sigma with every fix.
"""

from __future__ import annotations

import numpy as np

from wmigraph.errors import ConfigError
from wmigraph.frames import rot_z
from wmigraph.recording import GnssFixes

RECEIVERS = {
    "rtk": {
        "rate_hz": 1.0,
        "sigma_h_m": [0.02, 0.02],
        "vertical_factor": 1.5,
        "correlation_s": 1.0,
        "outlier_rate_per_min": 0.0,
        "outlier_m": [5.0, 20.0],
        "outlier_s": [1.0, 5.0],
        "dropout_rate_per_min": 0.0,
        "dropout_s": [2.0, 10.0],
    },
    "standard": {
        "rate_hz": 1.0,
        "sigma_h_m": [1.0, 3.0],
        "vertical_factor": 1.5,
        "correlation_s": 60.0,
        "outlier_rate_per_min": 0.5,
        "outlier_m": [5.0, 20.0],
        "outlier_s": [1.0, 5.0],
        "dropout_rate_per_min": 0.2,
        "dropout_s": [2.0, 10.0],
    },
}


def receiver_config(section: dict, receiver: str | None = None) -> dict:
    """A preset's ``gnss:`` section resolved against its receiver kind's defaults; ``receiver``
    overrides the section's kind (the same runs with another receiver)."""
    kind = receiver or section.get("receiver", "standard")
    if kind not in RECEIVERS:
        raise ConfigError(f"gnss.receiver: unknown receiver {kind!r}; known: {', '.join(RECEIVERS)}")
    unknown = set(section) - set(RECEIVERS[kind]) - {"receiver"}
    if unknown:
        raise ConfigError(f"gnss: unknown field(s) {sorted(unknown)}; known: receiver, {', '.join(RECEIVERS[kind])}")
    # A receiver named on the command line keeps its own figures: the section's are the preset's kind's.
    own = section if receiver is None or receiver == section.get("receiver", "standard") else {}
    return {"receiver": kind, **RECEIVERS[kind], **{k: v for k, v in own.items() if k != "receiver"}}


def _gauss_markov(rng, t_s: np.ndarray, sigma: float, tau_s: float) -> np.ndarray:
    x = np.empty(len(t_s))
    x[0] = rng.normal(0.0, sigma)
    for i in range(1, len(t_s)):
        phi = np.exp(-(t_s[i] - t_s[i - 1]) / tau_s)
        x[i] = phi * x[i - 1] + rng.normal(0.0, sigma * np.sqrt(1.0 - phi * phi))
    return x


def _episodes(rng, t_end_s: float, rate_per_min: float, length_s) -> list[tuple[float, float]]:
    """Poisson-timed episodes [start, end) [s] over the run."""
    n = rng.poisson(rate_per_min * t_end_s / 60.0) if rate_per_min > 0 else 0
    starts = np.sort(rng.uniform(0.0, t_end_s, n))
    return [(float(s), float(s + rng.uniform(*length_s))) for s in starts]


def simulate_fixes(cfg: dict, t_end_s: float, state, lever_arm_b_m, rng) -> tuple[GnssFixes, dict]:
    """Fixes at ``cfg['rate_hz']`` over [0, t_end_s]: the antenna (reference point + yaw-rotated
    lever arm; ``state(t)`` gives ``pos_n_m``, ``yaw_rad``) plus the receiver's errors. Returns the
    fixes and what was drawn (for the run's truth)."""
    t = np.round(np.arange(0.0, t_end_s + 1e-9, 1.0 / float(cfg["rate_hz"])), 6)
    st = state(t)
    lever = np.asarray(lever_arm_b_m, float)
    antenna = st.pos_n_m + np.einsum("nij,j->ni", np.array([rot_z(y) for y in st.yaw_rad]), lever)
    sigma_h = float(rng.uniform(*cfg["sigma_h_m"]))
    sigma_v = sigma_h * float(cfg["vertical_factor"])
    tau = float(cfg["correlation_s"])
    err = np.column_stack([_gauss_markov(rng, t, s, tau) for s in (sigma_h, sigma_h, sigma_v)])
    outliers = _episodes(rng, t_end_s, float(cfg["outlier_rate_per_min"]), cfg["outlier_s"])
    for a, b in outliers:
        size, direction = rng.uniform(*cfg["outlier_m"]), rng.uniform(0.0, 2.0 * np.pi)
        sel = (t >= a) & (t < b)
        err[sel, :2] += size * np.array([np.cos(direction), np.sin(direction)])
    dropouts = _episodes(rng, t_end_s, float(cfg["dropout_rate_per_min"]), cfg["dropout_s"])
    keep = np.ones(len(t), bool)
    for a, b in dropouts:
        keep &= ~((t >= a) & (t < b))
    n = int(keep.sum())
    # The receiver's error correlation time is stated with its fixes, as a receiver's datasheet states it.
    fixes = GnssFixes(t[keep], (antenna + err)[keep], np.full(n, sigma_h), np.full(n, sigma_v), lever.copy(), tau)
    truth = {
        "receiver": cfg["receiver"],
        "sigma_h_m": sigma_h,
        "sigma_v_m": sigma_v,
        "correlation_s": tau,
        "outliers_s": [[a, b] for a, b in outliers],
        "dropouts_s": [[a, b] for a, b in dropouts],
    }
    return fixes, truth
