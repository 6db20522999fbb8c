"""Locate and load the YAML presets shipped in ``data/`` (vehicles, sensors, simulator scenarios)."""

from __future__ import annotations

from pathlib import Path

import yaml

from wmigraph.errors import ConfigError


def data_dir() -> Path:
    """The presets folder: ``data/`` of a source checkout, or the copy packed into a wheel."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "_data", here.parent / "data"):
        if (candidate / "vehicles").is_dir():
            return candidate
    raise ConfigError(f"preset folder not found next to {here}")


def load_yaml(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    try:
        content = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(content, dict):
        raise ConfigError(f"{path}: top level must be a mapping")
    return content


def available(kind: str) -> list[str]:
    """Names of the presets of one kind (``vehicles``, ``sensors``, ``sim``)."""
    return sorted(p.stem for p in (data_dir() / kind).glob("*.yaml"))


def load_preset(kind: str, name_or_path: str | Path) -> dict:
    """Load preset ``name_or_path``: a file path, or a name under ``data/<kind>/``."""
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml") or candidate.is_file():
        return load_yaml(candidate)
    path = data_dir() / kind / f"{name_or_path}.yaml"
    if not path.is_file():
        raise ConfigError(f"unknown {kind} preset {str(name_or_path)!r}; available: {', '.join(available(kind))}")
    return load_yaml(path)
