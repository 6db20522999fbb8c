"""The evaluation pipeline end to end on the sample recording, and its refusals."""

import shutil
import subprocess
import sys
from pathlib import Path

import matplotlib.colors
import numpy as np
import pandas as pd
import pytest
from conftest import SAMPLE, run_cli
from evo.tools import file_interface

from wmigraph.pipeline import GNSS_METHODS, METHODS, METRIC_COLUMNS, EvaluationPipeline, default_methods

#: The sample recording has no GNSS fixes: every method but the GNSS ones (tests/test_gnss.py).
PLAIN = default_methods(False)


@pytest.fixture(scope="module")
def results(tiny_models, tmp_path_factory):
    out = tmp_path_factory.mktemp("res") / "results"
    EvaluationPipeline(str(SAMPLE), out, tiny_models, PLAIN, progress=False).run()
    return out


def test_results_folder_layout(results):
    table = pd.read_csv(results / "metrics.csv")
    assert list(table.columns) == METRIC_COLUMNS
    assert set(PLAIN) == set(METHODS) - set(GNSS_METHODS) and set(table.method) == set(PLAIN)
    assert set(table.recording) == {"sample_test_00"}
    assert np.isfinite(table.prmse_m).all() and (table.distance_m > 3).all()
    for name in (
        "report.md",
        "config.yaml",
        "figures/sample_test_00.png",
        "figures/prmse_by_method.png",
        "figures/sample_test_00_envelope.png",
        "figures/sample_test_00_ablations.png",
        "figures/sample_test_00_others.png",
    ):
        assert (results / name).is_file(), name
    report = (results / "report.md").read_text()
    assert "Table 3 layout" in report and "Table 4 layout" in report and "177.49" in report
    # The graphs report a covariance: their NEES is in the table and the report.
    nees = table.set_index("method").nees_mean
    assert np.isfinite(nees[["graph_batch", "graph_isam2", "graph_no_nn"]]).all() and np.isnan(nees["wheel_odometry"])
    assert "Consistency of the reported covariance" in report


def test_figures_a_reader_can_read_and_the_report_links_them(results):
    from wmigraph.recording_io import read_recording
    from wmigraph.report import headline_figure, headline_methods
    from wmigraph.trajectory import Trajectory

    def read_tum(path):
        t = file_interface.read_tum_trajectory_file(path)
        return Trajectory(t.timestamps, t.positions_xyz[:, :2], np.zeros(len(t.timestamps)))

    report = (results / "report.md").read_text()
    for name in (
        "sample_test_00",
        "sample_test_00_ablations",
        "sample_test_00_envelope",
        "sample_test_00_others",
        "prmse_by_method",
    ):
        assert f"(figures/{name}.png)" in report, name
    # Each link sits under the table it belongs to.
    assert report.index("figures/sample_test_00.png") > report.index("## Every method, averaged")
    assert report.index("figures/sample_test_00_ablations.png") > report.index("## What each factor family contributes")
    assert report.index("figures/sample_test_00_envelope.png") > report.index(
        "## Consistency of the reported covariance"
    )
    rec = read_recording(SAMPLE)
    table = pd.read_csv(results / "metrics.csv")
    trajs = {("sample_test_00", m): read_tum(results / "trajectories" / "sample_test_00" / f"{m}.tum") for m in PLAIN}
    roles = headline_methods("sample_test_00", trajs, table, PLAIN)
    ok = table.set_index("method").prmse_m
    baselines = [m for m in PLAIN if not m.startswith("graph") and m != "wminet_wc"]
    assert roles == {
        "baseline": min(baselines, key=lambda m: ok[m]),
        "wminet_wc": "wminet_wc",
        "smoothed": "graph_batch",
        "online": "graph_isam2",
    }
    fig = headline_figure(rec, trajs, table, PLAIN)
    ax_traj, ax_err = fig.axes[:2]
    lines = [ln for ln in ax_traj.lines if ln.get_linestyle() not in ("None", "none", "")]
    assert 2 <= len(lines) <= 6
    styles = [(tuple(np.round(matplotlib.colors.to_rgba(ln.get_color()), 3)), ln.get_linestyle()) for ln in lines]
    assert len(set(styles)) == len(styles), styles  # no two alike
    assert ax_traj.get_aspect() == 1.0  # equal axes
    assert lines[-1].get_label() == "ground truth" and lines[-1].get_zorder() > max(
        ln.get_zorder() for ln in lines[:-1]
    )
    assert not ax_traj.get_legend() and not ax_err.get_legend() and fig.legends  # the legend is outside the data
    assert ax_err.get_xlabel() == "distance travelled [m]"


def test_tum_files_read_back_with_evo(results):
    folder = results / "trajectories" / "sample_test_00"
    gt = file_interface.read_tum_trajectory_file(folder / "gt.tum")
    assert gt.num_poses == 151
    for method in PLAIN:
        traj = file_interface.read_tum_trajectory_file(folder / f"{method}.tum")
        np.testing.assert_allclose(traj.timestamps, gt.timestamps)


def test_evo_ape_cli_reads_them(results):
    folder = results / "trajectories" / "sample_test_00"
    beside = Path(sys.executable).with_name("evo_ape")  # the venv's console script, even off PATH
    evo_ape = str(beside) if beside.exists() else shutil.which("evo_ape")
    proc = subprocess.run(
        [evo_ape, "tum", str(folder / "gt.tum"), str(folder / "wminet.tum")], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert "rmse" in proc.stdout


def _cli(*args):
    return run_cli(*args)


def _refused(proc, out, needle):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert not out.exists() and not any(p.name.startswith(f".{out.name}") for p in out.parent.iterdir())


def test_bad_data_path(tmp_path, tiny_models):
    out = tmp_path / "r"
    _refused(
        _cli("evaluate", "--data", str(tmp_path / "nope"), "--models", str(tiny_models), "--out", str(out)),
        out,
        "no such file or folder",
    )


def test_empty_folder(tmp_path, tiny_models):
    (tmp_path / "empty").mkdir()
    out = tmp_path / "r"
    _refused(
        _cli("evaluate", "--data", str(tmp_path / "empty"), "--models", str(tiny_models), "--out", str(out)),
        out,
        "no recordings found",
    )


def test_recording_without_ground_truth(sample_copy, tmp_path, tiny_models):
    (sample_copy / "gt.csv").unlink()
    (sample_copy / "truth.csv").unlink()
    out = tmp_path / "r"
    _refused(
        _cli("evaluate", "--data", str(sample_copy), "--models", str(tiny_models), "--out", str(out)),
        out,
        "evaluation needs ground truth",
    )


def test_checkpoint_of_the_wrong_model_type(tmp_path, tiny_models):
    models = tmp_path / "models"
    shutil.copytree(tiny_models, models)
    shutil.copy(models / "dnet.pt", models / "wminet.pt")
    out = tmp_path / "r"
    _refused(
        _cli("evaluate", "--data", str(SAMPLE), "--models", str(models), "--out", str(out)),
        out,
        "model_type is 'dnet', expected 'wminet'",
    )


def test_unknown_method(tmp_path):
    out = tmp_path / "r"
    _refused(
        _cli("evaluate", "--data", str(SAMPLE), "--out", str(out), "--methods", "wmin_2d,bogus"), out, "unknown method"
    )


def test_model_free_methods_need_no_models(tmp_path):
    out = tmp_path / "r"
    proc = _cli("evaluate", "--data", str(SAMPLE), "--out", str(out), "--methods", "wmin_2d,wheel_odometry")
    assert proc.returncode == 0, proc.stderr
    assert set(pd.read_csv(out / "metrics.csv").method) == {"wmin_2d", "wheel_odometry"}
