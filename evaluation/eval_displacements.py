"""Per-0.2 s displacement RMSE of the trained networks on held-out and unseen-heading recordings.

    python evaluation/eval_displacements.py [--models data/checkpoints/paper] [--data paper,headings]
    python evaluation/eval_displacements.py --models data/checkpoints/morpinet --data morpinet:../shared/data/morpinet --per-recording

``--data``: simulator preset names (simulated into the user cache on first use) or data specs
(a folder, ``morpinet:PATH``). Takes their ``test`` recordings and prints, per model: the RMSE of
each 0.2 s horizontal displacement [m] (the norm of the 2D error), in the navigation frame, and the
predicted steps' summed forward length (along the true heading) against the true one [%]. The heading-invariant net predicts wheel-frame
displacements; they are rotated here with the ground-truth yaw at the start of each step (the
smoother rotates them with its own estimate). D-Net's row is the RMSE of the predicted distance.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from wmigraph.cache import cached_simulation
from wmigraph.datasets import load_recordings
from wmigraph.predictions import window_predictions
from wmigraph.training import load_model
from wmigraph.windows import make_windows

REPO = Path(__file__).resolve().parents[1]


def _predict(model, ckpt, rec, imu):
    """(prediction, truth, yaw at each step's start or None for D-Net's distances)."""
    if ckpt["model_type"] == "wminet_hi":
        # The hub's step as every reader gets it (with the lever's swing for a net trained without).
        ws, w, _, _ = window_predictions(model, ckpt, rec, imu)
        c, s = np.cos(ws.yaw0_rad), np.sin(ws.yaw0_rad)
        return np.stack([c * w[..., 0] - s * w[..., 1], s * w[..., 0] + c * w[..., 1]], -1), ws.disp_n_m, ws.yaw0_rad
    cfg = ckpt["train_config"]
    ws = make_windows(rec, imu, cfg["window"], cfg["window"], bias_calibration_s=cfg.get("bias_calibration_s"))
    with torch.inference_mode():
        if ckpt["model_type"] == "dnet":
            x = torch.from_numpy(np.concatenate([ws.acc_mps2, ws.gyr_radps], axis=-1))
            return model(x).numpy(), np.linalg.norm(ws.disp_n_m.sum(axis=1), axis=-1), None
        pred = model(torch.from_numpy(ws.acc_mps2), torch.from_numpy(ws.gyr_radps)).numpy()
    return pred, ws.disp_n_m, ws.yaw0_rad


def _recordings(spec: str):
    if ":" in spec or Path(spec).exists():
        return load_recordings(spec)
    return load_recordings(cached_simulation(spec))


def _norms(x):
    return np.abs(x).reshape(-1) if x.ndim == 1 else np.linalg.norm(x, axis=-1).reshape(-1)


def _forward(disp_n, yaw0):
    """Nav-frame steps' component along the body's true heading at each step's start (D-Net's
    distances as they are): what a distance bias moves, and not the reference's noise across."""
    if yaw0 is None:
        return disp_n.reshape(-1)
    return (np.cos(yaw0) * disp_n[..., 0] + np.sin(yaw0) * disp_n[..., 1]).reshape(-1)


def _row(model_type, name, errs, steps, lengths):
    err, step = np.concatenate(errs), np.concatenate(steps)
    pred_fwd, true_fwd = (np.concatenate([x[k] for x in lengths]) for k in (0, 1))
    return {
        "model": model_type,
        "data": name,
        "windows": err.size,
        "rmse_m": float(np.sqrt(np.mean(err**2))),
        "mean_step_m": float(step.mean()),
        # The predicted steps' summed forward length against the true one: a bias that the per-step
        # RMSE hides (a step's norm would count the noise across as length).
        "distance_err_pct": float(100.0 * (pred_fwd.sum() / true_fwd.sum() - 1.0)),
    }


def evaluate(models_dir: Path, specs: list[str], per_recording: bool = False) -> list[dict]:
    rows = []
    data = {spec: [r for r in _recordings(spec) if r.split == "test"] for spec in specs}
    for path in sorted(models_dir.glob("*.pt")):
        model, ckpt = load_model(path)
        imus = ckpt["train_config"]["imus"]
        for spec, recs in data.items():
            errs, steps, lengths = [], [], []
            for rec in recs:
                rec_errs, rec_steps, rec_lengths = [], [], []
                for imu in (n for n in imus if n in rec.imus):
                    pred, truth, yaw0 = _predict(model, ckpt, rec, imu)
                    rec_errs.append(_norms(pred - truth))
                    rec_steps.append(_norms(truth))
                    rec_lengths.append((_forward(pred, yaw0), _forward(truth, yaw0)))
                if per_recording and rec_errs:
                    rows.append(_row(ckpt["model_type"], rec.name, rec_errs, rec_steps, rec_lengths))
                errs += rec_errs
                steps += rec_steps
                lengths += rec_lengths
            name = Path(spec).name if ":" not in spec else spec.split(":")[0]
            rows.append(_row(ckpt["model_type"], name, errs, steps, lengths))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=Path, default=REPO / "data" / "checkpoints" / "paper")
    ap.add_argument("--data", default="paper,headings")
    ap.add_argument("--per-recording", action="store_true")
    args = ap.parse_args()
    rows = evaluate(args.models, args.data.split(","), args.per_recording)
    print(
        f"{'model':<10} {'test set':<16} {'steps':>7} {'RMSE per step [m]':>18} {'mean step [m]':>14} {'RMSE/step':>10}"
        f" {'summed length [%]':>18}"
    )
    for r in rows:
        print(
            f"{r['model']:<10} {r['data']:<16} {r['windows']:>7d} {r['rmse_m']:>18.4f} {r['mean_step_m']:>14.4f} "
            f"{r['rmse_m'] / r['mean_step_m']:>9.0%} {r['distance_err_pct']:>+17.1f}%"
        )


if __name__ == "__main__":
    main()
