"""Throughput of every displacement network on this machine's CPU.

    python evaluation/bench_models.py [--threads 2] [--seconds 3] [--json FILE]

Prints training throughput (windows/s, batch as in training/<model>.yaml, one optimiser step per
batch) and inference throughput at batch 1 and 1024. Target: WMINet >= 20,000 windows/s at batch
1024 on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from wmigraph.training import TrainConfig, batch_loss, build_model

REPO = Path(__file__).resolve().parents[1]


def _batch(cfg: TrainConfig, n: int) -> dict:
    g = torch.Generator().manual_seed(0)
    if cfg.model == "dnet":
        return {"x": torch.randn(n, cfg.window, 6, generator=g), "y": torch.rand(n, generator=g)}
    one = lambda *s: torch.randn(n, *s, generator=g)  # noqa: E731
    if cfg.model == "wminet_wc":
        return {
            "acc1": one(120, 3),
            "gyr1": one(120, 3),
            "y1": one(5, 2),
            "acc2": one(120, 3),
            "gyr2": one(120, 3),
            "y2": one(5, 2),
            "s1": one(2),
            "s2": one(2),
            "d": torch.full((n,), 0.17),
        }
    return {"acc": one(120, 3), "gyr": one(120, 3), "y": one(5, 2)}


def _rate(fn, n_per_call: int, seconds: float) -> float:
    fn()
    count, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        count += n_per_call
    return count / (time.perf_counter() - t0)


def bench(model_type: str, seconds: float) -> dict:
    cfg = TrainConfig.from_yaml(REPO / "training" / f"{model_type}.yaml")
    model = build_model(cfg.model, cfg.net)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    batch = _batch(cfg, cfg.batch_size)
    # A WC batch holds a front and a rear window per row: count both.
    per_row = 2 if cfg.model == "wminet_wc" else 1

    def step():
        loss, _, _ = batch_loss(cfg, model, batch)
        opt.zero_grad()
        loss.backward()
        opt.step()

    row = {
        "model": model_type,
        "train_batch": cfg.batch_size,
        "train_windows_per_s": _rate(step, cfg.batch_size * per_row, seconds),
    }
    model.eval()
    for n in (1, 1024):
        b = _batch(cfg, n)
        with torch.inference_mode():
            if cfg.model == "dnet":
                fn = lambda: model(b["x"])  # noqa: E731
            elif cfg.model == "wminet_wc":
                fn = lambda: model(b["acc1"], b["gyr1"])  # noqa: E731
            else:
                fn = lambda: model(b["acc"], b["gyr"])  # noqa: E731
            row[f"infer_b{n}_windows_per_s"] = _rate(fn, n, seconds)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rows = [bench(m, args.seconds) for m in ("wminet", "wminet_wc", "wminet_hi", "dnet")]
    print(f"torch {torch.__version__}, {args.threads} threads")
    print(f"{'model':<10} {'train win/s':>12} {'(batch)':>8} {'infer b1 win/s':>15} {'infer b1024 win/s':>18}")
    for r in rows:
        print(
            f"{r['model']:<10} {r['train_windows_per_s']:>12.0f} {r['train_batch']:>8d} {r['infer_b1_windows_per_s']:>15.0f} "
            f"{r['infer_b1024_windows_per_s']:>18.0f}"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
