"""How to take gyro biases from rests: the chassis-gyro heading error of each way, on many simulated
runs (the two paper test runs are too few: a 0.002 deg/s difference in the bias moves their PRMSE by
a centimetre).

    python evaluation/bias_models.py [--runs 16] [--seed 99] [--preset paper]

Simulates ``--runs`` runs like the preset's test group (seeded; never training data), and prints,
for each way of taking the bias, the RMS heading error [deg] of the bias-corrected chassis gyro
over each run (mean, median, worst) and wheel odometry's PRMSE [m]:

- ``first 5 s``: the mean over the recording's first five seconds (what every method did before);
- ``mean of all rests``: one constant, the mean of every rest's 4 s bins;
- ``linear between rests``: the bins joined by straight lines;
- ``smoother (used)``: :func:`wmigraph.rest.gyro_bias_radps` (random-walk RTS smoother, warm-up
  curve where the BIC prefers one).
"""

from __future__ import annotations

import argparse

import numpy as np

import wmigraph.baselines.odometry as odometry
import wmigraph.heading as heading
from wmigraph.metrics import prmse_m
from wmigraph.protocol import Protocol
from wmigraph.rest import bias_nodes, gyro_bias_radps, rests_of
from wmigraph.sim.simulator import SimConfig, simulate_run


def first_5s(rec, imu):
    return np.broadcast_to(imu.gyr_radps[imu.t_s < imu.t_s[0] + 5.0].mean(axis=0), (len(imu), 3))


def mean_of_rests(rec, imu):
    _, b, _ = bias_nodes(imu, rests_of(rec))
    return np.broadcast_to(b.mean(axis=0), (len(imu), 3))


def linear(rec, imu):
    t, b, _ = bias_nodes(imu, rests_of(rec))
    return np.column_stack([np.interp(imu.t_s, t, b[:, i]) for i in range(3)])


WAYS = {
    "first 5 s": first_5s,
    "mean of all rests": mean_of_rests,
    "linear between rests": linear,
    "smoother (used)": gyro_bias_radps,
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--seed", type=int, default=99)
    ap.add_argument("--preset", default="paper")
    args = ap.parse_args()
    cfg = SimConfig.load(args.preset, seed=args.seed)
    test = [g for g in cfg.groups if g.get("split") == "test"][0]
    cfg.groups = [dict(test, count=args.runs)]
    yaw = {k: [] for k in WAYS}
    pos = {k: [] for k in WAYS}
    for spec, ss in cfg.runs():
        rec = simulate_run(cfg, spec, ss).recording
        proto = Protocol.from_recording(rec)
        for name, way in WAYS.items():
            rec.derived.clear()
            # the two places odometry takes its biases from: the wheels' and the chassis heading's
            odometry.gyro_bias_radps = heading.gyro_bias_radps = way
            err = heading.chassis_yaw_at(rec, proto.t_s, proto.yaw0_rad) - rec.ground_truth.exact_yaw_rad
            yaw[name].append(np.rad2deg(np.sqrt(np.mean(err**2))))
            pos[name].append(prmse_m(rec.ground_truth.score_xy_n_m, odometry.wheel_odometry(rec, proto).xy_n_m))
    odometry.gyro_bias_radps = heading.gyro_bias_radps = gyro_bias_radps
    print(f"{args.runs} runs like {args.preset}'s test group, seed {args.seed}")
    print("| bias from | heading RMS mean [deg] | median | worst | wheel odometry PRMSE mean [m] |")
    print("|---|---|---|---|---|")
    for name in WAYS:
        y = np.array(yaw[name])
        print(f"| {name} | {y.mean():.3f} | {np.median(y):.3f} | {y.max():.3f} | {np.mean(pos[name]):.4f} |")


if __name__ == "__main__":
    main()
