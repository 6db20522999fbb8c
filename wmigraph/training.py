"""One training pipeline for every displacement network.

``train(config, data_dir, out)`` reads the recordings (split ``train`` only; ``test`` recordings are
never touched), holds out whole recordings for validation, trains with a progress bar, and writes a
checkpoint that carries the config, a fingerprint of the training windows and the final metrics.
Seeded and deterministic on CPU; CUDA when present and asked for.
"""

from __future__ import annotations

import copy
import hashlib
import tempfile
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from wmigraph.atomic import atomic_file
from wmigraph.calibration import VarianceCalibration, fit_variance_calibration, with_graph_inflate
from wmigraph.datasets import load_recordings, recording_loaders
from wmigraph.errors import ConfigError, WmigraphError
from wmigraph.models import DNet, Ensemble, WMINet, WMINetConfig, gaussian_nll, wc_loss, wheelbase_residual
from wmigraph.predictions import clamp_variance_m2
from wmigraph.presets import load_yaml
from wmigraph.windows import WindowSet, make_windows, reference_noise_m

MODEL_TYPES = ("wminet", "wminet_wc", "wminet_hi", "dnet")
VALIDATION_CHOICES = ("random", "precise_reference")
CHECKPOINT_FORMAT = "wmigraph-checkpoint-1"


@dataclass
class TrainConfig:
    """Training settings; ``training/<model>.yaml`` files hold these keys."""

    model: str
    imus: list[str] = field(default_factory=lambda: ["front_left", "rear_left"])
    window: int = 120
    stride: int = 24
    epochs: int = 400
    batch_size: int = 128
    lr: float = 0.002
    seed: int = 0
    val_fraction: float = 0.15
    # Which training recordings validate: "random" (drawn with the seed) or "precise_reference" (the
    # least noisy reference tracks, whatever the seed: windows.reference_noise_m). The variance
    # calibration is fitted on them, and against a reference noisier than the net's error it cannot
    # tell the one from the other (the WID car: 0.7 cm a step on trial 08, 27 cm on 06). Members of
    # an ensemble then share the split, and the ensemble is calibrated as one net.
    validation: str = "random"
    early_stopping_patience: int | None = None
    # Set (any positive number, the old 'first seconds' length): windows get their gyro biases from
    # the recording's detected rests (wmigraph.rest); unset: raw gyro. Kept by name for old checkpoints.
    bias_calibration_s: float | None = None
    wc_weights: tuple[float, float, float] = (0.5, 0.4, 0.1)
    wc_in_nll: bool = False  # heading-invariant net: add the wheelbase term (needs a front/rear pair)
    # Heading-invariant net: targets without the hub's lever arm swinging with the body's turn
    # (wmigraph.windows.lever_swing_w_m), which one net serving front and rear wheels cannot tell;
    # predictions add it back from the chassis gyro's turn.
    swing_removed: bool = False
    lr_plateau_patience: int | None = None  # D-Net: ReduceLROnPlateau(patience, factor 0.5)
    loss: str = "mse"  # mse | l1 (D-Net)
    net: dict = field(default_factory=dict)
    device: str = "cpu"

    @classmethod
    def from_yaml(cls, path: str | Path) -> "TrainConfig":
        raw = load_yaml(path)
        unknown = set(raw) - set(cls.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"{path}: unknown keys {sorted(unknown)}")
        if raw.get("model") not in MODEL_TYPES:
            raise ConfigError(f"{path}: model must be one of {MODEL_TYPES}, got {raw.get('model')!r}")
        cfg = cls(**raw)
        if cfg.model == "wminet_wc" and len(cfg.imus) != 2:
            raise ConfigError(f"{path}: wminet_wc needs exactly two imus (front, rear on one side)")
        if cfg.validation not in VALIDATION_CHOICES:
            raise ConfigError(f"{path}: validation must be one of {VALIDATION_CHOICES}, got {cfg.validation!r}")
        if cfg.swing_removed and (cfg.model != "wminet_hi" or cfg.wc_in_nll):
            raise ConfigError(f"{path}: swing_removed is for the heading-invariant net without wc_in_nll")
        return cfg

    def to_dict(self) -> dict:
        return {**asdict(self), "wc_weights": list(self.wc_weights)}  # as YAML and checkpoints hold it

    @classmethod
    def of_checkpoint(cls, ckpt: dict) -> "TrainConfig":
        """The settings a checkpoint was trained with; a key it predates has its default."""
        return cls(**ckpt["train_config"])


#: Dataset kind -> (config file prefix, models that evaluation needs for it).
MODEL_SETS = {
    "sim": ("", ("wminet", "wminet_wc", "wminet_hi", "dnet")),
    "wid": ("wid_", ("wminet", "wminet_wc", "wminet_hi", "dnet")),
    "morpinet": ("", ("dnet",)),
}
#: Config files whose name does not follow <prefix><model>.yaml.
_SPECIAL = {("morpinet", "dnet"): "dnet_morpinet.yaml"}


def configs_for(data: str, model: str, folder: str | Path) -> list[tuple[str, Path]]:
    """(model type, training YAML) pairs for ``--model NAME|all`` on dataset spec ``data``."""
    kind = data.split(":", 1)[0] if ":" in data else "sim"
    if kind not in MODEL_SETS:
        raise ConfigError(f"--data {data}: unknown dataset kind {kind!r}")
    prefix, needed = MODEL_SETS[kind]
    models = needed if model == "all" else (model,)
    if model != "all" and model not in MODEL_TYPES:
        raise ConfigError(f"--model must be one of {MODEL_TYPES} or all, got {model!r}")
    out = []
    for m in models:
        path = Path(folder) / _SPECIAL.get((kind, m), f"{prefix}{m}.yaml")
        if not path.is_file():
            raise ConfigError(f"{path}: no training config for {m} on {kind} data (pass --configs DIR)")
        out.append((m, path))
    return out


def build_model(model_type: str, net: dict) -> torch.nn.Module:
    if model_type == "dnet":
        return DNet(**net)
    cfg = WMINetConfig(**{**net, "heading_invariant": model_type == "wminet_hi"})
    return WMINet(cfg)


# ---------------------------------------------------------------- data


def _split_recordings(recs, val_fraction, seed, validation: str = "random"):
    """Training recordings (split 'train' or unlabelled) split by recording into train / validation:
    ``validation`` "random" draws the validation ones with ``seed``, "precise_reference" takes those
    with the least noisy reference (ties by name)."""
    usable = sorted((r for r in recs if r.split != "test"), key=lambda r: r.name)
    if len(usable) < 2:
        raise WmigraphError(f"need at least 2 training recordings to validate by recording, found {len(usable)}")
    if validation == "precise_reference":
        order = np.argsort([reference_noise_m(r) for r in usable], kind="stable")
    else:
        order = np.random.default_rng(seed).permutation(len(usable))
    n_val = max(1, int(round(val_fraction * len(usable))))
    val_idx = set(order[:n_val].tolist())
    return [r for i, r in enumerate(usable) if i not in val_idx], [r for i, r in enumerate(usable) if i in val_idx]


def _dnet_windows(rec, imu_name, window, stride):
    """D-Net windows: ``window`` chassis samples, target the horizontal distance over the window."""
    ws = make_windows(rec, imu_name, window=window, stride=stride)
    x = np.concatenate([ws.acc_mps2, ws.gyr_radps], axis=-1)
    return x, np.linalg.norm(ws.disp_n_m.sum(axis=1), axis=-1).astype(np.float32), ws


def _tensors(cfg: TrainConfig, recs, reference_noise: bool = False) -> dict:
    """Stack the windows of ``recs`` into the tensors the model type needs; ``reference_noise``:
    with each target step's reference noise variance (``ref``, ``ref1``, ``ref2``: what the
    heading-invariant net's calibration needs; not in the training tensors, whose fingerprint
    stays what it was)."""
    if cfg.model == "dnet":
        parts = [_dnet_windows(r, name, cfg.window, cfg.stride) for r in recs for name in cfg.imus if name in r.imus]
        return {
            "x": torch.from_numpy(np.concatenate([p[0] for p in parts])),
            "y": torch.from_numpy(np.concatenate([p[1] for p in parts])),
        }
    if cfg.model == "wminet_wc" or (cfg.model == "wminet_hi" and cfg.wc_in_nll):
        front, rear, wheelbase = [], [], []
        for r in recs:
            a, b = (
                make_windows(
                    r,
                    n,
                    cfg.window,
                    cfg.stride,
                    bias_calibration_s=cfg.bias_calibration_s,
                    reference_noise=reference_noise,
                )
                for n in cfg.imus
            )
            common = np.intersect1d(a.epoch, b.epoch)
            front.append(a.subset(np.isin(a.epoch, common)))
            rear.append(b.subset(np.isin(b.epoch, common)))
            wheelbase.append(np.full(len(common), r.geometry.wheelbase_m))
        f, b = WindowSet.concat(front), WindowSet.concat(rear)
        wheelbase = np.concatenate(wheelbase)
        key = "disp_w_m" if cfg.model == "wminet_hi" else "disp_n_m"
        return {
            "acc1": torch.from_numpy(f.acc_mps2),
            "gyr1": torch.from_numpy(f.gyr_radps),
            "y1": torch.from_numpy(getattr(f, key)),
            "acc2": torch.from_numpy(b.acc_mps2),
            "gyr2": torch.from_numpy(b.gyr_radps),
            "y2": torch.from_numpy(getattr(b, key)),
            "s1": torch.from_numpy(f.start_xy_n_m.astype(np.float32)),
            "s2": torch.from_numpy(b.start_xy_n_m.astype(np.float32)),
            "yaw1": torch.from_numpy(f.yaw0_rad.astype(np.float32)),
            "yaw2": torch.from_numpy(b.yaw0_rad.astype(np.float32)),
            "d": torch.from_numpy(wheelbase.astype(np.float32)),
        } | (
            {"ref1": torch.from_numpy(f.ref_var_m2), "ref2": torch.from_numpy(b.ref_var_m2)} if reference_noise else {}
        )
    ws = WindowSet.concat(
        [
            make_windows(
                r, n, cfg.window, cfg.stride, bias_calibration_s=cfg.bias_calibration_s, reference_noise=reference_noise
            )
            for r in recs
            for n in cfg.imus
        ]
    )
    key = "disp_w_m" if cfg.model == "wminet_hi" else "disp_n_m"
    y = ws.disp_w_m - ws.swing_w_m if cfg.swing_removed else getattr(ws, key)
    extra = {"ref": torch.from_numpy(ws.ref_var_m2)} if reference_noise else {}
    if reference_noise and cfg.swing_removed:
        extra["swing"] = torch.from_numpy(ws.swing_w_m)  # the calibration's relative term: the hub's step
    return {
        "acc": torch.from_numpy(ws.acc_mps2),
        "gyr": torch.from_numpy(ws.gyr_radps),
        "y": torch.from_numpy(y),
    } | extra


def fingerprint(tensors: dict, names: list[str]) -> str:
    h = hashlib.sha256()
    for n in sorted(names):
        h.update(n.encode())
    for k in sorted(tensors):
        h.update(k.encode())
        h.update(tensors[k].numpy().tobytes())
    return h.hexdigest()[:16]


# ---------------------------------------------------------------- loss


def _rotate(disp_w, yaw):
    c, s = torch.cos(yaw), torch.sin(yaw)
    return torch.stack([c * disp_w[..., 0] - s * disp_w[..., 1], s * disp_w[..., 0] + c * disp_w[..., 1]], -1)


def batch_loss(cfg: TrainConfig, model, batch: dict):
    """Loss and the displacement squared error sum (for RMSE) of one batch."""
    if cfg.model == "dnet":
        pred = model(batch["x"])
        err = pred - batch["y"]
        loss = torch.mean(torch.abs(err)) if cfg.loss == "l1" else torch.mean(err**2)
        return loss, float(torch.sum(err.detach() ** 2)), err.numel()
    if "acc1" in batch:
        if cfg.model == "wminet_hi":
            m1, lv1 = model(batch["acc1"], batch["gyr1"])
            m2, lv2 = model(batch["acc2"], batch["gyr2"])
            nll = 0.5 * (gaussian_nll(m1, lv1, batch["y1"]) + gaussian_nll(m2, lv2, batch["y2"]))
            ld = torch.mean(
                wheelbase_residual(
                    _rotate(m1, batch["yaw1"]),
                    _rotate(m2, batch["yaw2"]),
                    batch["s1"],
                    batch["s2"],
                    batch["d"].unsqueeze(1),
                )
                ** 2
            )
            loss = nll + cfg.wc_weights[2] * ld
            sq = float(torch.sum((m1.detach() - batch["y1"]) ** 2) + torch.sum((m2.detach() - batch["y2"]) ** 2))
            return loss, sq, m1.numel() + m2.numel()
        p1, p2 = model(batch["acc1"], batch["gyr1"]), model(batch["acc2"], batch["gyr2"])
        loss, _ = wc_loss(
            p1, p2, batch["y1"], batch["y2"], batch["s1"], batch["s2"], batch["d"].unsqueeze(1), cfg.wc_weights
        )
        sq = float(torch.sum((p1.detach() - batch["y1"]) ** 2) + torch.sum((p2.detach() - batch["y2"]) ** 2))
        return loss, sq, p1.numel() + p2.numel()
    if cfg.model == "wminet_hi":
        mean, log_var = model(batch["acc"], batch["gyr"])
        return (
            gaussian_nll(mean, log_var, batch["y"]),
            float(torch.sum((mean.detach() - batch["y"]) ** 2)),
            mean.numel(),
        )
    pred = model(batch["acc"], batch["gyr"])
    return torch.mean((pred - batch["y"]) ** 2), float(torch.sum((pred.detach() - batch["y"]) ** 2)), pred.numel()


def _batches(tensors, batch_size, generator=None):
    n = next(iter(tensors.values())).shape[0]
    order = torch.randperm(n, generator=generator) if generator is not None else torch.arange(n)
    for i in range(0, n, batch_size):
        idx = order[i : i + batch_size]
        yield {k: v[idx] for k, v in tensors.items()}


def evaluate(cfg, model, tensors, batch_size=4096):
    """Mean loss and per-component displacement RMSE [m] over ``tensors`` (no gradient)."""
    model.eval()
    total, sq, count, n_batches = 0.0, 0.0, 0, 0
    with torch.no_grad():
        for batch in _batches(tensors, batch_size):
            loss, s, c = batch_loss(cfg, model, batch)
            total += float(loss)
            sq += s
            count += c
            n_batches += 1
    model.train()
    return total / max(n_batches, 1), float(np.sqrt(sq / max(count, 1)))


# ---------------------------------------------------------------- training


def train(cfg: TrainConfig, data: str | Path, out: str | Path, resume: bool = False, progress: bool = True) -> dict:
    """Train ``cfg.model`` on the recordings named by ``data`` (a folder, or ``morpinet:PATH``); write the checkpoint to ``out``."""
    out = Path(out)
    device = torch.device(cfg.device if cfg.device != "cuda" or torch.cuda.is_available() else "cpu")
    torch.manual_seed(cfg.seed)
    train_recs, val_recs = _split_recordings(load_recordings(data), cfg.val_fraction, cfg.seed, cfg.validation)
    train_t, val_t = _tensors(cfg, train_recs), _tensors(cfg, val_recs, reference_noise=cfg.model == "wminet_hi")
    names = [r.name for r in train_recs + val_recs]
    fp = fingerprint(train_t, names)
    model = build_model(cfg.model, cfg.net).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sched = (
        torch.optim.lr_scheduler.ReduceLROnPlateau(opt, patience=cfg.lr_plateau_patience, factor=0.5)
        if cfg.lr_plateau_patience
        else None
    )
    history, start_epoch, best = [], 0, (float("inf"), None, -1)
    if resume and out.exists():
        ckpt = torch.load(out, map_location=device, weights_only=False)
        if ckpt.get("data_fingerprint") != fp or TrainConfig.of_checkpoint(ckpt).to_dict() != cfg.to_dict():
            raise WmigraphError(f"{out}: cannot resume: the checkpoint was trained on other data or another config")
        model.load_state_dict(ckpt["state_dict"])
        opt.load_state_dict(ckpt["optimizer"])
        if sched is not None and ckpt.get("scheduler"):
            sched.load_state_dict(ckpt["scheduler"])
        history, start_epoch = ckpt["history"], ckpt["epoch"]
        best = (ckpt["best_val_loss"], ckpt["best_state_dict"], ckpt["best_epoch"])
        torch.set_rng_state(ckpt["rng_state"])
    train_t = {k: v.to(device) for k, v in train_t.items()}
    val_t = {k: v.to(device) for k, v in val_t.items()}
    gen = torch.Generator().manual_seed(cfg.seed)
    for _ in range(start_epoch):  # replay the shuffles so a resumed run matches an uninterrupted one
        torch.randperm(next(iter(train_t.values())).shape[0], generator=gen)
    t0 = time.perf_counter()
    bar = tqdm(
        range(start_epoch, cfg.epochs),
        desc=f"train {cfg.model}",
        unit="epoch",
        disable=not progress,
        initial=start_epoch,
        total=cfg.epochs,
    )
    epoch = start_epoch
    for epoch in bar:
        running, n_batches = 0.0, 0
        for batch in _batches(train_t, cfg.batch_size, gen):
            loss, _, _ = batch_loss(cfg, model, batch)
            opt.zero_grad()
            loss.backward()
            opt.step()
            running += loss.item()
            n_batches += 1
        val_loss, val_rmse = evaluate(cfg, model, val_t)
        if sched is not None:
            sched.step(val_loss)
        history.append({"epoch": epoch + 1, "loss": running / n_batches, "val_loss": val_loss, "val_rmse_m": val_rmse})
        bar.set_postfix(loss=f"{running / n_batches:.3g}", val_loss=f"{val_loss:.3g}", val_rmse=f"{val_rmse:.4f}")
        if val_loss < best[0]:
            best = (val_loss, copy.deepcopy(model.state_dict()), epoch + 1)
        if cfg.early_stopping_patience and epoch + 1 - best[2] >= cfg.early_stopping_patience:
            break
    seconds = time.perf_counter() - t0
    final_state = best[1] if cfg.early_stopping_patience and best[1] is not None else model.state_dict()
    model.load_state_dict(final_state)
    train_loss, train_rmse = evaluate(cfg, model, train_t)
    val_loss, val_rmse = evaluate(cfg, model, val_t)
    ckpt = {
        "format": CHECKPOINT_FORMAT,
        "model_type": cfg.model,
        "net_config": cfg.net,
        "train_config": cfg.to_dict(),
        "state_dict": model.state_dict(),
        "optimizer": opt.state_dict(),
        "scheduler": sched.state_dict() if sched is not None else None,
        "epoch": len(history),
        "history": history,
        "best_val_loss": best[0],
        "best_state_dict": best[1],
        "best_epoch": best[2],
        "rng_state": torch.get_rng_state(),
        "data_fingerprint": fp,
        "recordings": {"train": [r.name for r in train_recs], "validation": [r.name for r in val_recs]},
        "metrics": {
            "train_loss": train_loss,
            "train_rmse_m": train_rmse,
            "val_loss": val_loss,
            "val_rmse_m": val_rmse,
            "train_seconds": seconds,
            "windows_train": int(next(iter(train_t.values())).shape[0]),
        },
        "torch_version": torch.__version__,
    }
    if cfg.model == "wminet_hi":
        model.eval()
        try:
            ckpt["calibration"] = fit_calibration(model, val_t, [r.name for r in val_recs]).to_dict()
        except ValueError as exc:  # too few validation steps: the graph falls back to the raw variance x300
            tqdm.write(f"{out}: variance not calibrated ({exc})")
    with atomic_file(out, "wb") as fh:
        torch.save(ckpt, fh)
    return ckpt


def _residuals(model, tensors: dict, batch_size: int = 4096):
    """(residual, clamped predicted variance, predicted step, the reference's noise variance), each
    (N, 2), of the heading-invariant net over every step of ``tensors``' windows (both wheels of a
    pair); the last zero where ``tensors`` carry no ``ref``. The predicted step is the hub's: with
    the lever's swing where the targets are without it (``swing``), as predictions give it."""
    pairs = (
        [("acc1", "gyr1", "y1", "ref1"), ("acc2", "gyr2", "y2", "ref2")]
        if "acc1" in tensors
        else [("acc", "gyr", "y", "ref")]
    )
    out = []
    device = next(model.parameters()).device
    with torch.inference_mode():
        for a, g, y, ref in pairs:
            for i in range(0, tensors[a].shape[0], batch_size):
                mean, log_var = model(
                    tensors[a][i : i + batch_size].to(device), tensors[g][i : i + batch_size].to(device)
                )
                var, _ = clamp_variance_m2(np.exp(log_var.cpu().numpy().astype(np.float64)))
                m = mean.cpu().numpy().astype(np.float64)
                noise = (
                    tensors[ref][i : i + batch_size].cpu().numpy().astype(np.float64)[..., None] * np.ones(2)
                    if ref in tensors
                    else np.zeros_like(m)
                )
                step = m + tensors["swing"][i : i + batch_size].numpy().astype(np.float64) if "swing" in tensors else m
                out.append((tensors[y][i : i + batch_size].cpu().numpy().astype(np.float64) - m, var, step, noise))
    return tuple(np.concatenate([o[k] for o in out]).reshape(-1, 2) for k in range(4))


def fit_calibration(model, val_tensors: dict, val_names: list[str]) -> VarianceCalibration:
    """The variance calibration of a heading-invariant net, fitted on its validation windows."""
    resid, var, step, ref = _residuals(model, val_tensors)
    return fit_variance_calibration(resid, var, step, ref, recordings=list(val_names))


def validation_recordings(ckpt: dict, data: str | Path, path: str | Path) -> list:
    """The recordings checkpoint ``path`` validated on, read from its training ``data`` (only
    those are loaded); a clear error when one is not there."""
    names = set(ckpt["recordings"]["validation"])
    loaders = [(n, load) for n, load in recording_loaders(data) if n in names]
    missing = sorted(names - {n for n, _ in loaders})
    if missing:
        raise WmigraphError(f"{path}: validation recordings {missing} are not in {data}")
    return [load() for _, load in loaders]


def calibrate_checkpoint(path: str | Path, data: str | Path, out: str | Path | None = None) -> VarianceCalibration:
    """(Re)fit the variance calibration of the heading-invariant checkpoint ``path`` on its own
    validation recordings, read again from ``data`` (the training data); written to ``out``
    (default: in place). The graph inflation is kept."""
    model, ckpt = load_model(path, expected_type="wminet_hi")
    if "members" in ckpt and "recordings" not in ckpt:
        raise WmigraphError(f"{path}: an ensemble's members validated on different recordings; calibrate each member")
    cal = _checkpoint_calibration(model, ckpt, data, path)
    ckpt["calibration"] = cal.to_dict()
    with atomic_file(Path(out or path), "wb") as fh:
        torch.save(ckpt, fh)
    return cal


def _checkpoint_calibration(model, ckpt: dict, data: str | Path, path: str | Path) -> VarianceCalibration:
    """The calibration of ``model`` (checkpoint ``ckpt``, saved as ``path``) fitted on its
    validation recordings read from ``data``, keeping the graph inflation it had."""
    cfg = TrainConfig.of_checkpoint(ckpt)
    names = ckpt["recordings"]["validation"]
    cal = fit_calibration(model, _tensors(cfg, validation_recordings(ckpt, data, path), reference_noise=True), names)
    old = ckpt.get("calibration")
    if old:
        cal = with_graph_inflate(
            cal, old.get("graph_inflate", 1.0), **{k: v for k, v in old.get("report", {}).items() if k != "validation"}
        )
    return cal


def train_member(cfg: TrainConfig, data: str | Path, progress: bool = False) -> dict:
    """One ensemble member (the unit of work of :func:`train_ensemble`): trained in a folder of its
    own, returned as the checkpoint fields an ensemble keeps."""
    with tempfile.TemporaryDirectory() as tmp:
        ck = train(cfg, data, Path(tmp) / "member.pt", progress=progress)
    return {k: ck[k] for k in ("train_config", "state_dict", "epoch", "recordings", "metrics", "data_fingerprint")}


def train_ensemble(
    cfg: TrainConfig, data: str | Path, out: str | Path, members: int, progress: bool = True, executor=None
) -> dict:
    """``members`` trainings of ``cfg`` with seeds ``cfg.seed``, ``cfg.seed + 1``, ... (each its own
    shuffles, initial weights and, where ``cfg.validation`` draws them, validation recordings),
    written as one checkpoint that :func:`load_model` turns into a :class:`wmigraph.models.Ensemble`.
    Members that share their validation recordings make an ensemble with one split
    (``recordings``), whose heading-invariant variance is calibrated as one net's. Members' metrics
    are kept; the ensemble's ``metrics`` are their means (validation: each on its own held-out
    recordings).
    ``executor`` (:mod:`wmigraph.execution`; default in this process) trains the members, each
    with one torch thread, so the checkpoint is the same whatever the backend."""
    from wmigraph.execution import InProcess, Unit, run_units

    if members < 1:
        raise WmigraphError(f"--ensemble must be at least 1, got {members}")
    out = Path(out)
    executor = executor or InProcess()
    units = [
        Unit(
            f"member{i}",
            train_member,
            (replace(cfg, seed=cfg.seed + i), str(data), progress and isinstance(executor, InProcess)),
        )
        for i in range(members)
    ]
    outcomes = run_units(executor, units, f"train {cfg.model} x{members}", progress)
    failed = [(i, o) for i, o in enumerate(outcomes) if not o.ok]
    if failed:
        i, o = failed[0]
        raise WmigraphError(f"{cfg.model} {o.key} (seed {cfg.seed + i}): training failed: {o.error}")
    trained = [o.value for o in outcomes]
    mean = lambda key: float(np.mean([m["metrics"][key] for m in trained]))  # noqa: E731
    ckpt = {
        "format": CHECKPOINT_FORMAT,
        "model_type": cfg.model,
        "net_config": cfg.net,
        "train_config": cfg.to_dict(),
        "members": trained,
        "epoch": max(m["epoch"] for m in trained),
        "data_fingerprint": "+".join(m["data_fingerprint"] for m in trained),  # one per member's split
        "metrics": {
            "train_rmse_m": mean("train_rmse_m"),
            "val_rmse_m": mean("val_rmse_m"),
            "train_seconds": float(sum(m["metrics"]["train_seconds"] for m in trained)),
            "members": members,
        },
        "torch_version": torch.__version__,
    }
    if len({tuple(m["recordings"]["validation"]) for m in trained}) == 1:
        # (validation: precise_reference) the ensemble has one split, and so can be calibrated
        ckpt["recordings"] = trained[0]["recordings"]
        if cfg.model == "wminet_hi":
            try:  # the mixture's variance, fitted on the members' common validation recordings
                ckpt["calibration"] = _checkpoint_calibration(model_of(ckpt), ckpt, data, out).to_dict()
            except ValueError as exc:  # too few validation steps, as for one network
                tqdm.write(f"{out}: variance not calibrated ({exc})")
    with atomic_file(out, "wb") as fh:
        torch.save(ckpt, fh)
    return ckpt


def load_model(path: str | Path, expected_type: str | None = None) -> tuple[torch.nn.Module, dict]:
    """Load a checkpoint; refuse one of another model type with a one-line error."""
    path = Path(path)
    if not path.is_file():
        raise WmigraphError(f"{path}: no such checkpoint")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many types for a corrupt file
        raise WmigraphError(f"{path}: not a readable checkpoint ({type(exc).__name__})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise WmigraphError(f"{path}: not a wmigraph checkpoint")
    if expected_type is not None and ckpt["model_type"] != expected_type:
        raise WmigraphError(f"{path}: model_type is {ckpt['model_type']!r}, expected {expected_type!r}")
    return model_of(ckpt), ckpt


def model_of(ckpt: dict) -> torch.nn.Module:
    """The network a checkpoint dict holds (an :class:`Ensemble` for one with members), in eval mode."""

    def built(state_dict):
        m = build_model(ckpt["model_type"], ckpt["net_config"])
        m.load_state_dict(state_dict)
        return m

    model = (
        Ensemble([built(m["state_dict"]) for m in ckpt["members"]]) if "members" in ckpt else built(ckpt["state_dict"])
    )
    model.eval()
    return model
