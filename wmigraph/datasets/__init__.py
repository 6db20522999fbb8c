"""Dataset adapters: each turns one dataset's files into :class:`wmigraph.Recording` objects.

A data argument is either a folder in wmigraph's own format (a recording, or a folder of them) or
``<dataset>:<path>`` naming an adapter: ``morpinet:PATH`` or ``wid:PATH`` (a trial folder or a folder
of trials; ``wid:PATH@02,08`` marks those trials as test recordings).
"""

from __future__ import annotations

from pathlib import Path

from wmigraph.errors import WmigraphError
from wmigraph.recording import Recording
from wmigraph.recording_io import list_recordings, read_recording


def load_recordings(spec: str | Path) -> list[Recording]:
    """All recordings named by ``spec`` (see module docstring), validated."""
    text = str(spec)
    if ":" in text and not Path(text).exists():
        kind, path = text.split(":", 1)
        if kind == "morpinet":
            from wmigraph.datasets.morpinet import load_missions

            return load_missions(path)
        if kind == "wid":
            from wmigraph.datasets.wid import load_trials

            path, _, tests = path.partition("@")
            return load_trials(path, tuple(t for t in tests.split(",") if t))
        raise WmigraphError(f"unknown dataset {kind!r} in {text!r}; known: morpinet, wid")
    return [read_recording(p) for p in list_recordings(text)]
