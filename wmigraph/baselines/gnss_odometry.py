"""GNSS + wheel odometry without a smoother: the outage baselines.

``gnss_odometry``: where fixes come, the reference point is the fix (antenna moved back by its lever
arm); across a gap in the fixes (an outage, a dropout: anything longer than ``GAP_S``) wheel odometry
restarts from the last fix, with its heading offset and distance scale fitted to the preceding
``FIT_S`` seconds of fixes (the dead-reckoned track aligned to them by a 2-D similarity,
``evo.core.geometry.umeyama_alignment``). ``gnss_odometry_closed``: the same, with the error left at
the gap's end (against the next fix) spread back linearly over the distance travelled in it (the
simplest smoother). Both see only the fixes they are handed; neither knows where the outages are.
"""

from __future__ import annotations

import numpy as np
from evo.core.geometry import umeyama_alignment

from wmigraph.baselines import Protocol
from wmigraph.baselines.odometry import chassis_yaw_at, rolled_distance_m
from wmigraph.errors import DataError
from wmigraph.frames import rot_z
from wmigraph.recording import Recording
from wmigraph.trajectory import Trajectory

#: A pause between fixes longer than this is bridged by odometry [s] (fixes come at 1-10 Hz).
GAP_S = 2.5
#: The fixes before a gap that fit the odometry's heading and scale [s].
FIT_S = 60.0
#: Fewer metres than this travelled in the fit window: heading and scale stay nominal.
MIN_FIT_M = 3.0


def _reference_fixes(rec: Recording, yaw_rad_at):
    f = rec.gnss
    if f is None or not len(f):
        raise DataError(rec.name, "gnss.csv", "missing: gnss_odometry needs GNSS fixes")
    yaw = yaw_rad_at(f.t_s)
    lever = np.array([rot_z(y)[:2, :2] @ f.lever_arm_b_m[:2] for y in yaw])
    return f.t_s, f.pos_n_m[:, :2] - lever


def _odometry_track(t_s, dist_m, yaw_rad, x0, scale, dyaw) -> np.ndarray:
    """Dead reckoning from x0 at t_s[0] with distances x ``scale`` along heading + ``dyaw``."""
    steps = np.diff(dist_m) * scale
    mid = 0.5 * (yaw_rad[1:] + yaw_rad[:-1]) + dyaw
    return np.vstack([x0, x0 + np.cumsum(np.column_stack([steps * np.cos(mid), steps * np.sin(mid)]), axis=0)])


def _fit(t_fix, ref_fix, t_s, dist_m, yaw_rad, t_end_s):
    """(heading offset [rad], distance scale) of odometry against the fixes in the FIT_S before t_end_s."""
    sel = (t_fix >= t_end_s - FIT_S) & (t_fix <= t_end_s)
    if sel.sum() < 3:
        return 0.0, 1.0
    d = np.interp(t_fix[sel], t_s, dist_m)
    if d[-1] - d[0] < MIN_FIT_M:
        return 0.0, 1.0
    y = np.interp(t_fix[sel], t_s, yaw_rad)
    track = _odometry_track(t_fix[sel], d, y, np.zeros(2), 1.0, 0.0)
    R, _, c = umeyama_alignment(track.T, ref_fix[sel].T, with_scale=True)
    return float(np.arctan2(R[1, 0], R[0, 0])), float(np.clip(c, 0.8, 1.25))


def _run(rec: Recording, proto: Protocol, closed: bool) -> Trajectory:
    t = proto.t_s
    yaw = chassis_yaw_at(rec, t, proto.yaw0_rad)
    dist = rolled_distance_m(rec, t)
    t_fix, ref_fix = _reference_fixes(rec, lambda ts: np.interp(ts, t, yaw))
    xy = np.column_stack([np.interp(t, t_fix, ref_fix[:, a]) for a in (0, 1)])
    # Before the first fix: odometry from the protocol's start.
    before = t < t_fix[0]
    if before.any():
        n = int(before.sum()) + 1
        xy[:n] = _odometry_track(t[:n], dist[:n], yaw[:n], proto.xy0_n_m, 1.0, 0.0)
    gaps = np.flatnonzero(np.diff(t_fix) > GAP_S)
    bounds = [(t_fix[i], t_fix[i + 1], i + 1) for i in gaps] + [(t_fix[-1], np.inf, None)]
    for a, b, nxt in bounds:
        sel = np.flatnonzero((t >= a) & (t <= b))
        if len(sel) < 2:
            continue
        dyaw, scale = _fit(t_fix, ref_fix, t, dist, yaw, a)
        x0 = ref_fix[np.searchsorted(t_fix, a)]
        ts = np.concatenate([[a], t[sel]])
        track = _odometry_track(ts, np.interp(ts, t, dist), np.interp(ts, t, yaw), x0, scale, dyaw)[1:]
        if closed and nxt is not None:
            end = np.concatenate([[a], t[sel], [b]])
            full = _odometry_track(end, np.interp(end, t, dist), np.interp(end, t, yaw), x0, scale, dyaw)
            miss = ref_fix[nxt] - full[-1]
            travelled = np.interp(t[sel], t, dist) - np.interp(a, t, dist)
            total = np.interp(b, t, dist) - np.interp(a, t, dist)
            w = travelled / total if abs(total) > 1e-6 else (t[sel] - a) / (b - a)
            track = track + w[:, None] * miss
        xy[sel] = track
    return Trajectory(t, xy, yaw)


def gnss_odometry(rec: Recording, proto: Protocol, models=None) -> Trajectory:
    return _run(rec, proto, closed=False)


def gnss_odometry_closed(rec: Recording, proto: Protocol, models=None) -> Trajectory:
    return _run(rec, proto, closed=True)
