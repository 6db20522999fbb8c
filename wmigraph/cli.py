"""The ``wmigraph`` command line: a thin typer layer over the library.

Every command reports bad input as one line on stderr and exits with code 2 (no traceback).
``evaluate`` exits with code 3 when it finished but some recording was refused or some method failed
(each listed, with its reason, in ``report.md`` and ``metrics.csv``).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from wmigraph.errors import PartialRun, WmigraphError

EXIT_PARTIAL = 3

# Where independent units of work run (wmigraph.execution): the same options on every command that has them.
WORKERS = typer.Option(
    None,
    "--workers",
    help="Local worker processes (default: one per core; 0: everything in this process, for debugging).",
)
RAY = typer.Option(
    None,
    "--ray",
    help="Run the units on Ray: a cluster address (auto, HOST:PORT, ray://HOST:PORT) or 'local' for a local runtime "
    "(RAY_ADDRESS in the environment does the same; needs wmigraph[ray]).",
)


RIG = typer.Option(
    None,
    "--rig",
    help="With --data rosbag:BAG: the rig file (YAML) mapping the bag's topics to IMUs, mountings, geometry.",
)


def _with_rig(data: str, rig) -> str:
    """``--data rosbag:BAG --rig RIG`` as the data spec ``rosbag:BAG?rig=RIG``."""
    if rig is None:
        return data
    if not data.startswith("rosbag:") or "?rig=" in data:
        raise WmigraphError(f"--rig goes with --data rosbag:BAG, got {data!r}")
    return f"{data}?rig={rig}"


def _executor(workers, ray):
    from wmigraph.execution import make_executor

    return make_executor(workers, ray)


app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Wheel-mounted IMU positioning: simulator, learned displacements, GTSAM smoother, evaluation.",
)


@app.command()
def simulate(
    out: Path = typer.Option(..., "--out", help="Folder to write the recordings into (one sub-folder each)."),
    preset: str = typer.Option("paper", "--preset", help="Simulator preset name in data/sim/, or a YAML file."),
    config: Optional[Path] = typer.Option(None, "--config", help="A simulator YAML file (overrides --preset)."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Override the preset's seed."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
    defects: bool = typer.Option(
        True,
        "--defects/--no-defects",
        help="Apply the preset's sensor defects (robust preset); --no-defects: the same runs without them.",
    ),
    gnss: Optional[str] = typer.Option(
        None,
        "--gnss",
        help="GNSS receiver for gnss.csv: rtk or standard (the same runs; default: the preset's, if any).",
    ),
    workers: Optional[int] = WORKERS,
    ray: Optional[str] = RAY,
):
    """Simulate a preset's recordings (wheel IMUs, chassis IMU, 5 Hz RTK ground truth, GNSS fixes if asked)."""
    from wmigraph.sim.simulator import simulate_preset

    with _executor(workers, ray) as executor:
        written = simulate_preset(
            config if config is not None else preset,
            out,
            seed=seed,
            overwrite=overwrite,
            defects=defects,
            gnss_receiver=gnss,
            executor=executor,
        )
    typer.echo(f"wrote {len(written)} recordings to {out}")


@app.command()
def check(
    data: str = typer.Argument(
        ..., help="A recording folder, a folder of them, or morpinet:PATH / wid:PATH / rosbag:BAG."
    ),
    rig: Optional[Path] = RIG,
):
    """Read and validate recordings; print one summary line per recording."""
    from wmigraph.summary import summarize_recordings

    table = summarize_recordings(_with_rig(data, rig))
    typer.echo(table.to_string(index=False, float_format=lambda v: f"{v:.2f}"))


@app.command()
def presets():
    """List the vehicle, sensor and simulator presets shipped in data/."""
    from wmigraph.presets import available

    for kind in ("vehicles", "sensors", "sim"):
        typer.echo(f"{kind}: {', '.join(available(kind))}")


def _wid_trials(data: str, trials: Optional[str], train: bool) -> str:
    """``--trials`` on a ``wid:PATH`` spec, as the spec's own ``@TEST`` list: for training the trials
    not named are the held-out ones; for evaluation the named ones are."""
    if not trials:
        return data
    if not data.startswith("wid:") or "@" in data:
        raise WmigraphError(f"--trials goes with --data wid:PATH (without @...), got {data!r}")
    from wmigraph.datasets.wid import list_trials

    path = data[len("wid:") :]
    names = [p.name.replace("trial", "") for p in list_trials(path)]
    wanted = [t.strip().replace("trial", "") for t in trials.split(",") if t.strip()]
    unknown = [t for t in wanted if t not in names]
    if unknown:
        raise WmigraphError(f"{path}: no trial {', '.join(unknown)}; it has {', '.join(names)}")
    held_out = [n for n in names if n not in wanted] if train else wanted
    return f"wid:{path}@{','.join(held_out)}" if held_out else data


@app.command()
def train(
    data: str = typer.Option(
        ...,
        "--data",
        "--dataset",
        help="Folder of recordings, morpinet:PATH or wid:PATH@TEST (split 'train' ones are used).",
    ),
    trials: Optional[str] = typer.Option(
        None, "--trials", help="With wid:PATH: train on these trials only (e.g. 02,04); the others are held out."
    ),
    out: Path = typer.Option(..., "--out", help="Checkpoint file (.pt) with --config; a models folder with --model."),
    config: Optional[Path] = typer.Option(None, "--config", help="Training YAML, e.g. training/wminet.yaml."),
    model: Optional[str] = typer.Option(
        None,
        "--model",
        help="Instead of --config: a model type, or 'all' (every model evaluation needs for this dataset).",
    ),
    configs: Path = typer.Option(Path("training"), "--configs", help="With --model: the folder of training YAMLs."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run saved in OUT."),
    epochs: Optional[int] = typer.Option(None, "--epochs", help="Override the config's epoch count."),
    device: Optional[str] = typer.Option(None, "--device", help="cpu (default) or cuda."),
    ensemble: int = typer.Option(
        1,
        "--ensemble",
        help="Train this many members per model (seeds seed, seed+1, ...; each holds out its own validation recordings, unless the config's validation is precise_reference) and save their average.",
    ),
    rig: Optional[Path] = RIG,
    workers: Optional[int] = WORKERS,
    ray: Optional[str] = RAY,
):
    """Train displacement networks; validation holds out whole recordings."""
    from wmigraph.training import TrainConfig, configs_for, train_ensemble
    from wmigraph.training import train as run_training

    if (config is None) == (model is None):
        raise WmigraphError("train: give exactly one of --config FILE or --model NAME|all")
    if ensemble != 1 and resume:
        raise WmigraphError("train: --resume continues one training; it cannot be combined with --ensemble")
    data = _wid_trials(_with_rig(data, rig), trials, train=True)
    jobs = (
        [(TrainConfig.from_yaml(config), out)]
        if config
        else [(TrainConfig.from_yaml(path), out / f"{kind}.pt") for kind, path in configs_for(data, model, configs)]
    )
    for cfg, target in jobs:
        if epochs is not None:
            cfg.epochs = epochs
        if device is not None:
            cfg.device = device
        if ensemble == 1:
            ckpt = run_training(cfg, data, target, resume=resume)
        else:
            with _executor(workers, ray) as executor:
                ckpt = train_ensemble(cfg, data, target, ensemble, executor=executor)
        m = ckpt["metrics"]
        typer.echo(
            f"wrote {target}: {ckpt['model_type']}{f' x{ensemble} (means over members)' if ensemble > 1 else ''}, "
            f"{ckpt['epoch']} epochs in {m['train_seconds']:.0f} s, "
            f"train RMSE {m['train_rmse_m']:.4f} m, validation RMSE {m['val_rmse_m']:.4f} m"
        )


@app.command()
def calibrate(
    model: Path = typer.Option(..., "--model", help="A heading-invariant (wminet_hi) checkpoint; rewritten in place."),
    data: str = typer.Option(
        ..., "--data", help="The data it was trained on (its validation recordings are read from it)."
    ),
    graph: bool = typer.Option(
        False,
        "--graph",
        help="Also choose the graph's inflation of the calibrated variance by running graph_batch on the validation recordings.",
    ),
):
    """Calibrate a network's predicted variance on its own validation recordings (training does
    this itself; here for older checkpoints), and with --graph the graph's inflation of it."""
    import numpy as np

    from wmigraph.training import calibrate_checkpoint

    cal = calibrate_checkpoint(model, data)
    v = cal.report["validation"]
    typer.echo(
        f"{model}: variance x{cal.scale[0]:.3g} / x{cal.scale[1]:.3g} (forward / lateral) + ({np.sqrt(cal.floor_m2[0]):.3g} / "
        f"{np.sqrt(cal.floor_m2[1]):.3g} m)^2 + ({cal.rel[0]:.3g} / {cal.rel[1]:.3g} x step)^2; validation mean NEES "
        f"{v['raw']['mean_nees']:.3g} -> {v['calibrated']['mean_nees']:.3g} (ideal 2), inside 95 %: "
        f"{v['raw']['inside_95']:.2f} -> {v['calibrated']['inside_95']:.2f} over {v['calibrated']['steps']} steps"
    )
    if graph:
        from tqdm import tqdm

        from wmigraph.tuning import choose_graph_inflate

        bar = tqdm(desc="graph on validation", unit="rec")
        cal, table = choose_graph_inflate(model, data, progress=lambda name, row: bar.update(1))
        bar.close()
        for k, v in table.items():
            typer.echo(f"  inflation {k}: validation PRMSE {np.mean(v):.4f} m ({', '.join(f'{x:.3f}' for x in v)})")
        typer.echo(f"{model}: graph inflation x{cal.graph_inflate:g}")


@app.command()
def evaluate(
    data: str = typer.Option(
        ...,
        "--data",
        "--dataset",
        help="Folder of recordings, morpinet:PATH or wid:PATH@TEST; 'test' recordings are evaluated (all when none is).",
    ),
    trials: Optional[str] = typer.Option(None, "--trials", help="With wid:PATH: evaluate these trials (e.g. 08)."),
    out: Path = typer.Option(..., "--out", help="Results folder (written atomically)."),
    models: Optional[Path] = typer.Option(None, "--models", help="Folder with <model>.pt checkpoints."),
    methods: Optional[str] = typer.Option(
        None, "--methods", help="Comma-separated methods (default: all; the GNSS ones only with --gnss-outages)."
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
    segment_m: Optional[float] = typer.Option(
        None, "--segment-m", help="Evaluate consecutive pieces of this many metres travelled, each from its own start."
    ),
    gnss_outages: Optional[str] = typer.Option(
        None,
        "--gnss-outages",
        help="GNSS outages LEN:PERIOD[:FIRST] (s) or START-END,... : methods get the fixes outside them, scored inside (outages.csv).",
    ),
    resume: bool = typer.Option(
        False,
        "--resume",
        help="Reuse the (recording, method) results an interrupted run of this command left beside OUT (same data, checkpoints and code).",
    ),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Draw the figures (figures/)."),
    rig: Optional[Path] = RIG,
    workers: Optional[int] = WORKERS,
    ray: Optional[str] = RAY,
):
    """Run every comparison method on the recordings; write metrics, TUM trajectories, report, figures."""
    from wmigraph.pipeline import EvaluationPipeline, default_methods
    from wmigraph.report import summary_number

    chosen = [m.strip() for m in methods.split(",")] if methods else default_methods(gnss_outages is not None)
    data = _wid_trials(_with_rig(data, rig), trials, train=False)
    with _executor(workers, ray) as executor:
        pipeline = EvaluationPipeline(
            data,
            out,
            models,
            chosen,
            overwrite,
            segment_m=segment_m,
            gnss_outages=gnss_outages,
            executor=executor,
            resume=resume,
            figures=figures,
        )
        table = pipeline.run()
    summary = table.groupby("method", sort=False)[["prmse_m", "tde_pct", "final_err_pct"]].mean()
    typer.echo(summary.to_string(float_format=summary_number))
    if gnss_outages is not None:
        typer.echo(f"outages: {out / 'outages.csv'}")
    typer.echo(f"report: {out / 'report.md'}")
    if pipeline.refused or pipeline.failed:
        raise PartialRun(len(pipeline.refused), len(pipeline.failed), out / "report.md")


@app.command()
def smooth(
    data: str = typer.Option(
        ..., "--data", "--dataset", help="A recording folder, a folder of them, or morpinet:PATH / wid:PATH."
    ),
    models: Path = typer.Option(
        ..., "--models", help="Folder with wminet_hi.pt (dnet.pt for chassis-only recordings)."
    ),
    out: Path = typer.Option(..., "--out", help="Output folder (written atomically)."),
    incremental: bool = typer.Option(False, "--incremental", help="iSAM2, one update per epoch (else batch LM)."),
    lag: Optional[float] = typer.Option(None, "--lag", help="With --incremental: fixed lag [s] (bounded cost)."),
    x0: float = typer.Option(0.0, "--x0", help="Start east [m] when the recording has no ground truth."),
    y0: float = typer.Option(0.0, "--y0", help="Start north [m] when the recording has no ground truth."),
    yaw0: float = typer.Option(0.0, "--yaw0", help="Start heading [rad, from east] when there is no ground truth."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
    rig: Optional[Path] = RIG,
    out_bag: Optional[Path] = typer.Option(
        None,
        "--out-bag",
        help="Also write each smoothed trajectory as a ROS bag (nav_msgs/msg/Odometry with covariance, and nav_msgs/msg/Path) into this folder, in the input bag's format (ROS 2 otherwise).",
    ),
    workers: Optional[int] = WORKERS,
    ray: Optional[str] = RAY,
):
    """Smooth recordings with the two-chain factor graph (chassis-only ones with the chassis graph); write TUM and CSV (with covariance)."""
    from wmigraph.smooth import smooth as run_smooth

    with _executor(workers, ray) as executor:
        table = run_smooth(
            _with_rig(data, rig),
            models,
            out,
            incremental,
            lag,
            (x0, y0),
            yaw0,
            overwrite,
            executor=executor,
            out_bag=out_bag,
        )
    typer.echo(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    typer.echo(f"wrote {out}" + (f" and {out_bag}" if out_bag else ""))


@app.command()
def convert(
    data: str = typer.Option(..., "--data", help="rosbag:BAG (a ROS 1 .bag or a ROS 2 bag folder)."),
    rig: Optional[Path] = RIG,
    out: Path = typer.Option(..., "--out", help="The recording folder to write (atomically)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
):
    """Write a ROS bag as a recording folder (the on-disk recording format), validated."""
    from wmigraph.datasets.rosbag import convert_to_folder

    data = _with_rig(data, rig)
    if not data.startswith("rosbag:"):
        raise WmigraphError(f"convert reads ROS bags: --data rosbag:BAG, got {data!r}")
    rec = convert_to_folder(data[len("rosbag:") :], out, overwrite)
    span = max(s.t_s[-1] for s in rec.imus.values()) - min(s.t_s[0] for s in rec.imus.values())
    typer.echo(f"wrote {out}: {len(rec.imus)} IMUs ({', '.join(rec.imus)}), {span:.1f} s")


@app.command()
def demo(
    out: Path = typer.Option(Path("results/demo"), "--out", help="Results folder."),
    overwrite: bool = typer.Option(True, "--overwrite/--no-overwrite", help="Replace OUT if it exists."),
    preset: str = typer.Option(
        "paper", "--preset", help="paper (the main job) or robust (real logs' defects, beside it)."
    ),
    workers: Optional[int] = WORKERS,
    ray: Optional[str] = RAY,
):
    """The main job on the built-in simulator: simulate the paper preset (cached), evaluate every method."""
    from wmigraph.demo import run_demo

    run_demo(out, overwrite=overwrite, preset=preset, workers=workers, ray=ray)


def main() -> None:
    try:
        app()
    except WmigraphError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(EXIT_PARTIAL if isinstance(exc, PartialRun) else 2)


if __name__ == "__main__":
    main()
