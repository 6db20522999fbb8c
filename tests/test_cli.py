"""The command line: help everywhere, simulate end to end, errors as one line."""

import pandas as pd
import pytest
from conftest import run_cli
from typer.testing import CliRunner

from wmigraph.cli import app

COMMANDS = ["simulate", "check", "presets", "train", "calibrate", "evaluate", "smooth", "convert", "demo"]


@pytest.mark.parametrize("command", COMMANDS)
def test_help_on_every_command(command):
    result = CliRunner().invoke(app, [command, "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage" in result.output


def test_every_command_is_listed():
    registered = {c.name or c.callback.__name__ for c in app.registered_commands}
    assert registered == set(COMMANDS)


def test_simulate_writes_recordings_plain_pandas_reads(tmp_path):
    out = tmp_path / "sim"
    result = CliRunner().invoke(app, ["simulate", "--preset", "sample", "--out", str(out)])
    assert result.exit_code == 0, result.output
    rec = out / "sample_test_00"
    for name in ("front_left", "front_right", "rear_left", "rear_right", "chassis"):
        df = pd.read_csv(rec / f"imu_{name}.csv")
        assert len(df) == 3601 and df.notna().all().all()
    assert len(pd.read_csv(rec / "gt.csv")) == 151
    assert (out / "simulation.yaml").is_file()
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())  # no temporary leftovers


def _cli(*args):
    # In this process (tests/test_recording_io.py and tests/test_robust_input.py run the real
    # ``python -m wmigraph.cli`` subprocess for a refusal and for a partial run).
    return run_cli(*args)


def test_simulate_refuses_non_empty_out_without_overwrite(tmp_path):
    (tmp_path / "keep.txt").write_text("x")
    proc = _cli("simulate", "--preset", "sample", "--out", str(tmp_path))
    assert proc.returncode == 2 and "not empty" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]


def test_unknown_preset_is_one_line(tmp_path):
    proc = _cli("simulate", "--preset", "nope", "--out", str(tmp_path / "x"))
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "error: unknown sim preset 'nope'; available: fast, headings, outages, paper, robust, sample, varied, wide"
    ]
    assert not (tmp_path / "x").exists()


def test_bad_yaml_config(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("name: [unclosed\n")
    proc = _cli("simulate", "--config", str(cfg), "--out", str(tmp_path / "x"))
    assert proc.returncode == 2 and "not valid YAML" in proc.stderr and "Traceback" not in proc.stderr


def test_train_model_all_writes_every_checkpoint_evaluation_needs(tmp_path, tiny_data):
    from conftest import REPO

    from wmigraph.training import MODEL_SETS

    out = tmp_path / "models"
    result = CliRunner().invoke(
        app,
        [
            "train",
            "--model",
            "all",
            "--data",
            str(tiny_data),
            "--out",
            str(out),
            "--epochs",
            "1",
            "--configs",
            str(REPO / "training"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{m}.pt" for m in MODEL_SETS["sim"][1])


def test_train_needs_exactly_one_of_config_and_model(tmp_path):
    proc = _cli("train", "--data", str(tmp_path), "--out", str(tmp_path / "m"))
    assert proc.returncode == 2 and "exactly one of --config" in proc.stderr


def test_trials_option_maps_onto_the_wid_test_list(tmp_path):
    from wmigraph.cli import _wid_trials
    from wmigraph.errors import WmigraphError

    for t in ("02", "04", "06", "08"):
        (tmp_path / f"trial{t}").mkdir()
        (tmp_path / f"trial{t}" / "GNSS.csv.gz").write_bytes(b"")
    spec = f"wid:{tmp_path}"
    assert _wid_trials(spec, "02,04", train=True) == f"{spec}@06,08"  # train on 02, 04; hold out the rest
    assert _wid_trials(spec, "08", train=False) == f"{spec}@08"  # evaluate 08
    assert _wid_trials(spec, "02,04,06,08", train=True) == spec
    assert _wid_trials(spec, None, train=True) == spec
    with pytest.raises(WmigraphError, match="no trial 09"):
        _wid_trials(spec, "09", train=False)
    with pytest.raises(WmigraphError, match="--trials goes with"):
        _wid_trials("morpinet:/x", "b", train=False)
