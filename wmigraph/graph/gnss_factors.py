"""GNSS position factors for both graphs, and the heading state GNSS makes observable.

- Two-chain graph: the antenna is a linear function of the two hubs of one side. With u = (front -
  rear) / L the body's forward axis (L the wheelbase, held by the range factor) and M(v) = v_x I +
  v_y J (J the 90 degree turn), ``R(yaw) v = M(v) (front - rear) / L``, so

      antenna = (front + rear) / 2 + M(lever_antenna - (lever_front + lever_rear) / 2) (front - rear) / L

  is exact in the plane. The antenna at an epoch is a ``Point2`` key (a) tied to the hubs by that
  map (an exact ``LinearContainerFactor``), a fix between two epochs a key (n) interpolating the two;
  the fix is a robust ``PriorFactorPoint2`` on it: C++ factors only, and outliers meet a Huber
  kernel. Asked to (``gnss_lever_x_sigma_m`` > 0, the antenna's place along the car uncertain),
  the hubs' map gives a key (d) and the antenna is d + u x, x one constant key (k) with that prior
  sigma, u the forward axis from the heading the epoch's other factors use (first order, as they).
- Chassis graph: ``GPSFactorArm`` on the chassis IMU pose with the antenna's lever arm from the IMU.

A receiver's errors are correlated over tens of seconds: a graph that takes 1 Hz fixes as
independent trusts their mean too much. Either the reported sigma is inflated
(``gnss_sigma_inflate``), or (``gnss_correlation_s`` > 0) each fix carries a Gauss-Markov error
state (key r, linear factors between consecutive fixes) and only a white remainder.

Fixes whose file gives no accuracy (``sigma_h_m`` NaN) take the track's own white noise
(:func:`wmigraph.gnss_noise.white_sigma_m`) as that white remainder: :func:`with_track_sigmas`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import gtsam
import numpy as np

from wmigraph.errors import DataError
from wmigraph.gnss_noise import white_sigma_m
from wmigraph.recording import GnssFixes

ANTENNA = gtsam.symbol_shorthand.A  # the antenna's horizontal position at epoch k (Point2)
N = gtsam.symbol_shorthand.N  # ... at fix i, when it lies between epochs
R_ERR = gtsam.symbol_shorthand.R  # the receiver's correlated error at fix i (Point2), when modelled
SEEN = gtsam.symbol_shorthand.M  # antenna + that error: what the receiver reports at fix i
HUB_ANTENNA = gtsam.symbol_shorthand.D  # where the hubs put the antenna at epoch k with the stated lever arm
LEVER_X = gtsam.symbol("K", 0)  # the antenna's offset along the body x axis from its stated place [m] (Vector1)
_J = np.array([[0.0, -1.0], [1.0, 0.0]])


def _M(v) -> np.ndarray:
    return v[0] * np.eye(2) + v[1] * _J


def antenna_weights(
    lever_front_b_m, lever_rear_b_m, lever_antenna_b_m, wheelbase_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """(W_front, W_rear), 2x2 each: antenna_xy = W_front front_xy + W_rear rear_xy."""
    lf, lr, la = (np.asarray(v, float)[:2] for v in (lever_front_b_m, lever_rear_b_m, lever_antenna_b_m))
    A = _M(la - 0.5 * (lf + lr)) / wheelbase_m
    return 0.5 * np.eye(2) + A, 0.5 * np.eye(2) - A


@dataclass
class FixSlot:
    """Fix i between epochs k0 and k0 + 1 at fraction f (f = 0: at k0); usable once epoch ``arrive``
    is in the graph."""

    i: int
    k0: int
    f: float
    arrive: int


def fix_slots(t_epochs_s: np.ndarray, fixes: GnssFixes | None) -> dict[int, list[FixSlot]]:
    """{epoch at which it can be added: [FixSlot, ...]} for every fix inside the epochs."""
    out: dict[int, list[FixSlot]] = {}
    if fixes is None:
        return out
    t = np.asarray(t_epochs_s, float)
    for i, tf in enumerate(fixes.t_s):
        if tf < t[0] - 1e-6 or tf > t[-1] + 1e-6:
            continue
        k0 = int(np.clip(np.searchsorted(t, tf, side="right") - 1, 0, len(t) - 1))
        f = 0.0 if k0 == len(t) - 1 else float((tf - t[k0]) / (t[k0 + 1] - t[k0]))
        if f < 1e-3:
            f = 0.0
        elif f > 1 - 1e-3:
            k0, f = k0 + 1, 0.0
        out.setdefault(k0 + (1 if f > 0 else 0), []).append(FixSlot(i, k0, f, k0 + (1 if f > 0 else 0)))
    return out


def with_track_sigmas(fixes: GnssFixes, white_frac: float, causal: bool, name: str) -> GnssFixes:
    """The fixes with every unknown (NaN) sigma estimated from the track: the white noise it shows,
    over ``white_frac`` (the white share of the receiver's sigma in the graph's Gauss-Markov model;
    1 where the graph takes the fixes as independent). ``causal``: each fix's from fixes up to it.
    The fixes unchanged where every sigma is known; a track too short to tell is refused (a
    ``DataError`` naming the recording ``name``)."""
    unknown_h, unknown_v = ~np.isfinite(fixes.sigma_h_m), ~np.isfinite(fixes.sigma_v_m)
    if not (unknown_h.any() or unknown_v.any()):
        return fixes
    white_h, white_v = white_sigma_m(fixes.t_s, fixes.pos_n_m, causal)
    out = dataclasses.replace(
        fixes,
        sigma_h_m=np.where(unknown_h, white_h / white_frac, fixes.sigma_h_m),
        sigma_v_m=np.where(unknown_v, white_v / white_frac, fixes.sigma_v_m),
    )
    if not (np.isfinite(out.sigma_h_m).all() and np.isfinite(out.sigma_v_m).all()):
        raise DataError(name, "gnss.csv sigma_h_m", f"unknown, and {len(fixes)} fixes are too few to estimate it")
    return out


def fix_noise(fixes: GnssFixes, i: int, inflate: float, floor_m: float, huber_k: float, dim: int = 2):
    """Robust (Huber) noise of fix i: the receiver's sigma x ``inflate``, at least ``floor_m``."""
    sh = max(float(fixes.sigma_h_m[i]) * inflate, floor_m)
    sig = np.full(dim, sh)
    if dim == 3:
        sig[2] = max(float(fixes.sigma_v_m[i]) * inflate, floor_m)
    return gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(huber_k), gtsam.noiseModel.Diagonal.Sigmas(sig)
    )
