"""What an interrupted evaluation leaves for ``wmigraph evaluate --resume``.

Each (recording, method) result is saved, as its unit of work finishes, into a folder beside the
results folder (``.<out>.partial``), under a key that covers everything the result depends on: the
recording's data (:func:`recording_fingerprint`), the method, the checkpoints it reads (their file
bytes), the GNSS outages it was scored on and the code (:func:`code_fingerprint`). A resumed run
reuses the results whose key matches and recomputes the rest; the folder is removed once the
results folder is complete. Only successful results are saved: a failed method is retried.
"""

from __future__ import annotations

import hashlib
import json
import pickle
import shutil
from functools import lru_cache
from pathlib import Path

import numpy as np

import wmigraph
from wmigraph.atomic import atomic_file


def _update_arrays(h, *arrays) -> None:
    for a in arrays:
        if a is None:
            h.update(b"none")
            continue
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(a.tobytes())


def recording_fingerprint(rec) -> str:
    """sha256 of a recording's samples, ground truth, GNSS fixes, geometry and meta."""
    h = hashlib.sha256()
    h.update(
        json.dumps(
            {"name": rec.name, "split": rec.split, "geometry": vars(rec.geometry), "meta": rec.meta},
            sort_keys=True,
            default=str,
        ).encode()
    )
    for name in sorted(rec.imus):
        imu = rec.imus[name]
        h.update(f"{name}{imu.rate_hz}{vars(imu.mounting)}".encode())
        _update_arrays(h, imu.t_s, imu.acc_mps2, imu.gyr_radps)
    gt = rec.ground_truth
    if gt is not None:
        _update_arrays(
            h,
            gt.t_s,
            gt.pos_n_m,
            gt.yaw_rad,
            gt.exact_xy_n_m,
            gt.exact_yaw_rad,
            *(gt.hub_xy_n_m[k] for k in sorted(gt.hub_xy_n_m)),
        )
    if rec.gnss is not None:
        g = rec.gnss
        _update_arrays(h, g.t_s, g.pos_n_m, g.sigma_h_m, g.sigma_v_m, g.lever_arm_b_m)
        h.update(f"{g.error_correlation_s}".encode())
    return h.hexdigest()


@lru_cache(maxsize=None)
def _file_digest(path: str, size: int, mtime_ns: int) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def file_fingerprint(path: str | Path) -> str:
    """sha256 of a file's bytes (a checkpoint); 'missing' when it does not exist."""
    p = Path(path)
    if not p.is_file():
        return "missing"
    st = p.stat()
    return _file_digest(str(p.resolve()), st.st_size, st.st_mtime_ns)


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """The package version and a sha256 of its Python sources (an edited checkout is new code)."""
    h = hashlib.sha256(wmigraph.__version__.encode())
    root = Path(wmigraph.__file__).parent
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


class ResultStore:
    """Saved (recording, method) results of one results folder's run."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)

    @classmethod
    def beside(cls, out: str | Path, resume: bool) -> "ResultStore":
        """The store of results folder ``out``; a run that does not resume starts it empty."""
        out = Path(out)
        store = cls(out.parent / f".{out.name}.partial")
        if not resume:
            store.clear()
        return store

    def key(self, rec, method: str, model_fingerprints: dict, outages_s) -> str:
        fp = rec.derived.get("fingerprint")
        if fp is None:
            fp = rec.derived["fingerprint"] = recording_fingerprint(rec)
        blob = json.dumps(
            {
                "recording": fp,
                "method": method,
                "models": model_fingerprints,
                "code": code_fingerprint(),
                "outages_s": None if outages_s is None else np.asarray(outages_s).tolist(),
            },
            sort_keys=True,
        )
        return hashlib.sha256(blob.encode()).hexdigest()[:32]

    def get(self, key: str):
        p = self.folder / f"{key}.pkl"
        if not p.is_file():
            return None
        try:
            return pickle.loads(p.read_bytes())
        except Exception:  # noqa: BLE001 -- a damaged entry is recomputed
            return None

    def put(self, key: str, value) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        with atomic_file(self.folder / f"{key}.pkl", "wb") as fh:
            pickle.dump(value, fh)

    def clear(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)
