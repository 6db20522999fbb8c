"""WID car under GNSS outages, leave one trial out with nested choice of the GNSS graph's settings.

    python evaluation/wid_gnss_loo.py [--trials 02,04,06,08] [--outages 30:45:30] [--jobs 2] [--set heading_bias_rw=5e-6]

Every trial is loaded with the GNSS antenna's place along the car fitted on the fold's training
trials (``wid_antenna.py``). The trials' files give no accuracy for their fixes (the graph estimates each fix's from the track,
``wmigraph.gnss_noise``), and two of the four (04, 06) have noisy GNSS: how far to trust the fixes
(the inflation of that estimate) is a setting, and it is
chosen here on the training trials only. Every trial runs once per candidate (the receiver's sigma
inflation / the Gauss-Markov correlation time of its error [s], 0: independent fixes); for each
held-out trial T the candidate with the lowest mean maximum error per outage on the other trials is
chosen, separately for ``graph_gnss`` (smoothed) and ``graph_gnss_isam2`` (online), and T is scored
with it. The GNSS graph has no network, so no fold retrains anything. Prints the per-trial table
(mean over each trial's outages of the maximum horizontal error [m]), the mean over all outages [m]
and [% of the outage's distance], and each fold's choice. Trials run in parallel processes (each
single-threaded); the numbers do not depend on ``--jobs``.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
ROOT = REPO / ".." / "shared" / "data" / "wid-car"
CANDIDATES = "1/60,1/120,3/120,10/120,30/120,1/0,3/0,10/0,30/0"


def _sibling(name: str):
    """A sibling script as a module: gnss_settings.py (its ``outage_maxima``: one recording's
    maximum error per outage), wid_antenna.py (the antenna's fit per trial, and its pooling)."""
    spec = importlib.util.spec_from_file_location(name, REPO / "evaluation" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _one(args):
    trial, outages, cand, train, antenna_x_m, extra = args
    from wmigraph.datasets.wid import load_trial

    # The antenna's place along the car from the fold's training trials ``train``.
    rec = load_trial(ROOT / f"trial{trial}", test=True, antenna_x_m=antenna_x_m)
    maxima = _sibling("gnss_settings").outage_maxima
    if cand is None:
        out = {name: maxima(rec, outages, name) for name in ("gnss_odometry", "gnss_odometry_closed")}
    else:
        config = {"gnss_sigma_inflate": cand[0], "gnss_correlation_s": cand[1], **extra}
        out = {name: maxima(rec, outages, name, **config) for name in ("graph_gnss", "graph_gnss_isam2")}
    return trial, cand, tuple(train), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", default="02,04,06,08")
    ap.add_argument("--outages", default="30:45:30")
    ap.add_argument("--candidates", default=CANDIDATES, help="INFLATE/TAU, comma-separated")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="a GraphConfig field for every candidate (as gnss_settings.py --set); repeatable",
    )
    args = ap.parse_args()
    from wmigraph.errors import WmigraphError
    from wmigraph.graph.builder import GraphConfig

    try:
        extra = {k: v for item in args.set for k, v in GraphConfig.override(item).items()}
    except WmigraphError as exc:
        raise SystemExit(f"wid_gnss_loo: --set {exc}") from None
    trials = args.trials.split(",")
    cands = [tuple(float(v) for v in c.split("/")) for c in args.candidates.split(",")]
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    # A trial held out is loaded with the antenna of the other three; inside the fold of a held-out
    # trial T, a training trial V with that of the two left (T's track never informs T's choice).
    def others(t, *out):
        return tuple(o for o in trials if o != t and o not in out)

    antenna = _sibling("wid_antenna")
    fits = antenna.trial_fits(trials)  # each trial fitted once; a fold pools its training trials'

    def unit(trial, cand, train):
        return trial, args.outages, cand, train, antenna.fold_antenna_x_m(fits, list(train)), extra

    units = [unit(t, c, others(t)) for t in trials for c in [None, *cands]]
    units += [unit(v, c, others(v, t)) for t in trials for v in others(t) for c in cands]
    res: dict = {}
    with ProcessPoolExecutor(args.jobs) as ex:
        for trial, cand, train, out in ex.map(_one, units):
            for name, errs in out.items():
                res[(trial, cand, train, name)] = errs

    def score(trial_set, cand, name, held_out=None):
        """Mean error over ``trial_set``; each trial as loaded held out (``held_out`` None) or inside
        ``held_out``'s fold."""
        errs = [
            e
            for t in trial_set
            for e in res[(t, cand, others(t) if held_out is None else others(t, held_out), name)][0]
        ]
        return float(np.mean(errs)) if errs else np.inf

    print("| candidate (inflation / Gauss-Markov s) | method | " + " | ".join(trials) + " |")
    print("|---|---|" + "---|" * len(trials))
    for c in cands:
        for name in ("graph_gnss", "graph_gnss_isam2"):
            cells = " | ".join(f"{score([t], c, name):.2f}" for t in trials)
            print(f"| {c[0]:g} / {c[1]:g} | {name} | {cells} |")
    table = {
        name: {t: res[(t, None, others(t), name)] for t in trials} for name in ("gnss_odometry", "gnss_odometry_closed")
    }
    for name in ("graph_gnss", "graph_gnss_isam2"):
        table[name] = {}
        for t in trials:
            train = others(t)
            best = min(cands, key=lambda c: score(train, c, name, held_out=t))
            table[name][t] = res[(t, best, others(t), name)]
            print(
                f"{name}, held out {t}: chosen {best[0]:g} / {best[1]:g} "
                f"(training mean {score(train, best, name, held_out=t):.2f} m)"
            )
    print()
    print("| method | " + " | ".join(trials) + " | mean [m] | mean [% of distance] |")
    print("|---|" + "---|" * (len(trials) + 2))
    for name, per in table.items():
        cells = " | ".join(f"{np.mean(per[t][0]):.2f}" if per[t][0] else "-" for t in trials)
        m = np.mean([e for t in trials for e in per[t][0]])
        p = np.mean([e for t in trials for e in per[t][1]])
        label = name if name.startswith("gnss") else f"{name} (nested choice)"
        print(f"| {label} | {cells} | {m:.2f} | {p:.2f} |")
    print("\nthe same, mean over each trial's outages [% of distance]:")
    print("| method | " + " | ".join(trials) + " |")
    print("|---|" + "---|" * len(trials))
    for name, per in table.items():
        print(f"| {name} | " + " | ".join(f"{np.mean(per[t][1]):.2f}" if per[t][1] else "-" for t in trials) + " |")


if __name__ == "__main__":
    main()
