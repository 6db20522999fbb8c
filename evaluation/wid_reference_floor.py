"""How far the WID car's reference itself is from any physical track, inside the outage windows.

    python evaluation/wid_reference_floor.py [--trials 02,04,06,08] [--outages 30:45:30]

On the WID car the reference is GNSS.csv, the same fixes the outage protocol withholds: a method is
scored against fixes it never saw, noise included. Per outage window this prints

- ``all fixes``: the maximum horizontal error of ``graph_gnss`` handed *every* fix (none withheld),
  scored exactly as the protocol scores (against the reference, inside the window): what is left
  when nothing is bridged, the reference's excursions from a track that saw every fix and the
  car's own sensors;
- the same as % of the window's distance (the criterion's unit), and both for the online graph
  (``graph_gnss_isam2``'s running estimate) handed every fix;
- how many fixes in the window imply an acceleration above 1 g (second difference of the fix
  positions over their spacing; a car manages under 1 g), and the largest;
- the largest white noise the track shows there (``wmigraph.gnss_noise``), per axis.

Nothing is chosen here; the graph runs with its shipped settings.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "wid-car"
G_MPS2 = 9.81


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", default="02,04,06,08")
    ap.add_argument("--outages", default="30:45:30")
    args = ap.parse_args()
    from wmigraph.datasets.wid import load_trial
    from wmigraph.gnss_noise import white_sigma_m
    from wmigraph.graph import methods
    from wmigraph.graph.smoother import BatchSmoother, run_incremental
    from wmigraph.outages import OutageSchedule, outage_errors
    from wmigraph.protocol import Protocol

    print(
        "| trial | outage [s] | distance [m] | all fixes: max error [m] | [% of distance] | online, all fixes: [m] | [%] "
        "| fixes above 1 g | largest [m/s^2] | largest white noise [m] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    pct, pct_online = [], []
    for trial in args.trials.split(","):
        rec = load_trial(ROOT / f"trial{trial}", test=True)
        gt, f = rec.ground_truth, rec.gnss
        iv = OutageSchedule.parse(args.outages).intervals(gt.t_s[0], gt.t_s[-1])
        res = BatchSmoother(rec, Protocol.from_recording(rec), {}, methods._gnss_config(rec), covariance=False).solve()
        rows = outage_errors(gt.t_s, gt.score_xy_n_m, res.xy_n_m, iv)
        online = run_incremental(
            rec, Protocol.from_recording(rec), {}, methods._gnss_online_config(rec)
        ).running_result()
        rows_online = outage_errors(gt.t_s, gt.score_xy_n_m, online.xy_n_m, iv)
        t, p = f.t_s, f.pos_n_m[:, :2]
        v = np.diff(p, axis=0) / np.diff(t)[:, None]
        acc = np.linalg.norm(np.diff(v, axis=0), axis=1) / (0.5 * (t[2:] - t[:-2]))
        white, _ = white_sigma_m(t, f.pos_n_m)
        for (a, b), r, o in zip(iv, rows, rows_online):
            sel = (t[1:-1] >= a) & (t[1:-1] <= b)
            inside = (t >= a) & (t <= b)
            print(
                f"| {trial} | {a - gt.t_s[0]:.0f}-{b - gt.t_s[0]:.0f} | {r['distance_m']:.0f} | {r['max_err_m']:.2f} | "
                f"{r['max_err_pct']:.2f} | {o['max_err_m']:.2f} | {o['max_err_pct']:.2f} | "
                f"{int((acc[sel] > G_MPS2).sum())} of {int(sel.sum())} | {acc[sel].max():.0f} | "
                f"{white[inside].max():.2f} |"
            )
            pct.append(r["max_err_pct"])
            pct_online.append(o["max_err_pct"])
    print(
        f"\nmean over the {len(pct)} outages, every fix handed to the graph: {np.mean(pct):.2f} % of distance "
        f"(smoothed), {np.mean(pct_online):.2f} % (online)"
    )


if __name__ == "__main__":
    main()
