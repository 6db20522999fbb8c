"""One execution layer for independent units of work: a recording, a recording x method group
that shares a model, an ensemble member.

Three backends behind one small interface (:class:`Executor`): :class:`InProcess` (for debugging),
:class:`LocalProcesses` (the default, one worker process per core) and :class:`RayCluster` (a Ray
cluster, or a local Ray runtime). Every backend runs a unit through the same wrapper
(:func:`call_unit`): one torch thread per unit, so a unit's numbers do not depend on the backend or
on how many units run at once, and a unit's exception becomes a one-line reason instead of a
traceback. Outcomes come back as units finish; :func:`run_units` puts them back in the units'
order, so what callers write does not depend on the finishing order either.

Faults: a unit that raises is an :class:`Outcome` with its reason while the others finish; a local
worker process that dies mid-unit is reported for that unit (and replaced for the rest); Ray
retries a unit whose worker or node died (``RAY_RETRIES`` times) before reporting it.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Any, Callable, Iterator, Sequence

from tqdm import tqdm

from wmigraph.errors import WmigraphError, reason_of

#: Ray: how often a unit is resubmitted after its worker process or node died.
RAY_RETRIES = 3
#: Modules the local workers' fork server imports once, so each worker starts in milliseconds.
PRELOAD = ["numpy", "torch", "gtsam", "wmigraph.pipeline"]


def preload() -> None:
    """Import :data:`PRELOAD` (a Ray worker warming up while the driver still loads its data)."""
    import importlib

    for name in PRELOAD:
        importlib.import_module(name)


def available_cores() -> int:
    """The cores this process may run on (the default number of workers)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class Unit:
    """``fn(*args)``, a module-level function (pickled by reference) and picklable arguments."""

    key: str
    fn: Callable[..., Any]
    args: tuple = ()


@dataclass
class Outcome:
    key: str
    value: Any = None
    error: str | None = None  # one line; None when the unit succeeded

    @property
    def ok(self) -> bool:
        return self.error is None


def call_unit(fn: Callable[..., Any], args) -> tuple[str, Any]:
    """Run one unit: ``("ok", value)`` or ``("error", reason)``. ``args``: a sequence, whose
    elements may be Ray object refs (resolved here). One torch intra-op thread while it
    runs: results then do not depend on the worker count (a reduction split over threads can
    differ in the last bit) and N workers keep N cores busy, not N x threads."""
    import torch

    if any(type(a).__name__ == "ObjectRef" for a in args):
        import ray

        args = [ray.get(a) if isinstance(a, ray.ObjectRef) else a for a in args]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return "ok", fn(*args)
    except Exception as exc:  # noqa: BLE001 -- a unit's failure is reported, never a traceback
        return "error", reason_of(exc)
    finally:
        torch.set_num_threads(threads)


class Executor:
    """Runs units; :meth:`run` yields each unit's :class:`Outcome` as it finishes."""

    name = "executor"
    workers = 1

    def run(self, units: Sequence[Unit]) -> Iterator[Outcome]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class InProcess(Executor):
    """Units one after another in this process (``--workers 0``): for debugging and profiling."""

    name = "in-process"

    def run(self, units):
        for u in units:
            status, payload = call_unit(u.fn, u.args)
            yield Outcome(u.key, payload) if status == "ok" else Outcome(u.key, error=payload)


def _worker_loop(conn) -> None:
    """A local worker: receive (key, pickled unit), run it, send (key, status, payload); None ends."""
    while True:
        msg = conn.recv()
        if msg is None:
            return
        key, fn_blob, arg_blobs = msg
        try:
            fn, args = pickle.loads(fn_blob), tuple(pickle.loads(b) for b in arg_blobs)
        except Exception as exc:  # noqa: BLE001
            conn.send((key, "error", f"could not load the unit in the worker: {reason_of(exc)}"))
            continue
        status, payload = call_unit(fn, args)
        try:
            conn.send((key, status, payload))
        except Exception as exc:  # noqa: BLE001 -- an unpicklable result; the pipe is still clean
            conn.send((key, "error", f"result could not be sent back: {reason_of(exc)}"))


class LocalProcesses(Executor):
    """Worker processes on this machine, one unit each at a time (so a worker that dies is known
    to have died on that unit: it is reported, a fresh worker takes the remaining units).

    Workers fork from a fork server that imported :data:`PRELOAD` once (never from this process,
    whose threads a fork would copy mid-state)."""

    name = "local processes"

    def __init__(self, workers: int | None = None):
        self.workers = available_cores() if workers is None else int(workers)
        if self.workers < 1:
            raise WmigraphError(f"--workers must be at least 1 for worker processes (0: in-process), got {workers}")
        if "forkserver" in multiprocessing.get_all_start_methods():
            self._ctx = multiprocessing.get_context("forkserver")
            self._ctx.set_forkserver_preload(PRELOAD)
        else:  # not POSIX: each worker imports what its units need itself
            self._ctx = multiprocessing.get_context("spawn")

    def _start(self):
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=_worker_loop, args=(child,), daemon=True)
        proc.start()
        child.close()
        return proc, parent

    def run(self, units):
        pending = deque(units)
        pickled: dict[int, bytes] = {}  # id(argument) -> its pickle: a recording shared by units is pickled once
        idle: list = []
        busy: dict = {}  # connection -> (process, key)
        try:
            for _ in range(min(self.workers, len(pending))):
                idle.append(self._start())
            while pending or busy:
                while pending and idle:
                    proc, conn = idle.pop()
                    u = pending.popleft()
                    try:
                        blobs = [
                            pickled[id(a)] if id(a) in pickled else pickled.setdefault(id(a), pickle.dumps(a))
                            for a in u.args
                        ]
                        message = (u.key, pickle.dumps(u.fn), blobs)
                    except Exception as exc:  # noqa: BLE001
                        idle.append((proc, conn))
                        yield Outcome(u.key, error=f"could not send the unit to a worker: {reason_of(exc)}")
                        continue
                    try:
                        conn.send(message)
                    except (BrokenPipeError, ConnectionResetError, OSError):  # died while idle: a fresh one
                        conn.close()
                        proc.join()
                        pending.appendleft(u)
                        idle.append(self._start())
                        continue
                    busy[conn] = (proc, u.key)
                if not busy:
                    continue
                wait(list(busy) + [p.sentinel for p, _ in busy.values()])
                for conn, (proc, key) in list(busy.items()):
                    message = None
                    if conn.poll():
                        try:
                            message = conn.recv()
                        except (EOFError, OSError):
                            message = None
                    if message is not None:
                        del busy[conn]
                        idle.append((proc, conn))
                        _, status, payload = message
                        yield Outcome(key, payload) if status == "ok" else Outcome(key, error=payload)
                    elif not proc.is_alive():
                        del busy[conn]
                        conn.close()
                        proc.join()
                        yield Outcome(key, error=f"worker process died while running it (exit code {proc.exitcode})")
                        if pending:
                            idle.append(self._start())
        finally:
            for proc, conn in idle + [(p, c) for c, (p, _) in busy.items()]:
                try:
                    conn.send(None)
                except (OSError, ValueError):
                    pass
            for proc, conn in idle + [(p, c) for c, (p, _) in busy.items()]:
                proc.join(timeout=2)
                if proc.is_alive():
                    proc.terminate()
                    proc.join()
                conn.close()


class RayCluster(Executor):
    """Ray Core tasks (``num_cpus=1`` each, resubmitted when their worker or node dies).

    ``address``: a running cluster's address (``auto``, ``HOST:PORT``, ``ray://HOST:PORT``), or
    ``local`` (or None without ``RAY_ADDRESS``) for a local runtime of ``workers`` CPUs. A runtime
    this object started is shut down by :meth:`close`; one that was already initialised is reused."""

    name = "ray"

    def __init__(self, address: str | None = None, workers: int | None = None):
        try:
            import ray
        except ImportError:
            raise WmigraphError("--ray needs Ray: pip install 'wmigraph[ray]'") from None
        self._ray = ray
        self._owns = not ray.is_initialized()
        if self._owns:
            if address == "local" or (not address and not os.environ.get("RAY_ADDRESS")):
                ray.init(
                    num_cpus=workers or available_cores(),
                    include_dashboard=False,
                    log_to_driver=False,
                    configure_logging=False,
                )
            else:
                try:
                    ray.init(address=address or None, log_to_driver=False, configure_logging=False)
                except (ConnectionError, RuntimeError, ValueError) as exc:
                    raise WmigraphError(f"--ray {address or os.environ.get('RAY_ADDRESS')}: {reason_of(exc)}") from None
        self.workers = int(ray.cluster_resources().get("CPU", 1))
        self._task = ray.remote(num_cpus=1, max_retries=RAY_RETRIES)(call_unit)
        if self._owns:
            # One import task per CPU, not waited for: a local runtime's workers import torch,
            # GTSAM and the pipeline (about 3 s) while the driver loads the recordings, not on
            # their first unit. (A runtime_env setup hook instead made Ray start new workers.)
            self._warm = [ray.remote(num_cpus=1)(preload).remote() for _ in range(self.workers)]

    def run(self, units):
        ray = self._ray
        stored: dict[int, Any] = {}  # id(argument) -> its object ref: a recording shared by units is sent once

        def ref(a):
            if id(a) not in stored:
                stored[id(a)] = ray.put(a)
            return stored[id(a)]

        refs = {self._task.remote(u.fn, [ref(a) for a in u.args]): u.key for u in units}
        try:
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1)
                for ref in done:
                    key = refs.pop(ref)
                    try:
                        status, payload = ray.get(ref)
                    except ray.exceptions.RayError as exc:
                        yield Outcome(key, error=f"Ray gave up on it after {RAY_RETRIES} retries: {reason_of(exc)}")
                        continue
                    yield Outcome(key, payload) if status == "ok" else Outcome(key, error=payload)
        finally:
            for ref in refs:
                ray.cancel(ref, force=True)

    def close(self):
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()


def make_executor(workers: int | None = None, ray: str | None = None) -> Executor:
    """The backend the command line asks for: ``ray`` (or ``RAY_ADDRESS`` in the environment) ->
    :class:`RayCluster`; ``workers == 0`` -> :class:`InProcess`; else :class:`LocalProcesses` with
    ``workers`` (default: every core)."""
    if ray is not None or os.environ.get("RAY_ADDRESS"):
        return RayCluster(ray, workers)
    if workers == 0:
        return InProcess()
    return LocalProcesses(workers)


def run_units(
    executor: Executor,
    units: Sequence[Unit],
    desc: str,
    progress: bool = True,
    on_outcome: Callable[[Outcome], None] | None = None,
) -> list[Outcome]:
    """Every unit's outcome, in the order of ``units``, with one progress bar over them;
    ``on_outcome`` sees each as it arrives (to save it, to print a failure)."""
    keys = [u.key for u in units]
    if len(set(keys)) != len(keys):
        raise ValueError("unit keys must be unique")
    got: dict[str, Outcome] = {}
    with tqdm(total=len(units), desc=desc, unit="unit", disable=not progress or not units) as bar:
        for outcome in executor.run(units):
            got[outcome.key] = outcome
            if on_outcome is not None:
                on_outcome(outcome)
            bar.update(1)
    return [got[k] for k in keys]
