"""Errors that reach the user as one line: which file, which field, what is wrong."""

from __future__ import annotations

from pathlib import Path


def reason_of(exc: BaseException, limit: int = 300) -> str:
    """An exception as one line (type and message, whitespace folded), for reports and stderr."""
    return " ".join(f"{type(exc).__name__}: {exc}".split())[:limit]


class WmigraphError(Exception):
    """Base class for errors the CLI reports as a single line with exit code 2."""


class DataError(WmigraphError):
    """Bad input data: names the file, the field and the problem."""

    def __init__(self, path: str | Path, field: str | None, problem: str):
        self.path = str(path)
        self.field = field
        self.problem = problem
        where = f"{self.path}: {field}" if field else self.path
        super().__init__(f"{where}: {problem}")


class ConfigError(WmigraphError):
    """Bad configuration (YAML preset, CLI option)."""


class PartialRun(WmigraphError):
    """A run that finished, but with recordings refused or methods failed (exit code 3)."""

    def __init__(self, refused: int, failed: int, report: Path):
        super().__init__(f"{refused} recording(s) refused, {failed} method run(s) failed (listed in {report})")
