"""How often iSAM2 relinearises (``GraphConfig.isam2_relinearize_skip``), chosen on training runs.

A relinearising update re-eliminates every clique from the relinearised variables up to the root:
at 20 minutes it costs about 5x an ordinary update, and with one every 30 updates it is the 99th
percentile of the latency. Fewer relinearisations make the online estimate rest on older
linearisation points. This script measures both sides for each candidate skip:

- on the paper preset's training runs (the shipped checkpoints' own split; nothing here sees a test
  run): the running (online) and final PRMSE of ``graph_isam2``, from which the skip is chosen: the
  largest candidate whose mean running PRMSE is within ``--tolerance`` of the best candidate's;
- on the paper preset's test runs: the same figures, reported for the chosen and the baseline skip
  (``--baseline``, 30: the setting before this choice);
- with ``--long REC``: the update latency (p50, p99, p99.9, max, mean) on a long recording, split
  into relinearising and other updates.

    python evaluation/isam2_relinearize.py --long /tmp/long20      # about 20 minutes on 2 cores

The runs are the paper preset as the demo simulates it (`wmigraph.cache.cached_simulation`: a
first run simulates it, about 4 minutes).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from wmigraph.cache import cached_simulation  # noqa: E402
from wmigraph.datasets import load_recording, load_recordings  # noqa: E402
from wmigraph.graph.builder import GraphConfig, GraphInputs  # noqa: E402
from wmigraph.graph.smoother import IncrementalSmoother  # noqa: E402
from wmigraph.metrics import prmse_m  # noqa: E402
from wmigraph.pipeline import load_models  # noqa: E402
from wmigraph.protocol import Protocol  # noqa: E402


class _Counting:
    """The smoother's ISAM2 with each update's number of relinearised variables recorded."""

    def __init__(self, isam):
        self._isam, self.relinearized = isam, []

    def update(self, *args):
        result = self._isam.update(*args)
        self.relinearized.append(result.getVariablesRelinearized())
        return result

    def __getattr__(self, name):
        return getattr(self._isam, name)


def run(rec, inputs, skip: int):
    """graph_isam2 with ``skip``: (running PRMSE, final PRMSE, latencies [ms], relinearised counts)."""
    inputs.cfg = dataclasses.replace(inputs.cfg, isam2_relinearize_skip=skip)
    sm = IncrementalSmoother(inputs, covariance=False)
    sm.isam = counting = _Counting(sm.isam)
    for k in range(inputs.K):
        sm.push(inputs.epoch(k))
    gt = rec.ground_truth.score_xy_n_m
    running = prmse_m(gt, sm.running_result().xy_n_m)
    final = prmse_m(gt, sm.final().xy_n_m)
    # The epochs' updates only (final() adds its own forced relinearisations).
    return running, final, np.array(sm.latency_s) * 1e3, np.array(counting.relinearized[: inputs.K])


def accuracy(recs, models, skips):
    """{skip: [(running, final) per recording]}."""
    out = {s: [] for s in skips}
    for rec in recs:
        inputs = GraphInputs(rec, Protocol.from_recording(rec), models, GraphConfig.for_recording(rec))
        for s in skips:
            r, f, _, _ = run(rec, inputs, s)
            out[s].append((r, f))
            print(f"  {rec.name}: skip {s:>3}: running {r:.4f} m, final {f:.4f} m", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skips", default="30,60,100,150")
    ap.add_argument("--train", type=int, default=4, help="how many of the paper preset's training runs")
    ap.add_argument("--tolerance", type=float, default=0.01, help="relative running-PRMSE tolerance of the choice")
    ap.add_argument("--long", type=Path, default=None, help="a long recording folder for the latency")
    ap.add_argument("--baseline", type=int, default=30, help="the skip to compare with (30: before this choice)")
    args = ap.parse_args()
    skips = [int(s) for s in args.skips.split(",")]
    models = load_models(REPO / "data" / "checkpoints" / "paper", {"wminet_hi"})
    # The paper preset as the demo simulates it (cached; the shipped checkpoints' own split).
    recs = load_recordings(cached_simulation("paper"))
    print(f"training runs (the first {args.train} of the paper preset's):")
    train = accuracy([r for r in recs if r.split == "train"][: args.train], models, skips)
    mean = {s: np.mean([r for r, _ in v]) for s, v in train.items()}
    best = min(mean.values())
    chosen = max(s for s in skips if mean[s] <= (1 + args.tolerance) * best)
    print("| skip | mean running PRMSE, training [m] | mean final PRMSE, training [m] |")
    print("|---|---|---|")
    for s in skips:
        print(f"| {s} | {mean[s]:.4f} | {np.mean([f for _, f in train[s]]):.4f} |")
    print(f"chosen on the training runs: skip {chosen} (baseline {args.baseline})")
    print("test runs (the paper preset's):")
    test = accuracy([r for r in recs if r.split == "test"], models, sorted({args.baseline, chosen}))
    print("| skip | running PRMSE per test run [m] | final PRMSE per test run [m] |")
    print("|---|---|---|")
    for s, v in test.items():
        print(f"| {s} | {' / '.join(f'{r:.4f}' for r, _ in v)} | {' / '.join(f'{f:.4f}' for _, f in v)} |")
    if args.long is not None:
        rec = load_recording(args.long)
        inputs = GraphInputs(rec, Protocol.from_recording(rec), models, GraphConfig.for_recording(rec))
        print(f"latency on {rec.name} ({inputs.K} epochs):")
        print("| skip | relinearising updates | p50 / p99 / p99.9 / max [ms] | mean [ms] | relinearising p50 [ms] |")
        print("|---|---|---|---|---|")
        for s in sorted({args.baseline, chosen}):
            t0 = time.perf_counter()
            _, _, lat, relin = run(rec, inputs, s)
            p = np.percentile(lat, [50, 99, 99.9])
            r = relin > 0
            print(
                f"| {s} | {100 * r.mean():.1f} % | {p[0]:.1f} / {p[1]:.1f} / {p[2]:.1f} / {lat.max():.1f} | "
                f"{lat.mean():.1f} | {np.median(lat[r]):.1f} |   ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
