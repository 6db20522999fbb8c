"""Read and write recordings in wmigraph's on-disk format, validating everything on read.

One folder per recording::

    meta.json           geometry, IMU mountings, split, free metadata
    imu_<name>.csv      t_s,acc_x_mps2,acc_y_mps2,acc_z_mps2,gyr_x_radps,gyr_y_radps,gyr_z_radps
    gt.csv              t_s,x_m,y_m,z_m,yaw_rad[,<wheel>_x_m,<wheel>_y_m ...]   (optional)
    truth.csv           t_s,x_m,y_m,yaw_rad  noise-free reference track at gt.csv's epochs (simulator only)
    gnss.csv            t_s,x_m,y_m,z_m,sigma_h_m,sigma_v_m  GNSS antenna fixes (optional; the antenna's
                        body-frame lever arm from the reference point in meta.json "gnss_lever_arm_m",
                        optionally the receiver's error correlation time [s] in "gnss_error_correlation_s")

Positions are in the ENU navigation frame of :mod:`wmigraph.frames`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from wmigraph.atomic import atomic_dir
from wmigraph.errors import DataError
from wmigraph.gaps import MIN_USABLE_S, bad_sample_mask, fill_short_holes, gap_summary, gaps_of, slots_from_times
from wmigraph.recording import (
    LOCATIONS,
    WHEEL_NAMES,
    GnssFixes,
    GroundTruth,
    ImuStream,
    Mounting,
    Recording,
    VehicleGeometry,
)

FORMAT_VERSION = 1
IMU_COLUMNS = ("t_s", "acc_x_mps2", "acc_y_mps2", "acc_z_mps2", "gyr_x_radps", "gyr_y_radps", "gyr_z_radps")
GT_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "yaw_rad")
TRUTH_COLUMNS = ("t_s", "x_m", "y_m", "yaw_rad")
GNSS_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "sigma_h_m", "sigma_v_m")
GNSS_LEVER_FIELD = "gnss_lever_arm_m"
GNSS_CORRELATION_FIELD = "gnss_error_correlation_s"
GEOMETRY_FIELDS = ("wheel_radius_m", "wheelbase_m", "track_m")

#: Relative deviation of the median sample interval from the declared rate that is refused.
RATE_TOLERANCE = 0.05
#: Full-scale range of MEMS gyros such as the Xsens DOT (2000 deg/s). A wheel spinning faster than
#: this is implausible, so larger values mean the file is in deg/s.
WHEEL_GYRO_LIMIT_RADPS = np.deg2rad(2000.0)
#: A vehicle body does not turn at 10 rad/s (573 deg/s); a chassis gyro above it is in deg/s.
CHASSIS_GYRO_LIMIT_RADPS = 10.0


def _is_recording_dir(path: Path) -> bool:
    return (path / "meta.json").is_file()


def list_recordings(root: str | Path) -> list[Path]:
    """Recording folders at ``root``: ``root`` itself if it is one, else its sub-folders that are."""
    root = Path(root)
    if not root.exists():
        raise DataError(root, None, "no such file or folder")
    if not root.is_dir():
        raise DataError(root, None, "not a folder")
    if _is_recording_dir(root):
        return [root]
    found = sorted(p for p in root.iterdir() if p.is_dir() and _is_recording_dir(p))
    if not found:
        raise DataError(root, None, "no recordings found (no meta.json here or in any sub-folder)")
    return found


def peek_split(folder: str | Path) -> str | None:
    """A recording folder's ``split`` from its meta.json alone (None when absent or unreadable:
    :func:`read_recording` is what validates), to skip the recordings a run does not need."""
    try:
        return json.loads((Path(folder) / "meta.json").read_text()).get("split")
    except (OSError, ValueError, AttributeError):
        return None


def split_recordings(folders, split: str) -> list[str]:
    """The recording folders under each of ``folders`` whose meta.json says ``split`` (paths as
    strings, in order): the training or test runs an evaluation script works on."""
    return [str(p) for folder in folders for p in list_recordings(folder) if peek_split(p) == split]


def _require(mapping: dict, key: str, path: Path, where: str):
    if key not in mapping:
        raise DataError(path, f"{where}{key}", "missing")
    return mapping[key]


def _vector(value, n: int, path: Path, field: str) -> tuple[float, ...]:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise DataError(path, field, f"expected a list of {n} numbers, got {value!r}") from None
    if arr.size != n or not np.all(np.isfinite(arr)):
        raise DataError(path, field, f"expected {n} finite numbers, got {value!r}")
    return tuple(float(v) for v in arr)


def _positive(value, path: Path, field: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DataError(path, field, f"expected a number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise DataError(path, field, f"must be a positive number, got {value!r}")
    return v


def _parse_meta(path: Path) -> dict:
    if not path.is_file():
        raise DataError(path, None, "missing file")
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DataError(path, None, f"not valid JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(meta, dict):
        raise DataError(path, None, "top level must be a JSON object")
    return meta


def _parse_mounting(entry: dict, path: Path, name: str) -> tuple[Mounting, float]:
    where = f"imus.{name}."
    if not isinstance(entry, dict):
        raise DataError(path, f"imus.{name}", "must be an object")
    location = _require(entry, "location", path, where)
    if location not in LOCATIONS:
        raise DataError(path, f"{where}location", f"unknown location {location!r}; expected one of {list(LOCATIONS)}")
    lever = _vector(_require(entry, "lever_arm_m", path, where), 3, path, f"{where}lever_arm_m")
    rate = _positive(_require(entry, "rate_hz", path, where), path, f"{where}rate_hz")
    rpy = _vector(entry.get("rpy_body_sensor_rad", [0, 0, 0]), 3, path, f"{where}rpy_body_sensor_rad")
    spin = None
    radial = 0.0
    if location in WHEEL_NAMES:
        spin = _vector(_require(entry, "spin_axis_sensor", path, where), 3, path, f"{where}spin_axis_sensor")
        norm = float(np.linalg.norm(spin))
        if abs(norm - 1.0) > 1e-3:
            raise DataError(path, f"{where}spin_axis_sensor", f"must be a unit vector (norm {norm:.4f})")
        radial = float(entry.get("radial_offset_m", 0.0))
        if not np.isfinite(radial) or radial < 0:
            raise DataError(path, f"{where}radial_offset_m", f"must be >= 0, got {radial!r}")
    radial_axis = None
    if location in WHEEL_NAMES and entry.get("radial_axis_sensor") is not None:
        radial_axis = _vector(entry["radial_axis_sensor"], 3, path, f"{where}radial_axis_sensor")
        inplane = np.asarray(radial_axis) - np.asarray(spin) * float(np.dot(spin, radial_axis))
        if np.linalg.norm(inplane) < 0.5:
            raise DataError(path, f"{where}radial_axis_sensor", "must point away from the spin axis")
    return Mounting(location, lever, spin, radial, rpy, radial_axis), rate


def _read_numeric_csv(path: Path, columns: tuple[str, ...], strict: bool = True) -> pd.DataFrame:
    """The CSV as floats. ``strict``: a non-numeric or non-finite value is refused (ground truth);
    otherwise it becomes NaN for the caller to mark (IMU samples)."""
    if not path.is_file():
        raise DataError(path, None, "missing file")
    try:
        df = pd.read_csv(path)
    except pd.errors.EmptyDataError:
        raise DataError(path, None, "file is empty") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise DataError(path, None, f"not a readable CSV ({str(exc).splitlines()[0]})") from None
    df.columns = [str(c).strip() for c in df.columns]
    for col in columns:
        if col not in df.columns:
            raise DataError(path, col, f"missing column (header must contain {','.join(columns)})")
    if len(df) < 2:
        raise DataError(path, None, f"needs at least 2 data rows, has {len(df)}")
    for col in df.columns:
        series = df[col]
        if not strict:
            df[col] = pd.to_numeric(series, errors="coerce")
            continue
        if not pd.api.types.is_numeric_dtype(series):
            numeric = pd.to_numeric(series, errors="coerce")
            bad = numeric.isna() & series.notna()
            if bad.any():
                row = int(np.flatnonzero(bad.to_numpy())[0])
                raise DataError(path, col, f"non-numeric value {series.iloc[row]!r} in data row {row + 1}")
            df[col] = numeric
        values = df[col].to_numpy(dtype=float)
        finite = np.isfinite(values)
        if not finite.all():
            row = int(np.flatnonzero(~finite)[0])
            raise DataError(path, col, f"non-finite value {float(values[row])!r} in data row {row + 1}")
    return df


def _check_time(path: Path, t: np.ndarray) -> None:
    dt = np.diff(t)
    if np.any(dt <= 0):
        row = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise DataError(
            path,
            "t_s",
            f"time not strictly increasing at data row {row + 1} ({float(t[row - 1])!r} -> {float(t[row])!r})",
        )


def _read_imu(path: Path, name: str, mounting: Mounting, rate_hz: float) -> tuple[ImuStream, dict]:
    """One IMU file -> (stream, defects report). Bad samples (non-finite, duplicated or backwards
    time, clipped, stuck) are dropped; holes of a few samples interpolated, longer ones kept as
    gaps (:mod:`wmigraph.gaps`). Units and rate are checked on the good samples."""
    df = _read_numeric_csv(path, IMU_COLUMNS, strict=False)
    t_raw = df["t_s"].to_numpy(float)
    acc_raw = df[list(IMU_COLUMNS[1:4])].to_numpy(float)
    gyr_raw = df[list(IMU_COLUMNS[4:7])].to_numpy(float)
    bad, causes = bad_sample_mask(t_raw, acc_raw, gyr_raw)
    good = ~bad
    if good.sum() < 2:
        raise DataError(path, None, f"no usable samples ({len(df)} rows, {int(bad.sum())} bad)")
    # Units first, on the finite samples: a file in deg/s would otherwise look clipped, not wrong.
    # Clipped samples are left out of that check only when they are few (a clipping sensor), not
    # when most moving samples are (a file in other units).
    finite = np.isfinite(acc_raw).all(axis=1) & np.isfinite(gyr_raw).all(axis=1)
    unit_rows = finite & ~bad if causes["clipped"] < 0.05 * len(df) else finite
    _check_units(path, acc_raw[unit_rows], gyr_raw[unit_rows], mounting)
    t_good = t_raw[good]
    median_dt = float(np.median(np.diff(t_good)))
    declared_dt = 1.0 / rate_hz
    if abs(median_dt - declared_dt) > RATE_TOLERANCE * declared_dt:
        raise DataError(
            path, "t_s", f"sample rate {1.0 / median_dt:.2f} Hz differs from the declared {rate_hz:g} Hz in meta.json"
        )
    t, (acc, gyr), filled, _ = fill_short_holes(
        slots_from_times(t_good, rate_hz), t_good, [acc_raw[good], gyr_raw[good]]
    )
    for col, x in zip(IMU_COLUMNS[1:], np.column_stack([acc, gyr]).T):
        if np.ptp(x) == 0.0:
            raise DataError(path, col, f"constant ({x[0]:g}) over the whole file: a dead axis")
    stream = ImuStream(name=name, t_s=t, acc_mps2=acc, gyr_radps=gyr, mounting=mounting, rate_hz=rate_hz)
    usable = float(len(t)) / rate_hz
    if usable < MIN_USABLE_S:
        raise DataError(path, None, f"only {usable:.1f} s of usable samples")
    report = {}
    if bad.any() or filled or len(gaps_of(stream)):
        report = {
            "bad_samples": int(bad.sum()),
            **{k: v for k, v in causes.items() if v},
            "interpolated_samples": filled,
            **gap_summary(stream),
        }
    return stream, report


def _check_units(path: Path, acc: np.ndarray, gyr: np.ndarray, mounting: Mounting) -> None:
    acc_norm = float(np.median(np.linalg.norm(acc, axis=1)))
    if 0.3 < acc_norm < 3.0:
        raise DataError(
            path, "acc_*_mps2", f"median |acc| is {acc_norm:.3f}: values look like g, expected m/s^2 (~9.81 at rest)"
        )
    if acc_norm < 5.0:
        raise DataError(
            path, "acc_*_mps2", f"median |acc| is {acc_norm:.3f} m/s^2, implausibly far below gravity (9.81)"
        )
    gyr_p999 = float(np.quantile(np.linalg.norm(gyr, axis=1), 0.999))
    limit = WHEEL_GYRO_LIMIT_RADPS if mounting.is_wheel else CHASSIS_GYRO_LIMIT_RADPS
    if gyr_p999 > limit:
        raise DataError(
            path,
            "gyr_*_radps",
            f"99.9th percentile |gyr| is {gyr_p999:.1f}, above the plausible {limit:.1f} rad/s: values look like deg/s",
        )


def _read_gt(path: Path) -> GroundTruth:
    df = _read_numeric_csv(path, GT_COLUMNS)
    t = df["t_s"].to_numpy(float)
    _check_time(path, t)
    hubs = {}
    for wheel in WHEEL_NAMES:
        cx, cy = f"{wheel}_x_m", f"{wheel}_y_m"
        if (cx in df.columns) != (cy in df.columns):
            missing = cy if cx in df.columns else cx
            raise DataError(path, missing, "missing column (hub columns come in x/y pairs)")
        if cx in df.columns:
            hubs[wheel] = df[[cx, cy]].to_numpy(float)
    return GroundTruth(
        t_s=t, pos_n_m=df[["x_m", "y_m", "z_m"]].to_numpy(float), yaw_rad=df["yaw_rad"].to_numpy(float), hub_xy_n_m=hubs
    )


def _read_truth(path: Path, gt: GroundTruth) -> None:
    df = _read_numeric_csv(path, TRUTH_COLUMNS)
    t = df["t_s"].to_numpy(float)
    if len(t) != len(gt.t_s) or np.max(np.abs(t - gt.t_s)) > 1e-6:
        raise DataError(path, "t_s", "epochs differ from gt.csv's")
    gt.exact_xy_n_m = df[["x_m", "y_m"]].to_numpy(float)
    gt.exact_yaw_rad = df["yaw_rad"].to_numpy(float)


def _read_gnss(path: Path, meta: dict, meta_path: Path) -> tuple[GnssFixes | None, dict]:
    """gnss.csv -> (fixes, defects report). A fix with a non-finite or non-positive value, or a
    time not after the previous good fix's, is dropped and counted (the others stay usable). An
    empty (NaN) sigma is a receiver that gives none: kept (``data_quality`` counts them)."""
    lever = _vector(_require(meta, GNSS_LEVER_FIELD, meta_path, ""), 3, meta_path, GNSS_LEVER_FIELD)
    tau = meta.get(GNSS_CORRELATION_FIELD)
    if tau is not None:
        (tau,) = _vector(tau, 1, meta_path, GNSS_CORRELATION_FIELD)
        if tau < 0:
            raise DataError(meta_path, GNSS_CORRELATION_FIELD, f"a correlation time must be >= 0 s, got {tau}")
    df = _read_numeric_csv(path, GNSS_COLUMNS, strict=False)
    data = df[list(GNSS_COLUMNS)].to_numpy(float)
    sig = data[:, 4:6]
    unknown = np.isnan(sig)
    good = np.isfinite(data[:, :4]).all(axis=1) & (unknown | (np.isfinite(sig) & (sig > 0))).all(axis=1)
    last = -np.inf
    for i in np.flatnonzero(good):  # a time that goes backwards or repeats: that fix is dropped
        if data[i, 0] <= last:
            good[i] = False
        else:
            last = data[i, 0]
    report = {"bad_fixes": int((~good).sum())} if not good.all() else {}
    if good.sum() < 1:
        return None, {"bad_fixes": int(len(good)), "dropped": "no usable fix"}
    d = data[good]
    return GnssFixes(d[:, 0], d[:, 1:4], d[:, 4], d[:, 5], np.array(lever), tau), report


#: meta.json fields a Recording holds as attributes; the others go to ``Recording.meta``.
_META_FIELDS_READ = {"geometry", "imus", "split", "name"}


def _rig_of_meta(meta: dict, meta_path: Path) -> tuple[VehicleGeometry, dict]:
    """The geometry and {IMU name: (mounting, rate [Hz])} of a ``meta.json``'s contents."""
    geo = _require(meta, "geometry", meta_path, "")
    if not isinstance(geo, dict):
        raise DataError(meta_path, "geometry", "must be an object")
    geometry = VehicleGeometry(
        **{k: _positive(_require(geo, k, meta_path, "geometry."), meta_path, f"geometry.{k}") for k in GEOMETRY_FIELDS}
    )
    imus_meta = _require(meta, "imus", meta_path, "")
    if not isinstance(imus_meta, dict) or not imus_meta:
        raise DataError(meta_path, "imus", "must be a non-empty object of IMU name -> mounting")
    return geometry, {name: _parse_mounting(entry, meta_path, name) for name, entry in imus_meta.items()}


def rig_recording(meta: dict, meta_path: str | Path) -> Recording:
    """A recording without samples from a ``meta.json``'s contents (``meta_path`` names it in
    errors): its IMUs' names, mountings and rates and its geometry, what a streaming smoother is
    told of a rig before the first sample."""
    meta_path = Path(meta_path)
    geometry, mountings = _rig_of_meta(meta, meta_path)
    empty = np.zeros((0, 3))
    imus = {n: ImuStream(n, np.zeros(0), empty, empty, m, rate) for n, (m, rate) in mountings.items()}
    return Recording(
        name=str(meta.get("name", meta_path.stem)),
        imus=imus,
        geometry=geometry,
        meta={k: v for k, v in meta.items() if k not in _META_FIELDS_READ},
    )


def read_recording(folder: str | Path) -> Recording:
    """Read and validate one recording folder; raise :class:`DataError` naming file, field and problem."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(folder, None, "no such recording folder")
    meta_path = folder / "meta.json"
    meta = _parse_meta(meta_path)
    geometry, mountings = _rig_of_meta(meta, meta_path)
    imus, defects, missing, dropped = {}, {}, [], {}
    for name, (mounting, rate) in mountings.items():
        path = folder / f"imu_{name}.csv"
        if not path.is_file():  # go on without it (marked): the others may be enough
            missing.append(path.name)
            continue
        try:
            imus[name], report = _read_imu(path, name, mounting, rate)
        except DataError as exc:
            # Unit, rate and column errors are the converter's: refuse. Unusable data: drop the IMU.
            if exc.field in ("t_s", "acc_*_mps2", "gyr_*_radps") or "missing column" in exc.problem:
                raise
            dropped[name] = str(exc)
            continue
        if report:
            defects[name] = report
    if not imus:
        raise DataError(folder, "imus", "no usable IMU: " + "; ".join(missing + list(dropped.values())))
    split = meta.get("split")
    if split not in (None, "train", "test"):
        raise DataError(meta_path, "split", f"must be 'train' or 'test', got {split!r}")
    gt_path = folder / "gt.csv"
    gt = _read_gt(gt_path) if gt_path.exists() else None
    truth_path = folder / "truth.csv"
    if truth_path.exists():
        if gt is None:
            raise DataError(truth_path, None, "present without gt.csv")
        _read_truth(truth_path, gt)
    gnss_path = folder / "gnss.csv"
    gnss = None
    if gnss_path.exists():
        gnss, report = _read_gnss(gnss_path, meta, meta_path)
        if report:
            defects["gnss"] = report
    return Recording(
        name=str(meta.get("name", folder.name)),
        imus=imus,
        geometry=geometry,
        ground_truth=gt,
        split=split,
        meta={
            **{k: v for k, v in meta.items() if k not in _META_FIELDS_READ},
            "defects": defects,
            "missing_files": missing,
            "dropped_imus": dropped,
        },
        gnss=gnss,
    )


def _write_csv(path: Path, header: tuple[str, ...], data: np.ndarray, fmt: list[str]) -> None:
    # np.savetxt with fixed formats keeps files byte-identical for identical inputs.
    np.savetxt(path, data, delimiter=",", header=",".join(header), comments="", fmt=fmt)


def write_recording_into(rec: Recording, folder: Path) -> None:
    """Write ``rec`` into an existing empty ``folder`` (no atomicity; see :func:`write_recording`)."""
    meta = {k: v for k, v in rec.meta.items() if k not in ("defects", "missing_files", "dropped_imus")}
    meta.update(
        {
            "name": rec.name,
            "format_version": FORMAT_VERSION,
            "nav_frame": "ENU",
            "geometry": rec.geometry.to_dict(),
            "imus": {n: {**s.mounting.to_dict(), "rate_hz": s.rate_hz} for n, s in rec.imus.items()},
        }
    )
    if rec.split is not None:
        meta["split"] = rec.split
    if rec.gnss is not None:
        meta[GNSS_LEVER_FIELD] = [float(v) for v in rec.gnss.lever_arm_b_m]
        if rec.gnss.error_correlation_s is not None:
            meta[GNSS_CORRELATION_FIELD] = float(rec.gnss.error_correlation_s)
        else:
            meta.pop(GNSS_CORRELATION_FIELD, None)
    (folder / "meta.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    imu_fmt = ["%.6f"] + ["%.6f"] * 3 + ["%.7f"] * 3
    for name, s in rec.imus.items():
        _write_csv(folder / f"imu_{name}.csv", IMU_COLUMNS, np.column_stack([s.t_s, s.acc_mps2, s.gyr_radps]), imu_fmt)
    gt = rec.ground_truth
    if gt is not None:
        cols = list(GT_COLUMNS)
        blocks = [gt.t_s[:, None], gt.pos_n_m, gt.yaw_rad[:, None]]
        for wheel in WHEEL_NAMES:
            if wheel in gt.hub_xy_n_m:
                cols += [f"{wheel}_x_m", f"{wheel}_y_m"]
                blocks.append(gt.hub_xy_n_m[wheel])
        _write_csv(folder / "gt.csv", tuple(cols), np.hstack(blocks), ["%.6f"] + ["%.5f"] * (len(cols) - 1))
        if gt.exact_xy_n_m is not None:
            _write_csv(
                folder / "truth.csv",
                TRUTH_COLUMNS,
                np.column_stack([gt.t_s, gt.exact_xy_n_m, gt.exact_yaw_rad]),
                ["%.6f", "%.6f", "%.6f", "%.7f"],
            )
    if rec.gnss is not None:
        f = rec.gnss
        _write_csv(
            folder / "gnss.csv",
            GNSS_COLUMNS,
            np.column_stack([f.t_s, f.pos_n_m, f.sigma_h_m, f.sigma_v_m]),
            ["%.6f"] + ["%.4f"] * 5,
        )


def write_recording(rec: Recording, folder: str | Path, overwrite: bool = False) -> Path:
    """Write ``rec`` to ``folder`` atomically (temporary folder, then rename)."""
    with atomic_dir(folder, overwrite=overwrite) as tmp:
        write_recording_into(rec, tmp)
    return Path(folder)
