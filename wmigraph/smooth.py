"""``wmigraph smooth``: the smoother on any recording, as a user runs it.

For every recording in ``--data``, writes (the whole folder atomically)::

    OUT/<recording>/trajectory.tum     reference point (evo reads it)
    OUT/<recording>/trajectory.csv     t_s, x_m, y_m, yaw_rad, reference-point covariance (cov_xx_m2,
                                       cov_xy_m2, cov_yy_m2), both hubs' x/y [m]
    OUT/config.yaml                    graph configuration, models, solver, start state
    OUT/summary.csv                    per recording: epochs, solve time, estimated radius scale / slip

A recording without the front and rear wheel IMUs (chassis IMUs only, the MoRPINet car) is smoothed
by the chassis-only graph (``graph_chassis``, ``dnet.pt`` in the models folder; LM, or iSAM2 with
``--incremental``; no fixed lag).

Start: the ground truth's first position and yaw when the recording has one, else ``--x0/--y0/--yaw0``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd
import yaml
from tqdm import tqdm

import wmigraph
from wmigraph.atomic import atomic_dir
from wmigraph.datasets import load_recordings
from wmigraph.errors import DataError, WmigraphError
from wmigraph.execution import InProcess, Unit, run_units
from wmigraph.graph.builder import GraphConfig, wheel_pair
from wmigraph.graph.chassis import ChassisSmoother
from wmigraph.graph.smoother import (
    BatchSmoother,
    SmootherResult,
    latency_percentiles_ms,
    run_incremental,
)
from wmigraph.protocol import Protocol
from wmigraph.trajectory import Trajectory, write_tum

EPOCH_RATE_HZ = 5.0


def protocol_for(rec, xy0=(0.0, 0.0), yaw0_rad=0.0) -> Protocol:
    """The evaluation protocol where there is ground truth; else 5 Hz epochs over the IMUs' common span."""
    if rec.ground_truth is not None:
        return Protocol.from_recording(rec)
    t0 = max(s.t_s[0] for s in rec.imus.values())
    t1 = min(s.t_s[-1] for s in rec.imus.values())
    if t1 - t0 < 2.0:
        raise DataError(rec.name, "imus", "less than 2 s of common IMU data to smooth")
    t = t0 + np.arange(int(np.floor((t1 - t0) * EPOCH_RATE_HZ)) + 1) / EPOCH_RATE_HZ
    return Protocol(t, np.asarray(xy0, float), float(yaw0_rad))


def write_smoothed(folder: Path, res: SmootherResult) -> None:
    folder.mkdir(parents=True)
    write_tum(folder / "trajectory.tum", Trajectory(res.t_s, res.xy_n_m, res.yaw_rad))
    cov = res.cov_xy_m2
    cols = {
        "t_s": res.t_s,
        "x_m": res.xy_n_m[:, 0],
        "y_m": res.xy_n_m[:, 1],
        "yaw_rad": res.yaw_rad,
        "cov_xx_m2": cov[:, 0, 0],
        "cov_xy_m2": cov[:, 0, 1],
        "cov_yy_m2": cov[:, 1, 1],
    }
    for role, hub in res.hubs_n_m.items():
        cols[f"{role}_hub_x_m"], cols[f"{role}_hub_y_m"] = hub[:, 0], hub[:, 1]
    pd.DataFrame(cols).to_csv(folder / "trajectory.csv", index=False, float_format="%.6f")


def smooth_recording(
    rec,
    models: dict,
    incremental: bool,
    fixed_lag_s: float | None,
    xy0,
    yaw0_rad: float,
    chassis_only: bool,
    progress: bool = False,
) -> tuple[dict, dict, SmootherResult]:
    """The unit of work of :func:`smooth`: one recording's (summary row, graph configuration,
    result with each epoch's covariance)."""
    proto = protocol_for(rec, xy0, yaw0_rad)
    bar = (
        (lambda unit: lambda it: tqdm(it, desc=f"iSAM2 {rec.name}", unit=unit, leave=False))
        if progress
        else (lambda unit: None)
    )
    t0 = time.perf_counter()
    if chassis_only:  # chassis IMUs only (the MoRPINet car): graph_chassis's smoother
        sm = ChassisSmoother(rec, proto, models)
        extra = {}
        if incremental:
            online, traj, latency_s = sm.solve_incremental(covariance=True, progress=bar("state"))
            traj.cov_xy_m2 = online.cov_xy_m2  # each state's online covariance
            extra = latency_percentiles_ms(latency_s)
        else:
            traj = sm.solve(covariance=True)
        res = SmootherResult(traj.t_s, {}, traj.xy_n_m, traj.yaw_rad, traj.cov_xy_m2, {}, None, {})
        row = {
            "recording": rec.name,
            "epochs": len(traj.t_s),
            "seconds": time.perf_counter() - t0,
            "gyro_bias_z_radps": float(sm.gyro_bias_radps[-1, 2]),
            **extra,
        }
        return row, {"chassis_graph": sm.cfg.to_dict()}, res
    cfg = GraphConfig.for_recording(rec, fixed_lag_s=fixed_lag_s)
    if incremental:
        sm = run_incremental(rec, proto, models, cfg, covariance=True, progress=bar("epoch"))
        res = sm.final()
        res.cov_xy_m2 = sm.running_result().cov_xy_m2  # each epoch's online covariance
        extra = {"isam2_p50_ms": res.stats["isam2_p50_ms"], "isam2_p99_ms": res.stats["isam2_p99_ms"]}
    else:
        res = BatchSmoother(rec, proto, models, cfg, covariance=True).solve()
        extra = {"lm_iterations": res.stats["iterations"]}
    veh = res.vehicle if res.vehicle is not None else [np.nan, np.nan]
    row = {
        "recording": rec.name,
        "epochs": len(res.t_s),
        "seconds": time.perf_counter() - t0,
        "radius_scale": veh[0],
        "slip_per_radps": veh[1],
        **extra,
    }
    return row, cfg.to_dict(), res


def smooth(
    data: str,
    models_dir: Path,
    out: Path,
    incremental: bool = False,
    fixed_lag_s: float | None = None,
    xy0=(0.0, 0.0),
    yaw0_rad: float = 0.0,
    overwrite: bool = False,
    progress: bool = True,
    executor=None,
    out_bag: Path | None = None,
) -> pd.DataFrame:
    """Every recording of ``data`` smoothed, one unit of work each (``executor``, default in this
    process; :mod:`wmigraph.execution`). A recording whose smoothing fails is an error naming it:
    ``smooth`` writes a trajectory for every recording or nothing. ``out_bag``: also a folder of
    bags, one per recording (:func:`wmigraph.bags.write_trajectory_bag`), in the input bag's format
    (``rosbag:`` data) or ROS 2 (SQLite) otherwise."""
    from wmigraph.pipeline import load_models

    base = GraphConfig(fixed_lag_s=fixed_lag_s)
    recs = load_recordings(data)
    chassis_only = {r.name for r in recs if not _has_pair(r, base.wheels)}
    if chassis_only and fixed_lag_s is not None:
        raise WmigraphError(
            f"{sorted(chassis_only)[0]}: has no front and rear wheel IMU on one side; its chassis-only "
            "smoother has no fixed-lag mode: leave out --lag"
        )
    kinds = ({base.nn_model} if base.nn and len(chassis_only) < len(recs) else set()) | (
        {"dnet"} if chassis_only else set()
    )
    models = load_models(models_dir, kinds)
    alone = executor is None or isinstance(executor, InProcess)
    units = [
        Unit(
            r.name,
            smooth_recording,
            (
                r,
                models,
                incremental,
                fixed_lag_s,
                tuple(xy0),
                yaw0_rad,
                r.name in chassis_only,
                progress and alone and len(recs) == 1,
            ),
        )
        for r in recs
    ]
    outcomes = run_units(executor or InProcess(), units, "smooth", progress and len(recs) > 1)
    failed = [o for o in outcomes if not o.ok]
    if failed:
        raise WmigraphError(
            f"{failed[0].key}: smoothing failed: {failed[0].error}"
            + (f" (and {len(failed) - 1} more recording(s))" if len(failed) > 1 else "")
        )
    rows, configs = [], {}
    if out_bag is not None:
        write_bags(out_bag, data, outcomes, overwrite)
    with atomic_dir(out, overwrite=overwrite) as tmp:
        for o in outcomes:
            row, config, res = o.value
            write_smoothed(tmp / o.key, res)
            rows.append(row)
            configs[o.key] = config
        table = pd.DataFrame(rows)
        table.to_csv(tmp / "summary.csv", index=False, float_format="%.6g")
        (tmp / "config.yaml").write_text(
            yaml.safe_dump(
                {
                    "wmigraph_version": wmigraph.__version__,
                    "data": str(data),
                    "models": str(models_dir),
                    "solver": ("iSAM2" + (f", fixed lag {fixed_lag_s} s" if fixed_lag_s else ""))
                    if incremental
                    else "batch LM",
                    "start": "ground truth's first epoch where present, else "
                    + f"xy0={list(xy0)}, yaw0_rad={yaw0_rad}",
                    "graph": configs,
                },
                sort_keys=False,
            )
        )
    return table


def write_bags(folder: Path, data: str, outcomes, overwrite: bool) -> None:
    """Each smoothed recording as a bag in ``folder`` (atomically): ``<rec>.bag`` (ROS 1) or a
    ``<rec>`` bag folder (ROS 2)."""
    from wmigraph.bags import bag_format, write_trajectory_bag

    fmt = "ros2"
    if str(data).startswith("rosbag:"):
        from wmigraph.datasets.rosbag import parse_spec

        fmt = bag_format(parse_spec(str(data)[len("rosbag:") :])[0])
    with atomic_dir(folder, overwrite=overwrite) as tmp:
        for o in outcomes:
            res = o.value[2]
            target = tmp / (f"{o.key}.bag" if fmt == "ros1" else o.key)
            write_trajectory_bag(target, fmt, res.t_s, res.xy_n_m, res.yaw_rad, res.cov_xy_m2)


def _has_pair(rec, wanted) -> bool:
    try:
        wheel_pair(rec, wanted)
        return True
    except DataError:
        return False
