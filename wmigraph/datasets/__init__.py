"""Dataset adapters: each turns one dataset's files into :class:`wmigraph.Recording` objects.

A data argument is either a folder in wmigraph's own format (a recording, or a folder of them) or
``<dataset>:<path>`` naming an adapter: ``morpinet:PATH`` (one recording per mission, every DOT),
``morpinet-dots:PATH`` (one recording per mission and DOT, as the published tester scores them) or
``wid:PATH`` (a trial folder or a folder of trials) or ``rosbag:BAG?rig=RIG.yaml`` (a ROS 1 or ROS 2
bag through a rig file; :mod:`wmigraph.datasets.rosbag`). ``@b,c,i`` after the path marks those missions
(``wid:PATH@02,08``: trials) as the test recordings; MoRPINet's default is b, c, i.
``wid:PATH@02?antenna_x_m=-0.8`` loads the WID trials with the GNSS antenna that far ahead of the
car's centre (a leave-one-out fold's own fit; default: the vehicle preset's).
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Callable

from wmigraph.clocks import align_clocks
from wmigraph.errors import DataError, WmigraphError
from wmigraph.recording import Recording
from wmigraph.recording_io import list_recordings, peek_split, read_recording


def recording_loaders(spec: str | Path, tests_only: bool = False) -> list[tuple[str, Callable[[], Recording]]]:
    """(name, loader) for every recording named by ``spec`` (see module docstring); a loader
    raises :class:`wmigraph.errors.DataError` for a recording it must refuse, and hands over the
    recording with its wheel IMU clocks aligned to the chassis IMU's (:mod:`wmigraph.clocks`).
    ``tests_only``: of a folder of recordings in the wmigraph format, when any meta.json says
    ``"split": "test"``, leave out those that say another split (adapters load every recording:
    their split is known after)."""
    return [(name, partial(_aligned, load)) for name, load in _adapter_loaders(spec, tests_only)]


def _aligned(load: Callable[[], Recording]) -> Recording:
    return align_clocks(load())


def load_recording(folder: str | Path) -> Recording:
    """One recording folder in the wmigraph format, as ``load_recordings`` hands it over."""
    return align_clocks(read_recording(folder))


def _adapter_loaders(spec: str | Path, tests_only: bool) -> list[tuple[str, Callable[[], Recording]]]:
    text = str(spec)
    if ":" in text and not Path(text).exists():
        kind, path = text.split(":", 1)
        if kind in ("morpinet", "morpinet-dots"):
            from wmigraph.datasets.morpinet import (
                DEFAULT_TEST_MISSIONS,
                dot_numbers,
                list_missions,
                load_dot,
                load_mission,
            )

            path, at, tests = path.partition("@")
            tests = tuple(t for t in tests.split(",") if t) if at else DEFAULT_TEST_MISSIONS
            if kind == "morpinet":
                return [(f"morpinet_{m}", partial(load_mission, path, m, tests)) for m in list_missions(path)]
            return [
                (f"morpinet_{m}_dot{k}", partial(load_dot, path, m, k, tests))
                for m in list_missions(path)
                for k in dot_numbers(path, m)
            ]
        if kind == "wid":
            from wmigraph.datasets.wid import list_trials, load_trial

            path, _, query = path.partition("?")
            path, _, tests = path.partition("@")
            tests = tuple(t for t in tests.split(",") if t)
            antenna = _wid_antenna_x_m(spec, query)
            return [
                (
                    f"wid_{p.name}",
                    partial(
                        load_trial,
                        p,
                        test=p.name in tests or p.name.replace("trial", "") in tests,
                        antenna_x_m=antenna,
                    ),
                )
                for p in list_trials(path)
            ]
        if kind == "rosbag":
            from wmigraph.datasets.rosbag import load_bag, parse_spec

            bag, rig = parse_spec(path)
            return [(bag.name.removesuffix(".bag"), partial(load_bag, bag, rig))]
        raise WmigraphError(f"unknown dataset {kind!r} in {text!r}; known: morpinet, morpinet-dots, wid, rosbag")
    folders = list_recordings(text)
    if tests_only and any(peek_split(p) == "test" for p in folders):
        folders = [p for p in folders if peek_split(p) in ("test", None)]  # unreadable: read_recording says why
    return [(p.name, partial(read_recording, p)) for p in folders]


def _wid_antenna_x_m(spec, query: str) -> float | None:
    """``?antenna_x_m=X`` of a ``wid:`` spec (the antenna's x from the car's centre [m]); None: the
    vehicle preset's."""
    if not query:
        return None
    key, _, value = query.partition("=")
    try:
        if key != "antenna_x_m":
            raise ValueError
        return float(value)
    except ValueError:
        raise DataError(spec, query, "expected ?antenna_x_m=METRES") from None


def load_recordings(spec: str | Path, refused: list | None = None, tests_only: bool = False) -> list[Recording]:
    """All recordings named by ``spec``, validated. With ``refused`` (a list), a recording that
    cannot be used is appended to it as (name, one-line reason) and the others still load;
    without it, the first refusal raises. ``tests_only``: see :func:`recording_loaders`."""
    recs = []
    for name, load in recording_loaders(spec, tests_only):
        try:
            recs.append(load())
        except DataError as exc:
            if refused is None:
                raise
            refused.append((name, str(exc)))
    return recs
