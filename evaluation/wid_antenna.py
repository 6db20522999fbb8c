"""Where the WID car's GNSS antenna sits along the car, fitted on training trials.

    python evaluation/wid_antenna.py [--trials 02,04,06,08]

The WID README does not say where the antenna is; the ground truth is its track, so every lever arm
is measured from it, and with the car's kinematics (``GraphConfig.ackermann``: the body turns about
the rear axle) its distance ahead of the rear axle decides how its track bends in a turn. Per trial
``wmigraph.heading.ahead_of_turn_point_m`` regresses the track's direction minus the chassis gyro
heading on yaw rate / speed; each leave-one-out fold pools the other trials (inverse variance) and
gives the antenna's x from the car's centre (-wheelbase / 2 + k): what that fold's test trial is
loaded with (``wid.load_trial(..., antenna_x_m=...)``). The last line pools all the shared trials:
the vehicle preset's ``rtk_lever_arm_m`` (for trials nobody fitted on).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "wid-car"
#: The car's turns are driven at 3-7 m/s; the 5 Hz track's direction is noise at walking pace.
MIN_SPEED_MPS = 3.0


def trial_fits(trials: list[str]) -> dict[str, tuple[float, float]]:
    """{trial: (antenna ahead of the rear axle [m], its variance)}: each trial loaded and fitted once
    (a fold's figure pools these, so no fold loads a trial again)."""
    from wmigraph.datasets.wid import load_trial
    from wmigraph.heading import ahead_of_turn_point_m

    return {t: ahead_of_turn_point_m(load_trial(ROOT / f"trial{t}"), MIN_SPEED_MPS) for t in trials}


def fold_antenna_x_m(fits: dict[str, tuple[float, float]], train: list[str]) -> float:
    """The antenna's x [m] from the car's centre, pooled over the trials ``train`` of ``fits``."""
    from wmigraph.heading import pool_ahead_of_turn_point_m
    from wmigraph.presets import load_preset

    k = pool_ahead_of_turn_point_m([fits[t] for t in train])
    if not np.isfinite(k):
        raise SystemExit(
            f"trials {', '.join(train)}: none moves faster than {MIN_SPEED_MPS} m/s in turns: no antenna fit"
        )
    return -0.5 * float(load_preset("vehicles", "skoda_roomster")["geometry"]["wheelbase_m"]) + k


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", default="02,04,06,08")
    args = ap.parse_args()
    trials = args.trials.split(",")
    fits = trial_fits(trials)
    print("| trial | antenna ahead of the rear axle [m] | std [m] |")
    print("|---|---|---|")
    for t, (k, var) in fits.items():
        print(f"| {t} | {k:.3f} | {np.sqrt(var):.3f} |")
    print("\n| held out | antenna x from the centre, fitted on the others [m] |")
    print("|---|---|")
    for t in trials:
        print(f"| {t} | {fold_antenna_x_m(fits, [o for o in trials if o != t]):.3f} |")
    print(f"\nall shared trials: antenna x from the centre {fold_antenna_x_m(fits, trials):.3f} m")


if __name__ == "__main__":
    main()
