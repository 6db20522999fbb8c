"""What the GNSS graphs calibrate, against the simulator's truth (an experiment that reads the truth,
which no method may).

Runs ``graph_gnss_isam2`` (online: the estimate every minute as it stood then) and ``graph_gnss``
(smoothed, at the end) under the outage protocol on simulated recordings and prints, per recording,
the radius scale (truth: the four wheels' mean effective radius / nominal as the graph sees it,
through the wheel gyros' spin factor, ``wmigraph.sim.truth.radius_scale``; the tyres' alone beside
it) and the chassis gyro's z bias (truth: its turn-on bias; the simulator adds a 10 deg/h
Gauss-Markov wander on top) with their estimates and standard deviations, and the largest online
error after the first two minutes.

    python evaluation/gnss_calibration.py --data /tmp/outages_rtk --outages 60:180 --jobs 2 [--split train --set rho_rw=1e-5]

``--set FIELD=VALUE`` (repeatable) runs both graphs with that ``GraphConfig`` field, as a vehicle
preset's ``gnss_graph_config`` would set it (over the preset's own): for choosing a setting on
training runs (``--split train``).
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def _one(args):
    path, outages, extra = args
    import dataclasses

    from wmigraph.datasets import load_recording
    from wmigraph.graph.methods import graph_gnss, graph_gnss_isam2
    from wmigraph.outages import OutageSchedule, withhold
    from wmigraph.protocol import Protocol
    from wmigraph.sim.truth import radius_scale

    rec = load_recording(path)
    if extra:  # as the vehicle preset's gnss_graph_config would (it is read last by the GNSS graphs)
        settings = {**rec.meta.get("gnss_graph_config", {}), **extra}
        rec = dataclasses.replace(rec, meta={**rec.meta, "gnss_graph_config": settings})
        if "gnss_correlation_s" in extra and rec.gnss is not None:  # the receiver's stated one is read after it
            rec = dataclasses.replace(
                rec, gnss=dataclasses.replace(rec.gnss, error_correlation_s=extra["gnss_correlation_s"])
            )
    gt = rec.ground_truth
    iv = OutageSchedule.parse(outages).intervals(gt.t_s[0], gt.t_s[-1])
    given, proto = withhold(rec, iv), Protocol.from_recording(rec)
    truth = rec.meta["simulation"]["truth"]
    true = {
        "radius_scale": radius_scale(rec),
        "chassis_gyro_z_bias": float(np.rad2deg(truth["imus"]["chassis"]["gyro_turn_on_bias_radps"][2])),
    }
    out = {"name": rec.name, "true": true, "tyres": radius_scale(rec, through_gyro=False)}
    for label, method in (("online", graph_gnss_isam2), ("smoothed", graph_gnss)):
        rows = method(given, proto, {}).calibration
        out[label] = [r for r in rows if r["quantity"] in true]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, action="append", help="folder of simulated recordings; repeatable")
    ap.add_argument("--outages", default="60:180")
    ap.add_argument("--split", default="test")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="a GraphConfig field; repeatable")
    args = ap.parse_args()
    from wmigraph.errors import WmigraphError
    from wmigraph.graph.builder import GraphConfig

    try:
        extra = {k: v for item in args.set for k, v in GraphConfig.override(item).items()}
    except WmigraphError as exc:
        raise SystemExit(f"gnss_calibration: --set {exc}") from None
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    from wmigraph.recording_io import split_recordings

    paths = split_recordings(args.data, args.split)
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(_one, [(p, args.outages, extra) for p in paths]))
    print(f"{', '.join(args.data)} ({args.split}), outages {args.outages}; {extra or ''}")
    print(
        "| recording | quantity | truth (tyres alone) | smoothed (end) +- std | online at the end +- std | online, largest error after 120 s |"
    )
    print("|---|---|---|---|---|---|")
    for res in results:
        for q, true in res["true"].items():
            sm = [r for r in res["smoothed"] if r["quantity"] == q][-1]
            on = [r for r in res["online"] if r["quantity"] == q]
            late = [abs(r["value"] - true) for r in on if r["t_s"] >= 120.0]
            tyres = f" ({res['tyres']:.5f})" if q == "radius_scale" else ""
            print(
                f"| {res['name']} | {q} | {true:.5f}{tyres} | {sm['value']:.5f} +- {sm['std']:.5f} | "
                f"{on[-1]['value']:.5f} +- {on[-1]['std']:.5f} | {max(late) if late else float('nan'):.5f} |"
            )
    for q, bound in (("radius_scale", 0.001), ("chassis_gyro_z_bias", 0.01)):
        late = [
            max(abs(r["value"] - res["true"][q]) for r in res["online"] if r["quantity"] == q and r["t_s"] >= 120.0)
            for res in results
        ]
        print(
            f"{q} online after 120 s, largest error: mean {np.mean(late):.5f}, worst {max(late):.5f}, "
            f"within {bound:g} on {sum(x <= bound for x in late)} of {len(late)}"
        )
    print()
    print("Online convergence (estimate - truth, every minute):")
    for res in results:
        for q, true in res["true"].items():
            on = [r for r in res["online"] if r["quantity"] == q]
            print(f"{res['name']} {q}: " + " ".join(f"{r['t_s']:.0f}s {r['value'] - true:+.4f}" for r in on))


if __name__ == "__main__":
    main()
