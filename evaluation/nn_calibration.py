"""How honest the heading-invariant WMINet's variance is: per 0.2 s step, the NEES of the wheel-frame
displacement (2 degrees of freedom: ideal mean 2) and the fraction of steps inside the 95 % ellipse
(ideal 0.95), for the variance as the net predicts it and as calibrated (the checkpoint's
calibration, fitted on its validation recordings; :mod:`wmigraph.calibration`). The residuals are
against the reference, which has noise of its own: the NEES counts it (each step's
``ref_var_m2``, measured from the reference track), and the last column gives the calibrated NEES
as if the reference were exact, with the reference's step noise (RMS per axis) beside it.

    python evaluation/nn_calibration.py --models data/checkpoints/paper --data DIR|wid:PATH@08 [--data ...]
    python evaluation/nn_calibration.py --wid-loo /tmp/wid_nested        # each trial with its leave-one-out net
    python evaluation/nn_calibration.py --wid-loo /tmp/wid_nested --worst 10   # and where each NEES comes from
                                                                              # (the worst steps; each wheel's lateral
                                                                              # error against its lever swing)

Test recordings of each ``--data`` (all when none is labelled), the checkpoint's trained wheels,
non-overlapping windows (as the methods use them). ``--wid-loo`` reads the checkpoints
``evaluation/wid_loo.py`` cached (``wminet_hi_without_<trial>.pt``), calibrates each on its own
validation trial (one of its three training trials) where it has no calibration yet or one fitted
without the reference's noise, and scores it on its held-out trial.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from wmigraph.calibration import consistency
from wmigraph.datasets import load_recordings
from wmigraph.predictions import calibration_of, window_predictions
from wmigraph.training import calibrate_checkpoint, load_model

ROOT = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "wid-car"


def residuals(model, ckpt, recs):
    """(residual, raw variance, predicted step, the reference's noise variance, target, the target's
    lever swing), each (N, 2), over ``recs``' trained wheels, and each step's (wheel, time from the
    recording's start [s])."""
    parts, where = [], []
    for rec in recs:
        t = rec.ground_truth.t_s
        for name in ckpt["train_config"]["imus"]:
            if name in rec.imus:
                ws, mean, var, _ = window_predictions(model, ckpt, rec, name)
                ref = ws.ref_var_m2.astype(np.float64)[..., None] * np.ones(2)
                target = ws.disp_w_m.astype(np.float64)
                parts.append((target - mean, var, mean, ref, target, ws.swing_w_m.astype(np.float64)))
                where += [(name, t[e] - t[0]) for e in (ws.epoch[:, None] + np.arange(mean.shape[1])).ravel()]
    return (*(np.concatenate([p[k] for p in parts]).reshape(-1, 2) for k in range(6)), where)


def line(label: str, model, ckpt, recs, worst: int = 0) -> str:
    r, v, d, ref, target, swing, where = residuals(model, ckpt, recs)
    raw = consistency(r, v, ref)
    cal = calibration_of(ckpt)
    nan = {"mean_nees": float("nan"), "inside_95": float("nan")}
    after = consistency(r, cal.apply(v, d), ref) if cal else nan
    exact = consistency(r, cal.apply(v, d)) if cal else nan
    out = (
        f"| {label} | {raw['steps']} | {raw['mean_nees']:.3g} | {raw['inside_95']:.2f} | "
        f"{after['mean_nees']:.3g} | {after['inside_95']:.2f} | {exact['mean_nees']:.3g} ({np.sqrt(ref.mean()):.3f} m) |"
    )
    if worst and cal:
        # Where the calibrated NEES comes from: per axis, the share of the top 1 % of steps, and
        # the steps with the largest NEES (wheel, time, target and residual (forward, lateral), sigma).
        sd = np.sqrt(cal.apply(v, d) + ref)
        per_step = (r / sd) ** 2
        total = per_step.sum(axis=1)
        top = np.sort(total)[::-1]
        out += (
            f"\n  {label}: mean NEES forward / lateral {per_step[:, 0].mean():.2f} / {per_step[:, 1].mean():.2f}, "
            f"median {np.median(total):.2f}, "
            f"the top 1 % of steps hold {top[: max(1, len(top) // 100)].sum() / top.sum():.0%} of it"
        )
        # What of each wheel's lateral error is its lever arm's swing in turns (the part a net
        # serving front and rear wheels cannot tell; ~0 for one trained without it).
        wheels = np.array([w for w, _ in where])
        for wheel in dict.fromkeys(wheels):
            e, sw = r[wheels == wheel, 1], swing[wheels == wheel, 1]
            k = float(e @ sw / max(sw @ sw, 1e-12))
            out += (
                f"\n  {label} {wheel}: lateral error RMS {1000 * np.sqrt(np.mean(e**2)):.1f} mm, the lever swing's "
                f"{1000 * np.sqrt(np.mean(sw**2)):.1f} mm, error = {k:+.2f} x swing + "
                f"{1000 * np.sqrt(np.mean((e - k * sw) ** 2)):.1f} mm RMS"
            )
        for i in np.argsort(total)[::-1][:worst]:
            out += (
                f"\n    {where[i][0]} t {where[i][1]:6.1f} s: target {np.round(target[i], 3)}, "
                f"residual {np.round(r[i], 3)}, sigma {np.round(sd[i], 3)}, NEES {total[i]:.0f}"
            )
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", type=Path)
    ap.add_argument("--data", action="append", default=[])
    ap.add_argument("--wid-loo", type=Path)
    ap.add_argument("--worst", type=int, default=0, help="also print the N steps of largest NEES of each scored set")
    args = ap.parse_args()
    print(
        "| data | steps | mean NEES, predicted (ideal 2) | inside 95 % | mean NEES, calibrated | inside 95 % "
        "| calibrated, the reference taken as exact (its step noise, RMS) |"
    )
    print("|---|---|---|---|---|---|---|")
    if args.models:
        model, ckpt = load_model(args.models / "wminet_hi.pt", expected_type="wminet_hi")
        val = calibration_of(ckpt).report.get("validation") if calibration_of(ckpt) else None
        if val:
            print(
                f"| its validation recordings ({len(val['recordings'])}, overlapping windows) | {val['raw']['steps']} | "
                f"{val['raw']['mean_nees']:.3g} | {val['raw']['inside_95']:.2f} | {val['calibrated']['mean_nees']:.3g} | "
                f"{val['calibrated']['inside_95']:.2f} | |"
            )
        for spec in args.data:
            recs = load_recordings(spec)
            print(line(spec, model, ckpt, [r for r in recs if r.split == "test"] or recs, args.worst))
    if args.wid_loo:
        for ckpt_path in sorted(args.wid_loo.glob("wminet_hi_without_??.pt")):
            trial = ckpt_path.stem.rsplit("_", 1)[1]
            spec = f"wid:{ROOT}@{trial}"
            model, ckpt = load_model(ckpt_path, expected_type="wminet_hi")
            cal = calibration_of(ckpt)
            if cal is None or not cal.counts_reference_noise:  # none yet, or an older fit: fitted again
                calibrate_checkpoint(ckpt_path, spec)
                model, ckpt = load_model(ckpt_path, expected_type="wminet_hi")
            recs = load_recordings(spec)
            val = calibration_of(ckpt).report["validation"]
            print(
                f"| WID {trial}: its validation trial {', '.join(val['recordings'])} | {val['raw']['steps']} | "
                f"{val['raw']['mean_nees']:.3g} | {val['raw']['inside_95']:.2f} | {val['calibrated']['mean_nees']:.3g} | "
                f"{val['calibrated']['inside_95']:.2f} | |"
            )
            print(line(f"WID {trial} (held out)", model, ckpt, [r for r in recs if r.split == "test"], args.worst))


if __name__ == "__main__":
    main()
