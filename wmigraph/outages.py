"""The GNSS outage protocol (pure functions): which fixes a method is handed, and how it is scored
on the epochs it was not.

An outage schedule is ``LEN:PERIOD[:FIRST]`` (outages of LEN s every PERIOD s, the first FIRST s
after the recording's first epoch; FIRST defaults to PERIOD) or an explicit list ``A-B,C-D`` of
[start, end] seconds after the first epoch. Only outages that end inside the recording are kept.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from wmigraph.errors import WmigraphError
from wmigraph.metrics import DISTANCE_CHORD_M, path_length_m
from wmigraph.recording import Recording

OUTAGE_COLUMNS = [
    "recording",
    "method",
    "outage_start_s",
    "outage_len_s",
    "distance_m",
    "max_err_m",
    "final_err_m",
    "max_err_pct",
]


@dataclass(frozen=True)
class OutageSchedule:
    """Either periodic (``length_s``, ``period_s``, ``first_s``) or explicit ``intervals_s``,
    relative to a recording's first epoch [s]."""

    length_s: float | None = None
    period_s: float | None = None
    first_s: float | None = None
    intervals_s: tuple[tuple[float, float], ...] = ()

    @classmethod
    def parse(cls, text: str) -> "OutageSchedule":
        text = text.strip()
        try:
            if ":" in text:
                parts = [float(p) for p in text.split(":")]
                if len(parts) not in (2, 3):
                    raise ValueError
                length, period = parts[0], parts[1]
                first = parts[2] if len(parts) == 3 else period
                if length <= 0 or period <= length or first < 0:
                    raise WmigraphError(f"--gnss-outages {text!r}: needs 0 < LEN < PERIOD and FIRST >= 0")
                return cls(length, period, first)
            intervals = []
            for item in text.split(","):
                a, b = (float(v) for v in item.split("-"))
                if not 0 <= a < b:
                    raise WmigraphError(f"--gnss-outages {text!r}: interval {item!r} needs 0 <= START < END")
                intervals.append((a, b))
            return cls(intervals_s=tuple(sorted(intervals)))
        except ValueError:
            raise WmigraphError(
                f"--gnss-outages {text!r}: expected LEN:PERIOD[:FIRST] or START-END[,START-END...] in seconds"
            ) from None

    def intervals(self, t0_s: float, t_end_s: float) -> np.ndarray:
        """(n, 2) absolute [start, end] [s] of the outages that end by ``t_end_s``."""
        if self.period_s is not None:
            starts = np.arange(t0_s + self.first_s, t_end_s, self.period_s)
            iv = np.column_stack([starts, starts + self.length_s])
        else:
            iv = np.array(self.intervals_s, float).reshape(-1, 2) + t0_s
        return iv[iv[:, 1] <= t_end_s + 1e-9]

    def __str__(self) -> str:
        if self.period_s is not None:
            return f"{self.length_s:g}:{self.period_s:g}:{self.first_s:g}"
        return ",".join(f"{a:g}-{b:g}" for a, b in self.intervals_s)


def in_outage(t_s: np.ndarray, intervals_s: np.ndarray) -> np.ndarray:
    """(N,) bool: the times inside any outage [start, end]."""
    t = np.asarray(t_s, float)
    out = np.zeros(len(t), bool)
    for a, b in intervals_s:
        out |= (t >= a) & (t <= b)
    return out


def withhold(rec: Recording, intervals_s: np.ndarray) -> Recording:
    """The recording as a method sees it: its GNSS fixes outside the outages only (everything else,
    the cached per-recording analysis included, shared)."""
    if rec.gnss is None:
        return rec
    return dataclasses.replace(rec, gnss=rec.gnss.select(~in_outage(rec.gnss.t_s, intervals_s)))


def outage_errors(
    t_s: np.ndarray, truth_xy_n_m: np.ndarray, est_xy_n_m: np.ndarray, intervals_s: np.ndarray
) -> list[dict]:
    """Per outage: its start and length [s], the distance travelled in it [m] (truth), the largest
    and the last horizontal error at the epochs inside it [m], and the largest as % of the distance."""
    rows = []
    err = np.linalg.norm(np.asarray(est_xy_n_m) - np.asarray(truth_xy_n_m), axis=1)
    for a, b in intervals_s:
        sel = np.flatnonzero((t_s >= a) & (t_s <= b))
        if len(sel) < 2:
            continue
        dist = path_length_m(truth_xy_n_m[sel], DISTANCE_CHORD_M)
        e = err[sel]
        rows.append(
            {
                "outage_start_s": float(a - t_s[0]),
                "outage_len_s": float(b - a),
                "distance_m": dist,
                "max_err_m": float(e.max()),
                "final_err_m": float(e[-1]),
                "max_err_pct": 100.0 * float(e.max()) / dist if dist > 0 else float("nan"),
            }
        )
    return rows
