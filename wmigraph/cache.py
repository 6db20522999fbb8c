"""The user cache: simulated presets are generated once and reused (keyed by preset content)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import yaml

import wmigraph
from wmigraph.sim.simulator import SimConfig, simulate_preset


def cache_dir() -> Path:
    """``$WMIGRAPH_CACHE``, else ``$XDG_CACHE_HOME/wmigraph``, else ``~/.cache/wmigraph``."""
    if os.environ.get("WMIGRAPH_CACHE"):
        return Path(os.environ["WMIGRAPH_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "wmigraph"


def cached_simulation(preset: str, seed: int | None = None, executor=None) -> Path:
    """Folder of the simulated ``preset``; simulated on first use (by ``executor``'s workers)."""
    cfg = SimConfig.load(preset, seed)
    # The key covers the resolved preset (vehicle and sensor included) and the simulator version.
    sensor = {k: float(v) for k, v in vars(cfg.sensor).items()}
    blob = yaml.safe_dump({"raw": cfg.raw, "vehicle": cfg.vehicle, "sensor": sensor, "v": wmigraph.__version__})
    key = hashlib.sha256(blob.encode()).hexdigest()[:12]
    folder = cache_dir() / "sim" / f"{cfg.name}-{key}"
    if not (folder / "simulation.yaml").is_file():
        simulate_preset(preset, folder, seed=seed, overwrite=True, executor=executor)
    return folder
