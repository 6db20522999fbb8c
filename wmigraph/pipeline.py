"""The evaluation pipeline: recordings -> every method -> metrics -> results folder.

``EvaluationPipeline(...).run()`` writes, atomically (temporary folder renamed when complete)::

    RESULTS/metrics.csv                          one row per recording and method
    RESULTS/trajectories/<recording>/<method>.tum, gt.tum     (TUM; evo_ape tum reads them)
    RESULTS/report.md                            paper-style tables, ours beside the paper's
    RESULTS/figures/                             trajectories, error over time, PRMSE bars
    RESULTS/config.yaml                          everything needed to rerun
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
import yaml
from tqdm import tqdm

import wmigraph
from wmigraph.atomic import atomic_dir
from wmigraph.baselines import Protocol
from wmigraph.baselines.morpinet import morpinet
from wmigraph.baselines.networks import wminet, wminet_hi, wminet_wc
from wmigraph.baselines.odometry import wheel_odometry, wheel_odometry_diff
from wmigraph.baselines.wmin import wmin_2d, wmin_3d
from wmigraph.datasets import load_recordings
from wmigraph.graph import methods as graph
from wmigraph.errors import WmigraphError
from wmigraph.metrics import distance_segments, prmse_m, trajectory_metrics
from wmigraph.recording import slice_recording
from wmigraph.report import write_figures, write_report
from wmigraph.trajectory import Trajectory, write_tum

#: method name -> (function, checkpoint types it needs)
METHODS = {
    "wmin_2d": (wmin_2d, ()),
    "wmin_3d": (wmin_3d, ()),
    "wheel_odometry": (wheel_odometry, ()),
    "wheel_odometry_diff": (wheel_odometry_diff, ()),
    "morpinet": (morpinet, ("dnet",)),
    "wminet": (wminet, ("wminet",)),
    "wminet_wc": (wminet_wc, ("wminet_wc",)),
    "wminet_hi": (wminet_hi, ("wminet_hi",)),
    "graph_batch": (graph.graph_batch, ("wminet_hi",)),
    "graph_isam2": (graph.graph_isam2, ("wminet_hi",)),
    "graph_isam2_final": (graph.graph_isam2_final, ("wminet_hi",)),
    "graph_no_wc": (graph.graph_no_wc, ("wminet_hi",)),
    "graph_no_imu": (graph.graph_no_imu, ("wminet_hi",)),
    "graph_no_nn": (graph.graph_no_nn, ()),
    "graph_no_physics": (graph.graph_no_physics, ("wminet_hi",)),
    "graph_no_heading": (graph.graph_no_heading, ("wminet_hi",)),
    "graph_chassis": (graph.graph_chassis, ("dnet",)),
    "graph_chassis_isam2": (graph.graph_chassis_isam2, ("dnet",)),
    "graph_chassis_isam2_final": (graph.graph_chassis_isam2_final, ("dnet",)),
}
#: The issue's columns in its order, then the RPE columns and the PRMSE against the (RTK-noisy)
#: gt.csv. Every other column scores against the simulator's exact truth where a recording has one.
METRIC_COLUMNS = ["recording", "method", "distance_m", "prmse_m", "tde_pct", "ate_m", "ate_aligned_m", "final_err_m",
                  "final_err_pct", "runtime_s", "rpe_1m_m", "rpe_10m_m", "prmse_rtk_m"]


def load_models(models_dir: str | Path | None, kinds: set[str]) -> dict:
    """Checkpoints ``<kind>.pt`` from ``models_dir``, each checked to be of its model type."""
    from wmigraph.training import load_model

    if not kinds:
        return {}
    if models_dir is None:
        raise WmigraphError(f"the chosen methods need checkpoints ({', '.join(sorted(kinds))}): pass --models")
    folder = Path(models_dir)
    if not folder.is_dir():
        raise WmigraphError(f"{folder}: no such models folder")
    return {kind: load_model(folder / f"{kind}.pt", expected_type=kind) for kind in sorted(kinds)}


def data_quality(recs) -> dict:
    """What each adapter reported of a recording: time synchronisation, repaired defects, missing
    files (recorded in config.yaml; defects and missing files are also printed)."""
    keys = ("sync", "defects", "missing_files")
    return {r.name: _plain({k: r.meta[k] for k in keys if r.meta.get(k)}) for r in recs
            if any(r.meta.get(k) for k in keys)}


def _plain(x):
    """numpy scalars and tuples -> YAML-safe Python values."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x.item() if hasattr(x, "item") else x


def _quality_line(q: dict) -> str:
    parts = []
    if q.get("missing_files"):
        parts.append(f"missing {', '.join(q['missing_files'])}")
    for name, d in (q.get("defects") or {}).items():
        parts.append(f"{name}: {d.get('bad_samples', 0)} bad samples, {d.get('interpolated_samples', 0)} interpolated, "
                     f"largest gap {d.get('largest_gap_samples', 0)}")
    return "; ".join(parts)


@dataclass
class EvaluationPipeline:
    data: str
    out: Path
    models_dir: Path | None = None
    methods: list[str] = field(default_factory=lambda: list(METHODS))
    overwrite: bool = False
    progress: bool = True
    #: Evaluate consecutive pieces of this many metres travelled (each from its own ground-truth
    #: start) instead of whole recordings: the published MoRPINet figures are for 25 m missions.
    segment_m: float | None = None
    #: IMU data each piece keeps from before its start, for a filter's warm-up (MoRPINet's AHRS).
    segment_preroll_s: float = 5.0

    def __post_init__(self):
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise WmigraphError(f"unknown method(s) {unknown}; known: {', '.join(METHODS)}")

    def _recordings(self):
        recs = load_recordings(self.data)
        tests = [r for r in recs if r.split == "test"]
        chosen = tests if tests else recs  # unlabelled data: evaluate everything
        for r in chosen:
            Protocol.from_recording(r)  # refuse a recording without ground truth before any work
        if self.segment_m:
            if self.segment_m <= 0:
                raise WmigraphError(f"--segment-m must be positive, got {self.segment_m}")
            chosen = [slice_recording(r, i0, i1, self.segment_preroll_s, f"{r.name}_s{j:02d}")
                      for r in chosen for j, (i0, i1) in enumerate(distance_segments(r.ground_truth.score_xy_n_m, self.segment_m))]
            if not chosen:
                raise WmigraphError(f"{self.data}: no recording is {self.segment_m} m long")
        return chosen

    def run(self) -> pd.DataFrame:
        recs = self._recordings()
        quality = data_quality(recs)
        for name, q in quality.items():
            if q.get("defects") or q.get("missing_files"):
                tqdm.write(f"{name}: {_quality_line(q)}", file=sys.stderr)
        models = load_models(self.models_dir, {k for m in self.methods for k in METHODS[m][1]})
        rows, trajectories = [], {}
        jobs = [(r, m) for r in recs for m in self.methods]
        for rec, method in tqdm(jobs, desc="evaluate", unit="run", disable=not self.progress):
            proto = Protocol.from_recording(rec)
            t0 = time.perf_counter()
            traj = METHODS[method][0](rec, proto, models)
            runtime = time.perf_counter() - t0 if traj.runtime_s is None else traj.runtime_s
            gt = rec.ground_truth
            rows.append({"recording": rec.name, "method": method,
                         **trajectory_metrics(proto.t_s, gt.score_xy_n_m, traj.xy_n_m), "runtime_s": runtime,
                         "prmse_rtk_m": prmse_m(gt.pos_n_m[:, :2], traj.xy_n_m)})
            trajectories[(rec.name, method)] = traj
        table = pd.DataFrame(rows, columns=METRIC_COLUMNS)
        with atomic_dir(self.out, overwrite=self.overwrite) as tmp:
            table.to_csv(tmp / "metrics.csv", index=False, float_format="%.6g")
            for rec in recs:
                folder = tmp / "trajectories" / rec.name
                folder.mkdir(parents=True)
                gt = rec.ground_truth
                exact = gt.exact_xy_n_m is not None
                write_tum(folder / "gt.tum", Trajectory(gt.t_s, gt.score_xy_n_m, gt.exact_yaw_rad if exact else gt.yaw_rad))
                for method in self.methods:
                    write_tum(folder / f"{method}.tum", trajectories[(rec.name, method)])
            write_report(tmp / "report.md", table, self.methods)
            write_figures(tmp / "figures", recs, trajectories, table, self.methods)
            (tmp / "config.yaml").write_text(yaml.safe_dump({
                "wmigraph_version": wmigraph.__version__,
                "command": f"wmigraph evaluate --data {self.data} --models {self.models_dir} --out {self.out} "
                           f"--methods {','.join(self.methods)}" + (f" --segment-m {self.segment_m}" if self.segment_m else ""),
                "data": str(self.data),
                "models": None if self.models_dir is None else str(self.models_dir),
                "checkpoints": {k: {"data_fingerprint": c["data_fingerprint"], "train_config": c["train_config"]}
                                for k, (_, c) in models.items()},
                "methods": self.methods,
                "segment_m": self.segment_m,
                "segment_preroll_s": self.segment_preroll_s if self.segment_m else None,
                "recordings": [r.name for r in recs],
                "data_quality": quality,
                "graph_config_from_vehicle": {r.name: r.meta["graph_config"] for r in recs if r.meta.get("graph_config")},
                "protocol": "initial position and yaw from the ground truth's first epoch; metrics on the reference point "
                            "(against the simulator's noise-free truth where a recording has one; prmse_rtk_m: gt.csv)",
            }, sort_keys=False))
        return table
