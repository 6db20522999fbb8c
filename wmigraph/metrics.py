"""Trajectory metrics (pure functions on arrays in the ENU navigation frame, metres).

PRMSE and TDE exactly as the WMINet paper (eqs. 26-27): PRMSE is the RMS of the horizontal position
error over the N evaluated epochs; TDE = PRMSE / D x 100 with D the trajectory length. ATE and RPE
come from ``evo`` (translation part), on horizontal positions (z set to 0, so "aligned" is an SE(2)
alignment: rotation about z and a planar translation, no scale).
"""

from __future__ import annotations

import numpy as np
from evo.core import metrics as evo_metrics
from evo.core.trajectory import PoseTrajectory3D
from evo.core.units import Unit

#: Ground-truth noise (1-2 cm per 5 Hz epoch) inflates a summed path length at robot speeds of a few
#: cm per epoch; distances travelled are summed over chords of at least this length instead.
DISTANCE_CHORD_M = 0.25


def _chord_walk(xy: np.ndarray, min_chord_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(M,) length counted up to each epoch over chords of at least ``min_chord_m`` (held between
    them), and the last chord's end point."""
    out, total, anchor = np.zeros(len(xy)), 0.0, xy[0]
    for i, p in enumerate(xy[1:], start=1):
        step = float(np.linalg.norm(p - anchor))
        if step >= min_chord_m:
            total, anchor = total + step, p
        out[i] = total
    return out, anchor


def path_length_m(xy: np.ndarray, min_chord_m: float = 0.0) -> float:
    """Length of a horizontal track [m], summed over chords of at least ``min_chord_m``."""
    xy = np.asarray(xy, dtype=float)[:, :2]
    if min_chord_m <= 0:
        return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
    counted, anchor = _chord_walk(xy, min_chord_m)
    return float(counted[-1]) + float(np.linalg.norm(xy[-1] - anchor))


def travelled_m(xy: np.ndarray, min_chord_m: float = DISTANCE_CHORD_M) -> np.ndarray:
    """(M,) distance travelled [m] up to each epoch, counted as :func:`path_length_m` counts it
    (chords of at least ``min_chord_m``; held between them), except that the last element leaves out
    the final partial chord (under ``min_chord_m``) which :func:`path_length_m` adds."""
    return _chord_walk(np.asarray(xy, dtype=float)[:, :2], min_chord_m)[0]


def distance_segments(xy: np.ndarray, length_m: float, min_fraction: float = 0.8) -> list[tuple[int, int]]:
    """Consecutive epoch ranges (first, last; each starts where the previous ends) of a track, each
    ``length_m`` travelled; the last is kept if at least ``min_fraction`` of that."""
    travelled = travelled_m(xy)
    out, start = [], 0
    while start < len(travelled) - 1:
        end = int(np.searchsorted(travelled, travelled[start] + length_m))
        if end >= len(travelled):
            if travelled[-1] - travelled[start] >= min_fraction * length_m:
                out.append((start, len(travelled) - 1))
            break
        out.append((start, end))
        start = end
    return out


def prmse_m(gt_xy: np.ndarray, est_xy: np.ndarray) -> float:
    """Paper eq. 26: sqrt(sum_i |x_i - x^_i|^2 / N), horizontal."""
    d = np.asarray(gt_xy)[:, :2] - np.asarray(est_xy)[:, :2]
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def tde_pct(prmse: float, distance_m: float) -> float:
    """Paper eq. 27: PRMSE / D * 100."""
    return float(100.0 * prmse / distance_m) if distance_m > 0 else float("nan")


def final_error_m(gt_xy: np.ndarray, est_xy: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(gt_xy)[-1, :2] - np.asarray(est_xy)[-1, :2]))


def to_evo(t_s: np.ndarray, xy: np.ndarray, yaw_rad: np.ndarray | None = None) -> PoseTrajectory3D:
    """Planar trajectory as an evo ``PoseTrajectory3D`` (z = 0; orientation = yaw about z)."""
    xy = np.asarray(xy, dtype=float)
    yaw = np.zeros(len(xy)) if yaw_rad is None else np.asarray(yaw_rad, dtype=float)
    quat = np.column_stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)])
    xyz = np.column_stack([xy[:, 0], xy[:, 1], np.zeros(len(xy))])
    return PoseTrajectory3D(positions_xyz=xyz, orientations_quat_wxyz=quat, timestamps=np.asarray(t_s, dtype=float))


def ate_m(t_s, gt_xy, est_xy, aligned: bool = False) -> float:
    """Absolute trajectory error (RMSE of translation) from evo; ``aligned``: SE(2) Umeyama first."""
    ref, est = to_evo(t_s, gt_xy), to_evo(t_s, est_xy)
    if aligned:
        est.align(ref, correct_scale=False)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return float(ape.get_statistic(evo_metrics.StatisticsType.rmse))


def rpe_m(t_s, gt_xy, est_xy, delta_m: float) -> float:
    """Relative position error over ``delta_m`` metres of travel (RMSE), from evo; NaN if too short."""
    ref, est = to_evo(t_s, gt_xy), to_evo(t_s, est_xy)
    if path_length_m(gt_xy, DISTANCE_CHORD_M) < 1.5 * delta_m:
        return float("nan")
    # Pairs from the ground truth's distance, within 2 % of delta (evo's default accepts 10 %).
    rpe = evo_metrics.RPE(
        evo_metrics.PoseRelation.translation_part,
        delta=delta_m,
        delta_unit=Unit.meters,
        all_pairs=True,
        rel_delta_tol=0.02,
        pairs_from_reference=True,
    )
    try:
        rpe.process_data((ref, est))
    except evo_metrics.MetricsException:
        return float("nan")
    return float(rpe.get_statistic(evo_metrics.StatisticsType.rmse))


#: 99 % quantile of chi^2 with 2 degrees of freedom.
CHI2_2DOF_99 = 9.2103


def position_nees(gt_xy: np.ndarray, est_xy: np.ndarray, cov_xy_m2: np.ndarray | None) -> tuple[float, float, int]:
    """(mean NEES, fraction inside the 99 % ellipse, epochs used) of the horizontal position error
    against its covariance, over the epochs where the covariance is known and positive definite
    (ideal: mean 2, fraction 0.99); NaN, NaN, 0 when there are none."""
    if cov_xy_m2 is None:
        return float("nan"), float("nan"), 0
    cov = np.asarray(cov_xy_m2, float)
    ok = np.isfinite(cov).all(axis=(1, 2))
    ok[ok] = np.linalg.det(cov[ok]) > 0
    if not ok.any():
        return float("nan"), float("nan"), 0
    e = (np.asarray(est_xy) - np.asarray(gt_xy))[ok]
    d2 = np.einsum("ni,nij,nj->n", e, np.linalg.inv(cov[ok]), e)
    return float(d2.mean()), float(np.mean(d2 <= CHI2_2DOF_99)), int(ok.sum())


def trajectory_metrics(t_s, gt_xy, est_xy) -> dict:
    """Every metric of the results table for one estimated trajectory."""
    distance = path_length_m(gt_xy, DISTANCE_CHORD_M)
    prmse = prmse_m(gt_xy, est_xy)
    final = final_error_m(gt_xy, est_xy)
    return {
        "distance_m": distance,
        "prmse_m": prmse,
        "tde_pct": tde_pct(prmse, distance),
        "ate_m": ate_m(t_s, gt_xy, est_xy),
        "ate_aligned_m": ate_m(t_s, gt_xy, est_xy, aligned=True),
        "rpe_1m_m": rpe_m(t_s, gt_xy, est_xy, 1.0),
        "rpe_10m_m": rpe_m(t_s, gt_xy, est_xy, 10.0),
        "final_err_m": final,
        "final_err_pct": 100.0 * final / distance if distance > 0 else float("nan"),
    }
