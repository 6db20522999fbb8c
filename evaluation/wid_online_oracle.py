"""Is the online GNSS graph on the WID car at the limit of what the data before each outage says?

    python evaluation/wid_online_oracle.py [--trials 02,04,06,08] [--outages 30:45:30]

Per trial (loaded with the antenna fitted on the other three, as ``wid_gnss_loo.py`` does; the
shipped x1 / 60 s setting) and per outage, the maximum horizontal error inside the outage [m, %
of its distance] of:

- ``online``: graph_gnss_isam2's running estimate, as the outage protocol scores it;
- ``forward optimum``: the batch smoother (LM to convergence) on the recording cut at the outage's
  end, handed the fixes before the outage only: everything an online estimator can know by then
  under the same model (online configuration: each fix's unknown sigma from the fixes before it);
  the same with the smoothed configuration beside it;
- ``iSAM2 final``: iSAM2's own smoothed answer on that cut recording (does it reach the optimum);
- ``smoothed``: graph_gnss on the whole recording (fixes after the outage too).

If ``online`` is at the forward optimum, no solver change can lower it: only a model that gets more
out of the fixes before the outage (or different data) can. About 3 minutes for the four trials.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import wid_antenna  # noqa: E402  (the antenna's fit per trial and its pooling per fold)

REPO = Path(__file__).resolve().parents[1]
ROOT = REPO / ".." / "shared" / "data" / "wid-car"
SETTING = {"gnss_sigma_inflate": 1.0, "gnss_correlation_s": 60.0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", default="02,04,06,08")
    ap.add_argument("--outages", default="30:45:30")
    args = ap.parse_args()
    from wmigraph.datasets.wid import load_trial
    from wmigraph.graph import methods
    from wmigraph.graph.smoother import BatchSmoother, run_incremental
    from wmigraph.outages import OutageSchedule, outage_errors, withhold
    from wmigraph.protocol import Protocol
    from wmigraph.recording import slice_recording

    trials = args.trials.split(",")
    fits = wid_antenna.trial_fits(trials)

    def scored(rec, xy, iv):
        rows = outage_errors(rec.ground_truth.t_s, rec.ground_truth.score_xy_n_m, xy, iv)
        return [f"{r['max_err_m']:.2f} m {r['max_err_pct']:.2f} %" for r in rows]

    for trial in trials:
        x = wid_antenna.fold_antenna_x_m(fits, [t for t in trials if t != trial])
        rec = load_trial(ROOT / f"trial{trial}", test=True, antenna_x_m=x)
        gt = rec.ground_truth
        iv = OutageSchedule.parse(args.outages).intervals(gt.t_s[0], gt.t_s[-1])
        given, proto = withhold(rec, iv), Protocol.from_recording(rec)
        online = run_incremental(given, proto, {}, methods._gnss_online_config(given, **SETTING)).running_result()
        smoothed = BatchSmoother(given, proto, {}, methods._gnss_config(given, **SETTING), covariance=False).solve()
        print(f"trial {trial}: online {scored(rec, online.xy_n_m, iv)}, smoothed {scored(rec, smoothed.xy_n_m, iv)}")
        for a, b in iv:
            i1 = min(int(np.searchsorted(gt.t_s, b)), len(gt.t_s) - 1)
            cut = slice_recording(given, 0, i1, name=f"{rec.name}_to_{b - gt.t_s[0]:.0f}s")
            cp, one = Protocol.from_recording(cut), np.array([[a, b]])
            fwd = BatchSmoother(cut, cp, {}, methods._gnss_online_config(cut, **SETTING), covariance=False).solve()
            fwd_s = BatchSmoother(cut, cp, {}, methods._gnss_config(cut, **SETTING), covariance=False).solve()
            final = run_incremental(cut, cp, {}, methods._gnss_online_config(cut, **SETTING)).final()
            print(
                f"  outage {a - gt.t_s[0]:.0f}-{b - gt.t_s[0]:.0f} s: forward optimum {scored(cut, fwd.xy_n_m, one)} "
                f"(smoothed configuration {scored(cut, fwd_s.xy_n_m, one)}), iSAM2 final {scored(cut, final.xy_n_m, one)}"
            )


if __name__ == "__main__":
    main()
