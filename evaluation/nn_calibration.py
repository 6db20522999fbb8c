"""How honest the heading-invariant WMINet's predicted variance is: per 0.2 s step, the NEES of the
wheel-frame displacement (2 degrees of freedom: ideal mean 2) and the fraction of steps inside the
95 % ellipse (ideal 0.95), for the variance as predicted and as the graph uses it (x its inflation).

    python evaluation/nn_calibration.py --models data/checkpoints/paper --data DIR|wid:PATH@08 [--data ...]
    python evaluation/nn_calibration.py --wid-loo /tmp/wid_nested        # each trial with its leave-one-out net

Test recordings of each ``--data`` (all when none is labelled), the checkpoint's trained wheels,
non-overlapping windows (as the methods use them). ``--wid-loo`` reads the checkpoints
``evaluation/wid_loo.py`` cached (``wminet_hi_without_<trial>.pt``) and scores each on its own
held-out trial.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from wmigraph.baselines.networks import clamp_variance_m2
from wmigraph.datasets import load_recordings
from wmigraph.graph.builder import GraphConfig
from wmigraph.training import load_model
from wmigraph.windows import make_windows

CHI2_2DOF_95 = 5.991
ROOT = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "wid-car"


def nees(model, ckpt, recs) -> np.ndarray:
    """Per-step NEES (2 dof) of the predicted wheel-frame displacement over ``recs``."""
    cfg = ckpt["train_config"]
    out = []
    for rec in recs:
        for name in cfg["imus"]:
            if name not in rec.imus:
                continue
            ws = make_windows(rec, name, cfg["window"], cfg["window"], bias_calibration_s=cfg.get("bias_calibration_s"))
            with torch.inference_mode():
                mean, log_var = model(torch.from_numpy(ws.acc_mps2), torch.from_numpy(ws.gyr_radps))
            var, _ = clamp_variance_m2(np.exp(log_var.numpy().astype(np.float64)))
            err = ws.disp_w_m.astype(np.float64) - mean.numpy()
            out.append((err**2 / var).sum(axis=-1).ravel())
    return np.concatenate(out)


def line(label: str, e: np.ndarray, inflate: float) -> str:
    return (f"| {label} | {len(e)} | {e.mean():.1f} | {np.mean(e < CHI2_2DOF_95):.2f} | "
            f"{(e / inflate).mean():.3f} | {np.mean(e / inflate < CHI2_2DOF_95):.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", type=Path)
    ap.add_argument("--data", action="append", default=[])
    ap.add_argument("--wid-loo", type=Path)
    args = ap.parse_args()
    inflate = GraphConfig().nn_var_inflate
    print(f"| data | steps | mean NEES (ideal 2) | inside 95 % | mean NEES x{inflate:g} | inside 95 % x{inflate:g} |")
    print("|---|---|---|---|---|---|")
    if args.models:
        model, ckpt = load_model(args.models / "wminet_hi.pt", expected_type="wminet_hi")
        for spec in args.data:
            recs = load_recordings(spec)
            tests = [r for r in recs if r.split == "test"] or recs
            print(line(spec, nees(model, ckpt, tests), inflate))
    if args.wid_loo:
        for ckpt_path in sorted(args.wid_loo.glob("wminet_hi_without_??.pt")):
            trial = ckpt_path.stem.rsplit("_", 1)[1]
            model, ckpt = load_model(ckpt_path, expected_type="wminet_hi")
            recs = load_recordings(f"wid:{ROOT}@{trial}")
            print(line(f"WID {trial} (held out)", nees(model, ckpt, [r for r in recs if r.split == "test"]), inflate))
            print(line(f"WID {trial}: its training + validation trials", nees(model, ckpt, [r for r in recs if r.split != "test"]), inflate))


if __name__ == "__main__":
    main()
