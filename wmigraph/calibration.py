"""Calibrated uncertainty of a network's per-step displacement (wheel frame, forward / lateral).

A network trained with a Gaussian NLL learns a variance that is honest on its training windows and
over-confident elsewhere (it keeps shrinking while the validation NLL rises). The calibration is
fitted on validation recordings the network did not train on, per wheel-frame axis:

    var_cal_m2 = scale * var_pred_m2 + floor_m2 + (rel * |step_pred_m|)^2

by maximum likelihood of the validation residuals (the scale corrects the net's confidence, the
floor what it cannot see at all, the relative term a radius it cannot know, which grows with the
distance rolled). The residuals are against a reference that has noise of its own (each step's
``ref_var_m2``, :func:`wmigraph.windows.reference_step_var_m2`): the fit adds it as known, so the
calibration describes the network's error, not the reference's. Fitted on a validation recording
with a noisy reference (WID trial 06: 2-77 cm a fix), a calibration without it gave the net a
sigma of 0.4-0.6 m a step (its floor alone 8-10 cm) and a variance about 90x too large on a clean
trial (NEES 0.022).

``graph_inflate`` is a separate factor for the graph only: consecutive steps' errors are correlated
(a per-run radius, a slow slip), which a factor graph that treats every step as independent must
be told; it is chosen by running the graph on the validation recordings (``wmigraph calibrate
--graph``), 1 until then.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.optimize import minimize

#: chi^2 with 2 degrees of freedom, 95 %: a consistent 2D step lies inside this ellipse 95 % of the time.
CHI2_2DOF_95 = 5.991
#: Kept below this so that the optimiser never divides by zero [m^2].
_TINY_M2 = 1e-12


@dataclass(frozen=True)
class VarianceCalibration:
    """Per axis (forward, lateral): ``scale`` x predicted variance + ``floor_m2`` + (``rel`` x |step|)^2."""

    scale: tuple[float, float] = (1.0, 1.0)
    floor_m2: tuple[float, float] = (0.0, 0.0)
    rel: tuple[float, float] = (0.0, 0.0)
    graph_inflate: float = 1.0
    #: What the fit saw and what it gave: {"validation": consistency(...), "recordings": [...], ...}.
    report: dict = field(default_factory=dict)

    @property
    def counts_reference_noise(self) -> bool:
        """Fitted with the reference's own step noise counted (since 2026-12-22; an older fit holds
        it in its floor and is fitted again by :func:`wmigraph.training.calibrate_checkpoint`)."""
        return "reference_step_rms_m" in self.report.get("validation", {})

    def apply(self, var_m2: np.ndarray, step_m: np.ndarray) -> np.ndarray:
        """Calibrated (..., 2) variance [m^2] of steps ``step_m`` (..., 2) predicted with ``var_m2``."""
        step_len = np.linalg.norm(step_m, axis=-1, keepdims=True)
        return np.asarray(self.scale) * var_m2 + np.asarray(self.floor_m2) + (np.asarray(self.rel) * step_len) ** 2

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "VarianceCalibration":
        return cls(
            scale=tuple(d["scale"]),
            floor_m2=tuple(d["floor_m2"]),
            rel=tuple(d["rel"]),
            graph_inflate=float(d.get("graph_inflate", 1.0)),
            report=dict(d.get("report", {})),
        )


def _per_axis(ref_var_m2: np.ndarray, n: int) -> np.ndarray:
    """(n, 2) from a reference variance given per step (n,) or per step and axis (n, 2)."""
    ref = np.asarray(ref_var_m2, float).reshape(n, -1)
    return np.broadcast_to(ref, (n, 2))


def consistency(resid_m: np.ndarray, var_m2: np.ndarray, ref_var_m2: np.ndarray | None = None) -> dict:
    """Mean NEES of (N, 2) residuals with diagonal (N, 2) variances (ideal: 2, the dof), the median,
    and the fraction inside the 95 % ellipse (ideal 0.95). ``ref_var_m2`` ((N,) or (N, 2)): the
    reference's own noise variance, added to ``var_m2`` (residuals against a noisy reference)."""
    if ref_var_m2 is not None:
        var_m2 = var_m2 + _per_axis(ref_var_m2, len(var_m2))
    ok = np.isfinite(resid_m).all(axis=1) & np.isfinite(var_m2).all(axis=1)
    nees = np.sum(resid_m[ok] ** 2 / var_m2[ok], axis=1)
    if not len(nees):
        return {"steps": 0, "mean_nees": float("nan"), "median_nees": float("nan"), "inside_95": float("nan")}
    return {
        "steps": int(len(nees)),
        "mean_nees": float(np.mean(nees)),
        "median_nees": float(np.median(nees)),
        "inside_95": float(np.mean(nees <= CHI2_2DOF_95)),
    }


def _fit_axis(r2: np.ndarray, v: np.ndarray, d2: np.ndarray, known: np.ndarray) -> tuple[float, float, float]:
    """ML (scale, floor, rel) of one axis: minimise mean(log s + r^2 / s), s = a v + b + c^2 d^2 +
    ``known`` (the reference's variance), with a, b, c^2 >= 0 (bounded L-BFGS on terms scaled to
    O(1), from three starts: the terms trade off against each other and one start can stall at a
    corner)."""
    unit = max(float(np.mean(r2)), _TINY_M2)
    T = np.column_stack([v, np.ones_like(v), d2])
    m = np.maximum(T.mean(axis=0), 1e-30)
    X, y, k = T / m, r2 / unit, known / unit  # model y = X theta + k, every column O(1)

    def nll(theta):
        s = X @ theta + k + 1e-12
        return float(np.mean(np.log(s) + y / s)), X.T @ (1.0 / s - y / s**2) / len(y)

    best = None
    for x0 in ([1.0, 1e-3, 1e-3], [1e-3, 1.0, 1e-3], [1e-3, 1e-3, 1.0]):
        res = minimize(nll, np.array(x0), jac=True, method="L-BFGS-B", bounds=[(0.0, None)] * 3)
        if best is None or res.fun < best.fun:
            best = res
    a, b, c2 = best.x * unit / m
    return float(a), float(b), float(np.sqrt(c2))


def fit_variance_calibration(
    resid_m: np.ndarray, var_m2: np.ndarray, step_m: np.ndarray, ref_var_m2: np.ndarray | None = None, **report
) -> VarianceCalibration:
    """Fit a :class:`VarianceCalibration` to validation residuals (N, 2) [m] against a reference
    whose own noise variance is ``ref_var_m2`` ((N,) or (N, 2) [m^2]; None: exact), the predicted
    variances (N, 2) [m^2] and the predicted steps (N, 2) [m]; ``report`` is stored with it, next
    to the validation consistency before and after (both against the noisy reference, its noise
    counted)."""
    n = len(resid_m)
    ref = np.zeros((n, 2)) if ref_var_m2 is None else np.array(_per_axis(ref_var_m2, n), float)
    ok = np.isfinite(resid_m).all(axis=1) & np.isfinite(var_m2).all(axis=1) & np.isfinite(step_m).all(axis=1)
    ok &= np.isfinite(ref).all(axis=1)
    if ok.sum() < 10:
        raise ValueError(f"need at least 10 finite validation steps to calibrate, got {int(ok.sum())}")
    r, v, d, ref = resid_m[ok], var_m2[ok], step_m[ok], ref[ok]
    d2 = np.sum(d**2, axis=1)
    fits = [_fit_axis(r[:, i] ** 2, v[:, i], d2, ref[:, i]) for i in range(2)]
    cal = VarianceCalibration(
        scale=(fits[0][0], fits[1][0]), floor_m2=(fits[0][1], fits[1][1]), rel=(fits[0][2], fits[1][2])
    )
    summary = {
        "raw": consistency(r, v, ref),
        "calibrated": consistency(r, cal.apply(v, d), ref),
        "reference_step_rms_m": float(np.sqrt(np.mean(ref))),
        **report,
    }
    return VarianceCalibration(cal.scale, cal.floor_m2, cal.rel, report={"validation": summary})


def with_graph_inflate(cal: VarianceCalibration, inflate: float, **report) -> VarianceCalibration:
    """The same calibration with the graph's inflation set (and what chose it added to the report)."""
    return VarianceCalibration(
        cal.scale, cal.floor_m2, cal.rel, graph_inflate=float(inflate), report={**cal.report, **report}
    )
