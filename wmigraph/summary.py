"""One-line-per-recording summaries (duration, distance, spin rates) used by ``check`` and ``demo``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from wmigraph.recording import Recording


def summarize(rec: Recording) -> dict:
    gt = rec.ground_truth
    first = next(iter(rec.imus.values()))
    wheel_spin = [np.abs(s.gyr_radps @ np.asarray(s.mounting.spin_axis_sensor)).max() for s in rec.wheel_imus.values()]
    return {
        "recording": rec.name,
        "split": rec.split or "",
        "duration_s": float(first.t_s[-1] - first.t_s[0]),
        "imus": ",".join(rec.imus),
        "gt_epochs": len(gt) if gt is not None else 0,
        "distance_m": float(np.linalg.norm(np.diff(gt.pos_n_m[:, :2], axis=0), axis=1).sum())
        if gt is not None
        else np.nan,
        "max_spin_radps": float(max(wheel_spin)) if wheel_spin else np.nan,
    }


def summarize_recordings(data: str | Path) -> pd.DataFrame:
    """Read (and so validate) every recording named by ``data`` (a folder or ``<dataset>:PATH``)."""
    from wmigraph.datasets import load_recordings

    return pd.DataFrame([summarize(r) for r in load_recordings(data)])
