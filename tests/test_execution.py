"""The execution layer: the same results on every backend and worker count, and faults that lose
no work (a raising unit, a killed worker, a removed Ray node, an interrupted evaluation resumed)."""

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from wmigraph import pipeline as pipeline_mod
from wmigraph.execution import InProcess, LocalProcesses, Unit, make_executor, run_units
from wmigraph.pipeline import EvaluationPipeline
from wmigraph.sim.simulator import simulate_preset

REPO = Path(__file__).resolve().parents[1]
METHODS = ["wheel_odometry", "wminet_hi", "graph_isam2", "graph_isam2_final"]

try:
    import ray
except ImportError:
    ray = None
needs_ray = pytest.mark.skipif(
    ray is None, reason="ray is not installed (pip install 'wmigraph[ray]'; .ci/run installs it)"
)


# Units for the fault tests: module-level, so that every backend can pickle them.
def square(x):
    return x * x


def raise_value_error(x):
    raise ValueError(f"bad unit {x}")


def die(code):
    os._exit(code)


def die_once(marker):
    """Kills its worker the first time (no marker yet), succeeds when retried."""
    marker = Path(marker)
    if not marker.exists():
        marker.write_text("died once")
        os._exit(1)
    return "retried"


if ray is not None:  # Ray's workers cannot import this test module: ship these functions by value
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="session")
def ray_runtime():
    """A local Ray runtime with 2 CPUs for the session (small object store, no dashboard)."""
    if ray is None:
        pytest.skip("ray is not installed (pip install 'wmigraph[ray]'; .ci/run installs it)")
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        object_store_memory=80 * 1024**2,
        log_to_driver=False,
        configure_logging=False,
    )
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def small_preset(tmp_path_factory):
    """Two 20 s test runs of the sample preset's kind (each its own seed)."""
    raw = yaml.safe_load((REPO / "data" / "sim" / "sample.yaml").read_text())
    raw["name"] = "small"
    raw["groups"][0].update(count=2, duration_s=20, leg_length_m=6)
    raw["standstill_s"] = 5
    path = tmp_path_factory.mktemp("preset") / "small.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _backends(include_ray):
    # In-process is the one-worker case; two local workers the several-worker one.
    backends = [("in-process", InProcess()), ("local x2", LocalProcesses(2))]
    if include_ray:
        from wmigraph.execution import RayCluster

        backends.append(("ray", RayCluster()))
    return backends


def _folder_bytes(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_same_results_on_every_backend(request, small_preset, tiny_models, tmp_path):
    include_ray = ray is not None  # without Ray, the test of the two local backends still runs
    if include_ray:
        request.getfixturevalue("ray_runtime")
    sims, tables = {}, {}
    for name, executor in _backends(include_ray):
        out = tmp_path / f"sim {name}"
        simulate_preset(small_preset, out, progress=False, executor=executor)
        sims[name] = _folder_bytes(out)
        res = tmp_path / f"eval {name}"
        EvaluationPipeline(str(out), res, tiny_models, METHODS, progress=False, executor=executor).run()
        tables[name] = pd.read_csv(res / "metrics.csv").drop(columns="runtime_s")
        tables[name + " tum"] = _folder_bytes(res / "trajectories")
        executor.close()
    first = next(iter(sims))
    assert len(sims[first]) >= 2 * 6  # two recordings' files
    for name in sims:
        assert sims[name] == sims[first], f"{name}: simulated files differ from {first}'s"
        pd.testing.assert_frame_equal(tables[name], tables[first], check_exact=True, obj=f"{name} metrics")
        assert tables[name + " tum"] == tables[first + " tum"], f"{name}: trajectories differ"
    assert (tables[first].status == "ok").all()
    assert len(tables[first]) == 2 * len(METHODS)
    assert len(sims) == (3 if include_ray else 2)


def test_run_units_keeps_order_and_reports_a_raising_unit():
    units = [Unit(f"u{i}", square, (i,)) for i in range(5)] + [Unit("bad", raise_value_error, (7,))]
    units.insert(2, units.pop())  # the bad one in the middle
    for executor in (InProcess(), LocalProcesses(2)):
        seen = []
        out = run_units(executor, units, "t", progress=False, on_outcome=seen.append)
        assert [o.key for o in out] == [u.key for u in units]
        assert len(seen) == len(units)
        bad = out[2]
        assert not bad.ok and bad.error == "ValueError: bad unit 7"
        assert [o.value for o in out if o.ok] == [0, 1, 4, 9, 16]


def test_local_worker_killed_mid_unit_is_reported_and_the_rest_finish():
    units = [Unit(f"u{i}", square, (i,)) for i in range(6)]
    units[1:1] = [Unit("killed", die, (9,))]
    t0 = time.perf_counter()
    out = run_units(LocalProcesses(2), units, "t", progress=False)
    assert time.perf_counter() - t0 < 60
    killed = next(o for o in out if o.key == "killed")
    assert not killed.ok and "worker process died" in killed.error and "exit code 9" in killed.error
    assert [o.value for o in out if o.ok] == [i * i for i in range(6)]


def test_make_executor_choices(monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    assert isinstance(make_executor(0), InProcess)
    assert make_executor(3).workers == 3
    assert make_executor().workers >= 1
    with pytest.raises(Exception, match="--workers must be at least 1"):
        make_executor(-1)


@needs_ray
def test_ray_reports_a_raising_unit_and_retries_a_killed_worker(ray_runtime, tmp_path):
    from wmigraph.execution import RayCluster

    units = [
        Unit("a", square, (3,)),
        Unit("bad", raise_value_error, (1,)),
        Unit("dies once", die_once, (str(tmp_path / "m"),)),
    ]
    out = run_units(RayCluster(), units, "t", progress=False)
    assert out[0].value == 9
    assert out[1].error == "ValueError: bad unit 1"
    assert out[2].ok and out[2].value == "retried"  # its first worker died; Ray ran it again
    assert (tmp_path / "m").exists()


REMOVED_NODE = textwrap.dedent("""
    import sys, threading, time
    import ray
    from ray.cluster_utils import Cluster
    from wmigraph.execution import RayCluster, Unit, run_units

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0, "object_store_memory": 80 * 1024**2,
                                                            "include_dashboard": False})
    doomed = cluster.add_node(num_cpus=2, object_store_memory=80 * 1024**2)
    ray.init(address=cluster.address, log_to_driver=False, configure_logging=False)
    cluster.wait_for_nodes()

    def swap():  # mid-run: a fresh node joins, the one running the units is removed
        time.sleep(1.0)
        cluster.add_node(num_cpus=2, object_store_memory=80 * 1024**2)
        cluster.remove_node(doomed)

    threading.Thread(target=swap).start()
    units = [Unit(f"u{i}", pow, (i, 2)) for i in range(3)] + [Unit(f"s{i}", time.sleep, (1.0,)) for i in range(4)]
    out = run_units(RayCluster(), units, "t", progress=False)
    print("RESULT", [o.value for o in out[:3]], sum(o.ok for o in out), len(out))
    ray.shutdown()
    cluster.shutdown()
""")


@needs_ray
def test_ray_delivers_every_result_when_a_node_is_removed_mid_run():
    # Its own process: a multi-node cluster cannot share a driver with the session's local runtime.
    proc = subprocess.run([sys.executable, "-c", REMOVED_NODE], capture_output=True, text=True, timeout=240)
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT")), None)
    assert line is not None, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert line == "RESULT [0, 1, 4] 7 7"


def test_interrupted_evaluate_resumes_from_its_finished_units(small_preset, tiny_models, tmp_path, monkeypatch):
    data = tmp_path / "sim"
    simulate_preset(small_preset, data, progress=False)
    fresh = tmp_path / "fresh"
    EvaluationPipeline(str(data), fresh, tiny_models, METHODS, progress=False, figures=False).run()

    calls = []
    real = dict(pipeline_mod.METHODS)

    def counting(name, interrupt_on=None):
        fn, kinds = real[name]

        def run(rec, proto, models):
            calls.append((rec.name, name))
            if (rec.name, name) == interrupt_on:
                raise KeyboardInterrupt  # the user's Ctrl-C mid-run
            return fn(rec, proto, models)

        return run, kinds

    victim = ("small_test_01", "wminet_hi")
    monkeypatch.setattr(pipeline_mod, "METHODS", {m: counting(m, victim) for m in real})
    out = tmp_path / "res"
    with pytest.raises(KeyboardInterrupt):
        EvaluationPipeline(
            str(data), out, tiny_models, METHODS, progress=False, figures=False, executor=InProcess()
        ).run()
    assert not out.exists()  # nothing half-written
    done_before = set(calls[:-1])
    assert done_before and victim not in done_before

    calls.clear()
    monkeypatch.setattr(pipeline_mod, "METHODS", {m: counting(m) for m in real})
    EvaluationPipeline(
        str(data), out, tiny_models, METHODS, progress=False, figures=False, executor=InProcess(), resume=True
    ).run()
    recomputed = set(calls)
    everything = {(f"small_test_{i:02d}", m) for i in range(2) for m in METHODS}
    assert recomputed == everything - done_before  # nothing finished was computed again
    assert victim in recomputed
    a = pd.read_csv(fresh / "metrics.csv").drop(columns="runtime_s")
    b = pd.read_csv(out / "metrics.csv").drop(columns="runtime_s")
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert not (tmp_path / ".res.partial").exists()  # complete: nothing left to resume

    # A changed recording is not a finished one: its results are recomputed.
    calls.clear()
    with pytest.raises(KeyboardInterrupt):
        monkeypatch.setattr(pipeline_mod, "METHODS", {m: counting(m, victim) for m in real})
        EvaluationPipeline(
            str(data), out, tiny_models, METHODS, True, progress=False, figures=False, executor=InProcess()
        ).run()
    imu = data / "small_test_00" / "imu_chassis.csv"
    t = pd.read_csv(imu)
    t.loc[100, "gyr_z_radps"] += 1e-3
    t.to_csv(imu, index=False)
    calls.clear()
    monkeypatch.setattr(pipeline_mod, "METHODS", {m: counting(m) for m in real})
    EvaluationPipeline(
        str(data), out, tiny_models, METHODS, True, progress=False, figures=False, executor=InProcess(), resume=True
    ).run()
    assert {m for r, m in calls if r == "small_test_00"} == set(METHODS)
    assert not np.isnan(pd.read_csv(out / "metrics.csv").prmse_m).any()


def test_a_local_worker_that_died_while_idle_is_replaced():
    executor = LocalProcesses(1)
    dead = executor._start()
    dead[0].kill()
    dead[0].join()
    fresh = executor._start
    starts = iter([dead])
    executor._start = lambda: next(starts, None) or fresh()  # the first worker handed out is already dead
    out = run_units(executor, [Unit("a", square, (4,)), Unit("b", square, (5,))], "t", progress=False)
    assert [o.value for o in out] == [16, 25]
