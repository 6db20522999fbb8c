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

from wmigraph.baselines.morpinet import morpinet
from wmigraph.baselines.odometry import wheel_odometry
from wmigraph.errors import DataError
from wmigraph.frames import rot_z
from wmigraph.protocol import Protocol
from wmigraph.recording import Recording
from wmigraph.trajectory import Trajectory, point_to_reference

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
    return f.t_s, point_to_reference(f.pos_n_m[:, :2], yaw_rad_at(f.t_s), f.lever_arm_b_m)


def _fit(t_fix, ref_fix, t_s, track_xy, t_end_s):
    """(rotation [rad], scale) that map ``track_xy``'s motion onto the fixes in the FIT_S before
    t_end_s (2-D similarity, least squares); (0, 1) with too few fixes or metres."""
    sel = (t_fix >= t_end_s - FIT_S) & (t_fix <= t_end_s)
    if sel.sum() < 3:
        return 0.0, 1.0
    track = np.column_stack([np.interp(t_fix[sel], t_s, track_xy[:, a]) for a in (0, 1)])
    if np.linalg.norm(np.diff(track, axis=0), axis=1).sum() < MIN_FIT_M:
        return 0.0, 1.0
    R, _, c = umeyama_alignment(track.T, ref_fix[sel].T, with_scale=True)
    return float(np.arctan2(R[1, 0], R[0, 0])), float(np.clip(c, 0.8, 1.25))


def restarted(rec: Recording, t_s: np.ndarray, track_xy: np.ndarray, yaw_rad: np.ndarray, closed: bool) -> np.ndarray:
    """A dead-reckoned reference-point track restarted at every gap in the fixes: the fix itself
    where fixes come (antenna moved back by the lever arm), across a gap the track's motion from the
    last fix, turned and scaled as fitted to the preceding FIT_S of fixes; ``closed``: the error
    left at the gap's end spread back linearly over the distance travelled in it. Before the first
    fix, the track as it is."""
    t_fix, ref_fix = _reference_fixes(rec, lambda ts: np.interp(ts, t_s, yaw_rad))
    at = lambda ts: np.column_stack([np.interp(ts, t_s, track_xy[:, a]) for a in (0, 1)])  # noqa: E731
    xy = np.column_stack([np.interp(t_s, t_fix, ref_fix[:, a]) for a in (0, 1)])
    before = t_s < t_fix[0]
    xy[before] = track_xy[before]
    gaps = np.flatnonzero(np.diff(t_fix) > GAP_S)
    for a, b, nxt in [(t_fix[i], t_fix[i + 1], i + 1) for i in gaps] + [(t_fix[-1], np.inf, None)]:
        sel = np.flatnonzero((t_s > a) & (t_s < b))  # at a and b the fixes themselves
        if not len(sel):
            continue
        turn, scale = _fit(t_fix, ref_fix, t_s, track_xy, a)
        R = scale * rot_z(turn)[:2, :2]
        x0, p0 = ref_fix[np.searchsorted(t_fix, a)], at([a])[0]
        moved = x0 + (track_xy[sel] - p0) @ R.T
        if closed and nxt is not None:
            miss = ref_fix[nxt] - (x0 + (at([b])[0] - p0) @ R.T)
            step = np.linalg.norm(np.diff(np.vstack([p0, track_xy[sel], at([b])]), axis=0), axis=1)
            travelled = np.cumsum(step)[:-1]
            w = travelled / step.sum() if step.sum() > 1e-6 else (t_s[sel] - a) / (b - a)
            moved = moved + w[:, None] * miss
        xy[sel] = moved
    return xy


def _run(rec: Recording, proto: Protocol, closed: bool) -> Trajectory:
    t = proto.t_s
    odo = wheel_odometry(rec, proto)
    return Trajectory(t, restarted(rec, t, odo.xy_n_m, odo.yaw_rad, closed), odo.yaw_rad)


def gnss_odometry(rec: Recording, proto: Protocol, models=None) -> Trajectory:
    return _run(rec, proto, closed=False)


def gnss_odometry_closed(rec: Recording, proto: Protocol, models=None) -> Trajectory:
    return _run(rec, proto, closed=True)


def morpinet_restarted(rec: Recording, proto: Protocol, models: dict) -> Trajectory:
    """MoRPINet (D-Net distance, AHRS heading) restarted at every gap in the fixes as above."""
    track = morpinet(rec, proto, models)
    return Trajectory(proto.t_s, restarted(rec, proto.t_s, track.xy_n_m, track.yaw_rad, closed=False), track.yaw_rad)
