import copy
import shutil
from pathlib import Path

import numpy as np
import pytest

from wmigraph.sim.simulator import SimConfig

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "sample"
SHARED_DATA = REPO.parent / "shared" / "data"


def sim_config(
    preset="sample", error_scale=None, rate_hz=None, duration_s=None, radial_m=None, roughness=True, **group
):
    """A simulator config derived from a preset, with the knobs the physics tests turn."""
    cfg = SimConfig.load(preset)
    cfg.vehicle = copy.deepcopy(cfg.vehicle)
    if error_scale is not None:
        cfg.sensor = cfg.sensor.scaled(error_scale)
    if rate_hz is not None:
        cfg.imu_rate_hz = float(rate_hz)
    if radial_m is not None:
        cfg.vehicle["mounting"]["wheel_imu_radial_offset_m"] = radial_m
    if not roughness:
        cfg.vehicle["simulation"]["roughness"] = {}
    cfg.groups = [dict(cfg.groups[0], **group, **({"duration_s": duration_s} if duration_s else {}))]
    return cfg


@pytest.fixture
def sample_copy(tmp_path):
    """A writable copy of the shipped sample recording."""
    dst = tmp_path / "rec"
    shutil.copytree(SAMPLE, dst)
    return dst


@pytest.fixture(scope="session")
def rng():
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """Three 30 s training recordings."""
    from wmigraph.recording_io import write_recording
    from wmigraph.sim.simulator import simulate_run

    root = tmp_path_factory.mktemp("tiny")
    cfg = sim_config(count=3, split="train")
    for spec, ss in cfg.runs():
        write_recording(simulate_run(cfg, spec, ss).recording, root / spec.name)
    return root


@pytest.fixture(scope="session")
def tiny_models(tiny_data, tmp_path_factory):
    """One checkpoint of each model type, trained for one epoch on ``tiny_data``."""
    from wmigraph.training import TrainConfig, train

    folder = tmp_path_factory.mktemp("models")
    for model in ("wminet", "wminet_wc", "wminet_hi"):
        train(
            TrainConfig(model=model, epochs=1, batch_size=64, val_fraction=0.34),
            tiny_data,
            folder / f"{model}.pt",
            progress=False,
        )
    train(
        TrainConfig(model="dnet", imus=["chassis"], window=24, epochs=1, batch_size=256, val_fraction=0.34, loss="l1"),
        tiny_data,
        folder / "dnet.pt",
        progress=False,
    )
    return folder


@pytest.fixture(scope="session")
def sample():
    """The shipped sample recording and its evaluation protocol."""
    from wmigraph.protocol import Protocol
    from wmigraph.recording_io import read_recording

    rec = read_recording(SAMPLE)
    return rec, Protocol.from_recording(rec)


def run_cli(*args):
    """``wmigraph ARGS`` through the real entry point (``wmigraph.cli.main``: one-line errors, exit
    codes) in this process, stdout and stderr captured: what ``python -m wmigraph.cli`` does without
    the 2-3 s of importing torch and GTSAM again (tests/test_cli.py runs the real subprocess)."""
    import contextlib
    import io
    import subprocess
    import sys

    from wmigraph.cli import main

    out, err = io.StringIO(), io.StringIO()
    argv = sys.argv
    sys.argv = ["wmigraph", *map(str, args)]
    code = 0
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            main()
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = argv
    return subprocess.CompletedProcess(["wmigraph", *args], code, out.getvalue(), err.getvalue())
