"""Per-0.2 s displacement RMSE of the trained networks on held-out and unseen-heading recordings.

    python evaluation/eval_displacements.py [--models data/checkpoints/paper] [--presets paper,headings]

For every simulator preset given (simulated into the user cache on first use), takes its ``test``
recordings and prints, per model: the RMSE of each 0.2 s horizontal displacement [m] (the norm of
the 2D error), in the navigation frame. The heading-invariant net predicts wheel-frame
displacements; they are rotated here with the ground-truth yaw at the start of each step (the
smoother rotates them with its own estimate). D-Net's row is the RMSE of the predicted distance.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from wmigraph.cache import cached_simulation
from wmigraph.recording_io import list_recordings, read_recording
from wmigraph.training import load_model
from wmigraph.windows import make_windows

REPO = Path(__file__).resolve().parents[1]


def _predict(model, ckpt, rec, imu):
    cfg = ckpt["train_config"]
    ws = make_windows(rec, imu, cfg["window"], cfg["window"], bias_calibration_s=cfg.get("bias_calibration_s"))
    with torch.inference_mode():
        if ckpt["model_type"] == "dnet":
            x = torch.from_numpy(np.concatenate([ws.acc_mps2, ws.gyr_radps], axis=-1))
            return model(x).numpy(), np.linalg.norm(ws.disp_n_m.sum(axis=1), axis=-1)
        out = model(torch.from_numpy(ws.acc_mps2), torch.from_numpy(ws.gyr_radps))
        if ckpt["model_type"] == "wminet_hi":
            w = out[0].numpy()
            c, s = np.cos(ws.yaw0_rad), np.sin(ws.yaw0_rad)
            pred = np.stack([c * w[..., 0] - s * w[..., 1], s * w[..., 0] + c * w[..., 1]], -1)
        else:
            pred = out.numpy()
    return pred, ws.disp_n_m


def evaluate(models_dir: Path, presets: list[str]) -> list[dict]:
    rows = []
    for path in sorted(models_dir.glob("*.pt")):
        model, ckpt = load_model(path)
        imus = ckpt["train_config"]["imus"]
        for preset in presets:
            recs = [read_recording(p) for p in list_recordings(cached_simulation(preset))]
            errs, steps = [], []
            for rec in (r for r in recs if r.split == "test"):
                for imu in imus:
                    pred, truth = _predict(model, ckpt, rec, imu)
                    e = pred - truth
                    errs.append(np.abs(e).reshape(-1) if e.ndim == 1 else np.linalg.norm(e, axis=-1).reshape(-1))
                    steps.append(np.abs(truth).reshape(-1) if truth.ndim == 1 else np.linalg.norm(truth, axis=-1).reshape(-1))
            err, step = np.concatenate(errs), np.concatenate(steps)
            rows.append({"model": ckpt["model_type"], "preset": preset, "windows": err.size,
                         "rmse_m": float(np.sqrt(np.mean(err**2))), "mean_step_m": float(step.mean())})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=Path, default=REPO / "data" / "checkpoints" / "paper")
    ap.add_argument("--presets", default="paper,headings")
    args = ap.parse_args()
    rows = evaluate(args.models, args.presets.split(","))
    print(f"{'model':<10} {'test set':<10} {'steps':>7} {'RMSE per step [m]':>18} {'mean step [m]':>14} {'RMSE/step':>10}")
    for r in rows:
        print(f"{r['model']:<10} {r['preset']:<10} {r['windows']:>7d} {r['rmse_m']:>18.4f} {r['mean_step_m']:>14.4f} "
              f"{r['rmse_m'] / r['mean_step_m']:>9.0%}")


if __name__ == "__main__":
    main()
