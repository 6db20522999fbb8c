"""The evaluation pipeline: recordings -> every method -> metrics -> results folder.

``EvaluationPipeline(...).run()`` writes, atomically (temporary folder renamed when complete)::

    RESULTS/metrics.csv                          one row per recording and method
    RESULTS/outages.csv                          with GNSS outages: one row per recording, method, outage
    RESULTS/calibration.csv                      what GNSS-aided graphs estimated of the vehicle, with std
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

import numpy as np
import pandas as pd
import yaml
from tqdm import tqdm

import wmigraph
from wmigraph.atomic import atomic_dir, check_writable_dir
from wmigraph.baselines.gnss_odometry import (
    gnss_odometry,
    gnss_odometry_closed,
    morpinet_restarted,
)
from wmigraph.baselines.morpinet import morpinet
from wmigraph.baselines.networks import wminet, wminet_hi, wminet_wc
from wmigraph.baselines.odometry import wheel_odometry, wheel_odometry_diff
from wmigraph.baselines.wmin import wmin_2d, wmin_3d
from wmigraph.datasets import load_recordings
from wmigraph.errors import WmigraphError, reason_of
from wmigraph.execution import Executor, Unit, make_executor, run_units
from wmigraph.graph import methods as graph
from wmigraph.metrics import (
    distance_segments,
    position_nees,
    prmse_m,
    trajectory_metrics,
)
from wmigraph.outages import OUTAGE_COLUMNS, OutageSchedule, outage_errors, withhold
from wmigraph.protocol import Protocol
from wmigraph.recording import slice_recording
from wmigraph.report import write_figures, write_report
from wmigraph.rest import rests_of
from wmigraph.resume import ResultStore, file_fingerprint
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
    "graph_no_gate": (graph.graph_no_gate, ("wminet_hi",)),
    "graph_chassis": (graph.graph_chassis, ("dnet",)),
    "graph_chassis_isam2": (graph.graph_chassis_isam2, ("dnet",)),
    "graph_chassis_isam2_final": (graph.graph_chassis_isam2_final, ("dnet",)),
    "gnss_odometry": (gnss_odometry, ()),
    "gnss_odometry_closed": (gnss_odometry_closed, ()),
    "morpinet_restarted": (morpinet_restarted, ("dnet",)),
    "graph_gnss": (graph.graph_gnss, ()),
    "graph_gnss_isam2": (graph.graph_gnss_isam2, ()),
    "graph_chassis_gnss": (graph.graph_chassis_gnss, ("dnet",)),
    "graph_chassis_gnss_isam2": (graph.graph_chassis_gnss_isam2, ("dnet",)),
    "gnss_ins_chassis": (graph.gnss_ins_chassis, ()),
    "gnss_ins_chassis_isam2": (graph.gnss_ins_chassis_isam2, ()),
}
#: Methods that read GNSS fixes: the default list has them only under the outage protocol.
GNSS_METHODS = [m for m in METHODS if "gnss" in m or m == "morpinet_restarted"]


def default_methods(gnss_outages: bool) -> list[str]:
    return [m for m in METHODS if gnss_outages or m not in GNSS_METHODS]


#: The issue's columns in its order, then the RPE columns and the PRMSE against the (RTK-noisy)
#: gt.csv. Every other column scores against the simulator's exact truth where a recording has one.
METRIC_COLUMNS = [
    "recording",
    "method",
    "distance_m",
    "prmse_m",
    "tde_pct",
    "ate_m",
    "ate_aligned_m",
    "final_err_m",
    "final_err_pct",
    "runtime_s",
    "rpe_1m_m",
    "rpe_10m_m",
    "prmse_rtk_m",
    "nees_mean",
    "nees_inside_99",
    "status",
    "reason",
    "notes",
]


CALIBRATION_COLUMNS = ["recording", "method", "t_s", "quantity", "value", "std", "unit"]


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
    """What is known of each recording's data: the adapter's time synchronisation, the wheel IMU
    clocks' fit against the chassis IMU's, repaired defects and gaps, missing files and dropped
    IMUs, and the rests detected in it (recorded in config.yaml; defects, missing and dropped IMUs
    and re-stamped clocks are also printed)."""
    keys = ("sync", "clock_alignment", "defects", "missing_files", "dropped_imus")
    out = {}
    for r in recs:
        q = {k: r.meta[k] for k in keys if r.meta.get(k)}
        q["rests"] = rests_of(r).summary()
        if r.gnss is not None and len(r.gnss):
            unknown = int((~np.isfinite(r.gnss.sigma_h_m) | ~np.isfinite(r.gnss.sigma_v_m)).sum())
            if unknown:  # a receiver that gives no accuracy: the graphs estimate it from the track
                q["gnss_unknown_sigmas"] = unknown
        out[r.name] = _plain(q)
    return out


def _plain(x):
    """numpy scalars and tuples -> YAML-safe Python values."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x.item() if hasattr(x, "item") else x


def _quality_line(q: dict) -> str:
    parts = []
    if q.get("gnss_unknown_sigmas"):
        parts.append(f"{q['gnss_unknown_sigmas']} GNSS fixes without a sigma (estimated from the track)")
    if q.get("missing_files"):
        parts.append(f"missing {', '.join(q['missing_files'])}")
    for name, why in (q.get("dropped_imus") or {}).items():
        parts.append(f"dropped {name} ({why})")
    for name, fit in (q.get("clock_alignment") or {}).items():
        if fit.get("applied"):
            parts.append(
                f"{name}: clock re-stamped onto the chassis IMU's ({fit['drift_ppm']:+.0f} ppm, "
                f"up to {1e3 * fit['largest_offset_s']:.0f} ms)"
            )
    for name, d in (q.get("defects") or {}).items():
        if name == "gnss":  # fixes, not samples
            parts.append(
                f"gnss: {d.get('bad_fixes', 0)} bad fixes dropped" + (f" ({d['dropped']})" if "dropped" in d else "")
            )
            continue
        parts.append(
            f"{name}: {d.get('bad_samples', 0)} bad samples, {d.get('interpolated_samples', 0)} interpolated, "
            f"{d.get('gaps', 0)} gap(s) kept ({d.get('gap_total_s', 0)} s)"
        )
    return "; ".join(parts)


@dataclass
class EvaluationPipeline:
    data: str
    out: Path
    models_dir: Path | None = None
    methods: list[str] = field(default_factory=lambda: default_methods(False))
    overwrite: bool = False
    progress: bool = True
    #: Evaluate consecutive pieces of this many metres travelled (each from its own ground-truth
    #: start) instead of whole recordings: the published MoRPINet figures are for 25 m missions.
    segment_m: float | None = None
    #: IMU data each piece keeps from before its start, for a filter's warm-up (MoRPINet's AHRS).
    segment_preroll_s: float = 5.0
    #: GNSS outage protocol (``LEN:PERIOD[:FIRST]`` or ``A-B,C-D``; :mod:`wmigraph.outages`):
    #: methods are handed the fixes outside the outages only and scored on the epochs inside them.
    gnss_outages: str | None = None
    #: Where the units of work run (:mod:`wmigraph.execution`); None: in this process.
    executor: Executor | None = None
    #: Reuse the (recording, method) results an interrupted run of the same command left beside
    #: ``out`` (same recording data, checkpoints and code; :mod:`wmigraph.resume`).
    resume: bool = False
    #: Draw the figures (``figures/``: a fifth to a third of the run on a short recording).
    figures: bool = True

    def __post_init__(self):
        self.refused: list[tuple[str, str]] = []  # (recording, reason): not evaluated
        self.failed: list[tuple[str, str, str]] = []  # (recording, method, reason)
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise WmigraphError(f"unknown method(s) {unknown}; known: {', '.join(METHODS)}")
        self.schedule = OutageSchedule.parse(self.gnss_outages) if self.gnss_outages else None

    def _recordings(self):
        """The recordings to evaluate; those that cannot be used go to ``self.refused`` as (name,
        reason), and the run goes on without them (an error only when none is left)."""
        self.refused = []
        recs = load_recordings(self.data, refused=self.refused, tests_only=True)
        tests = [r for r in recs if r.split == "test"]
        chosen = tests if tests else recs  # unlabelled data: evaluate everything
        usable = []
        for r in chosen:
            try:
                Protocol.from_recording(r)  # refuse a recording without ground truth before any work
                usable.append(r)
            except WmigraphError as exc:
                self.refused.append((r.name, str(exc)))
        chosen = usable
        if not chosen:
            why = "; ".join(f"{n}: {reason}" for n, reason in self.refused) or "no recordings"
            raise WmigraphError(f"{self.data}: nothing usable to evaluate ({why})")
        if self.segment_m:
            if self.segment_m <= 0:
                raise WmigraphError(f"--segment-m must be positive, got {self.segment_m}")
            chosen = [
                slice_recording(r, i0, i1, self.segment_preroll_s, f"{r.name}_s{j:02d}")
                for r in chosen
                for j, (i0, i1) in enumerate(distance_segments(r.ground_truth.score_xy_n_m, self.segment_m))
            ]
            if not chosen:
                raise WmigraphError(f"{self.data}: no recording is {self.segment_m} m long")
        return chosen

    def run(self) -> pd.DataFrame:
        check_writable_dir(self.out, self.overwrite)  # now, not after the work
        recs = self._recordings()
        for name, reason in self.refused:
            tqdm.write(f"refused {name}: {reason}", file=sys.stderr)
        quality = data_quality(recs)
        for name, q in quality.items():
            restamped = any(f.get("applied") for f in (q.get("clock_alignment") or {}).values())
            if restamped or any(q.get(k) for k in ("defects", "missing_files", "dropped_imus", "gnss_unknown_sigmas")):
                tqdm.write(f"{name}: {_quality_line(q)}", file=sys.stderr)
        models = load_models(self.models_dir, {k for m in self.methods for k in METHODS[m][1]})
        outage_s = {r.name: self._outages(r) for r in recs}  # recording -> (n, 2) intervals, or None
        store = ResultStore.beside(self.out, resume=self.resume)
        keys = {
            (r.name, m): store.key(r, m, self._model_fingerprints(m), outage_s[r.name])
            for r in recs
            for m in self.methods
        }
        results = {rm: store.get(k) for rm, k in keys.items()} if self.resume else {}
        results = {rm: v for rm, v in results.items() if v is not None}
        if results:
            tqdm.write(
                f"resume: {len(results)} of {len(keys)} (recording, method) results reused from {store.folder}",
                file=sys.stderr,
            )
        todo = sorted(
            ((r, g) for r in recs for g in unit_groups([m for m in self.methods if (r.name, m) not in results])),
            key=lambda rg: -cost_hint(rg[1]),
        )  # stable: recordings and methods in order within a cost
        units = [Unit(f"{r.name}/{'+'.join(g)}", evaluate_methods, (r, outage_s[r.name], g, models)) for r, g in todo]

        def save(outcome):
            rec_name = outcome.key.rsplit("/", 1)[0]
            for res in outcome.value if outcome.ok else []:
                if res.row["status"] == "ok":
                    store.put(keys[(rec_name, res.row["method"])], res)
                else:
                    tqdm.write(f"{rec_name}: {res.row['method']} failed: {res.row['reason']}", file=sys.stderr)
            if not outcome.ok:
                tqdm.write(f"{outcome.key} failed: {outcome.error}", file=sys.stderr)

        executor = self.executor or make_executor(0)
        for outcome, (rec, group) in zip(run_units(executor, units, "evaluate", self.progress, save), todo):
            for i, method in enumerate(group):
                results[(rec.name, method)] = (
                    outcome.value[i]
                    if outcome.ok
                    else MethodResult(
                        {
                            "recording": rec.name,
                            "method": method,
                            "runtime_s": np.nan,
                            "status": "failed",
                            "reason": outcome.error,
                            "notes": "",
                        }
                    )
                )
        ordered = [results[(r.name, m)] for r in recs for m in self.methods]
        rows = [res.row for res in ordered]
        trajectories = {
            (res.row["recording"], res.row["method"]): res.trajectory for res in ordered if res.trajectory is not None
        }
        outage_rows = [o for res in ordered for o in res.outages]
        calibration = [c for res in ordered for c in res.calibration]
        table = pd.DataFrame(rows, columns=METRIC_COLUMNS)
        outages = pd.DataFrame(outage_rows, columns=OUTAGE_COLUMNS) if self.schedule else None
        cal = pd.DataFrame(calibration, columns=CALIBRATION_COLUMNS) if calibration else None
        self.failed = [(r["recording"], r["method"], r["reason"]) for r in rows if r["status"] == "failed"]
        with atomic_dir(self.out, overwrite=self.overwrite) as tmp:
            table.to_csv(tmp / "metrics.csv", index=False, float_format="%.6g")
            if outages is not None:
                outages.to_csv(tmp / "outages.csv", index=False, float_format="%.6g")
            if cal is not None:
                cal.to_csv(tmp / "calibration.csv", index=False, float_format="%.6g")
            for rec in recs:
                folder = tmp / "trajectories" / rec.name
                folder.mkdir(parents=True)
                gt = rec.ground_truth
                exact = gt.exact_xy_n_m is not None
                write_tum(
                    folder / "gt.tum", Trajectory(gt.t_s, gt.score_xy_n_m, gt.exact_yaw_rad if exact else gt.yaw_rad)
                )
                for method in self.methods:
                    if (rec.name, method) in trajectories:
                        write_tum(folder / f"{method}.tum", trajectories[(rec.name, method)])
            figures, problems = [], []
            if self.figures:
                figures, problems = write_figures(
                    tmp / "figures",
                    recs,
                    trajectories,
                    table,
                    self.methods,
                    outage_s if self.schedule else None,
                    executor,
                    cal,
                )
            for problem in problems:
                tqdm.write(problem, file=sys.stderr)
            write_report(tmp / "report.md", table, self.methods, self.refused, outages, figures, cal)
            (tmp / "config.yaml").write_text(
                yaml.safe_dump(
                    {
                        "wmigraph_version": wmigraph.__version__,
                        "command": f"wmigraph evaluate --data {self.data} --models {self.models_dir} --out {self.out} "
                        f"--methods {','.join(self.methods)}"
                        + (f" --segment-m {self.segment_m}" if self.segment_m else "")
                        + (f" --gnss-outages {self.schedule}" if self.schedule else "")
                        + ("" if self.figures else " --no-figures"),
                        "data": str(self.data),
                        "models": None if self.models_dir is None else str(self.models_dir),
                        "checkpoints": {
                            k: {"data_fingerprint": c["data_fingerprint"], "train_config": c["train_config"]}
                            for k, (_, c) in models.items()
                        },
                        "methods": self.methods,
                        "segment_m": self.segment_m,
                        "segment_preroll_s": self.segment_preroll_s if self.segment_m else None,
                        "gnss_outages": None if self.schedule is None else str(self.schedule),
                        "recordings": [r.name for r in recs],
                        "refused": {name: reason for name, reason in self.refused},
                        "failed": [{"recording": r, "method": m, "reason": why} for r, m, why in self.failed],
                        "data_quality": quality,
                        "graph_config_from_vehicle": {
                            r.name: r.meta["graph_config"] for r in recs if r.meta.get("graph_config")
                        },
                        "gnss_graph_config_from_vehicle": {
                            r.name: r.meta["gnss_graph_config"] for r in recs if r.meta.get("gnss_graph_config")
                        },
                        "protocol": "initial position and yaw from the ground truth's first epoch; metrics on the reference point "
                        "(against the simulator's noise-free truth where a recording has one; prmse_rtk_m: gt.csv)",
                    },
                    sort_keys=False,
                )
            )
        store.clear()  # the results folder is complete: nothing left to resume
        return table

    def _model_fingerprints(self, method: str) -> dict:
        return {k: file_fingerprint(Path(self.models_dir) / f"{k}.pt") for k in METHODS[method][1]}

    def _outages(self, rec):
        """(n, 2) absolute outage intervals [s] for ``rec`` under the protocol, else None."""
        if self.schedule is None:
            return None
        t = rec.ground_truth.t_s
        return self.schedule.intervals(float(t[0]), float(t[-1]))


@dataclass
class MethodResult:
    """One method on one recording: its metrics row, and when it succeeded its trajectory, its
    errors in each GNSS outage and what it estimated of the vehicle (calibration rows)."""

    row: dict
    trajectory: Trajectory | None = None
    outages: list = field(default_factory=list)
    calibration: list = field(default_factory=list)


def cost_hint(methods: tuple[str, ...]) -> float:
    """Relative cost of a unit, to start the long ones first (only the run's makespan depends on
    it): the graph without physics iterates longest, the other graphs next."""
    return sum(4.0 if m == "graph_no_physics" else 1.0 if m.startswith("graph") else 0.1 for m in methods)


def unit_groups(methods: list[str]) -> list[tuple[str, ...]]:
    """The methods as units of work, in their order: each alone, except those that read one
    memoised solve (``graph.SHARED_SOLVES``), which go together."""
    groups, seen = [], set()
    for m in methods:
        if m in seen:
            continue
        shared = next((g for g in graph.SHARED_SOLVES if m in g), (m,))
        group = tuple(x for x in methods if x in shared)
        seen.update(group)
        groups.append(group)
    return groups


def evaluate_methods(rec, intervals_s, methods: tuple[str, ...], models: dict) -> list[MethodResult]:
    """The unit of work of an evaluation: ``methods`` on one recording (under the GNSS outage
    protocol when ``intervals_s`` is given: they see the fixes outside the outages only)."""
    given = rec if intervals_s is None else withhold(rec, intervals_s)
    out = []
    for method in methods:
        row, traj = run_method(given, method, models)
        res = MethodResult(row, traj)
        if traj is not None:
            res.calibration = [{"recording": rec.name, "method": method, **c} for c in traj.calibration or []]
            if intervals_s is not None:
                gt = rec.ground_truth
                res.outages = [
                    {"recording": rec.name, "method": method, **o}
                    for o in outage_errors(gt.t_s, gt.score_xy_n_m, traj.xy_n_m, intervals_s)
                ]
        out.append(res)
    return out


def run_method(rec, method: str, models: dict):
    """One method on one recording: (metrics row, trajectory), or a row marked failed with its
    reason and no trajectory when the method raises or gives a non-finite trajectory (one
    failing method never stops the run)."""
    proto = Protocol.from_recording(rec)
    gt = rec.ground_truth
    t0 = time.perf_counter()
    row = {"recording": rec.name, "method": method}
    try:
        traj = METHODS[method][0](rec, proto, models)
        runtime = time.perf_counter() - t0 if traj.runtime_s is None else traj.runtime_s
        bad = int(np.sum(~np.isfinite(traj.xy_n_m).all(axis=1)))
        if bad:
            raise ValueError(f"non-finite position at {bad} of {len(traj.xy_n_m)} epochs")
        nees, inside, _ = position_nees(gt.score_xy_n_m, traj.xy_n_m, traj.cov_xy_m2)
        row.update(
            trajectory_metrics(proto.t_s, gt.score_xy_n_m, traj.xy_n_m),
            runtime_s=runtime,
            nees_mean=nees,
            nees_inside_99=inside,
            prmse_rtk_m=prmse_m(gt.pos_n_m[:, :2], traj.xy_n_m),
            status="ok",
            reason="",
            notes=method_notes(rec, method, METHODS[method][1]),
        )
        return row, traj
    except Exception as exc:  # noqa: BLE001 -- any method's failure is recorded, never a traceback
        row.update(runtime_s=time.perf_counter() - t0, status="failed", reason=reason_of(exc), notes="")
        return row, None


def method_notes(rec, method: str, kinds) -> str:
    """What a method's inputs needed: network windows whose predicted variance was clamped
    (``wmigraph.predictions.clamp_variance_m2``); for the graphs, network steps the gate
    dropped (``GraphConfig.nn_gate_chi2``)."""
    notes = []
    clamped = rec.derived.get("clamped_windows", {})
    n = sum(v for (imu, kind), v in clamped.items() if kind in kinds)
    if n:
        notes.append(f"variance clamped on {n} windows")
    if method.startswith("graph") and "no_nn" not in method:
        gated = [v for (imu, kind), v in rec.derived.get("gated_steps", {}).items() if kind in kinds]
        if gated:
            notes.append(f"gated {sum(g for g, _ in gated)} of {sum(t for _, t in gated)} network steps")
    return "; ".join(notes)
