"""What the distance scale is worth: graph_batch with each run's true rolled-distance scale given.

An experiment on simulated recordings, not a method: it reads the simulator's truth, which no
method may. For each test recording it sets the graph's radius-scale prior to the run's true path
length over the wheels' nominal rolled distance (over-spin 0, both held tight) and prints PRMSE
against the truth beside graph_batch and wheel odometry as evaluated. It also prints what the
chassis accelerometer alone says of the scale (its lateral specific force against the wheels'
nominal speed x the gyro's yaw rate, 1 s averages, least squares with an offset; +- one sigma from
the residual), to show how far the only other handle on the scale is from the 0.1 % needed, and
what its forward specific force says (the velocity change it integrates over 3 s against the
wheels' nominal speed change: the tyre radius as a car's accelerometer sees it).

``--truth radius``: the prior is instead the tyres' true mean radius scale as the graph sees it
(:func:`wmigraph.sim.truth.radius_scale`, held tight, over-spin left to the graph), for graph_batch
and graph_no_nn: what the distance error left to the graph would be if only the radius were known.

    python evaluation/oracle_distance_scale.py [--data FOLDER] [--models data/checkpoints/paper] [--truth radius]

FOLDER defaults to the cached paper preset (simulated on first use).
"""

from __future__ import annotations

import argparse

import numpy as np

from wmigraph.baselines.odometry import rolled_distance_m, wheel_odometry
from wmigraph.cache import cached_simulation
from wmigraph.datasets import load_recordings
from wmigraph.graph.builder import GraphConfig
from wmigraph.graph.methods import batch
from wmigraph.heading import chassis_imu
from wmigraph.inertial import R_b_s, cumulative_trapezoid
from wmigraph.metrics import path_length_m, prmse_m
from wmigraph.pipeline import load_models
from wmigraph.protocol import Protocol
from wmigraph.rest import gyro_bias_radps, rest_specific_force_mps2
from wmigraph.sim.truth import radius_scale


def true_distance_scale(rec, proto) -> float:
    """True path length of the reference point / the wheels' mean nominal rolled distance."""
    true_m = path_length_m(rec.ground_truth.exact_xy_n_m)
    rolled_m = float(rolled_distance_m(rec, proto.t_s)[-1])
    return true_m / rolled_m


def accelerometer_distance_scale(rec) -> tuple[float, float]:
    """Distance scale (and its 1-sigma) from centripetal acceleration: body-y specific force (its
    standstill mean removed) = scale x nominal wheel speed x body-z yaw rate + offset, on 1 s averages."""
    imu = chassis_imu(rec)
    Rbs = R_b_s(imu)
    f_y = ((imu.acc_mps2 - rest_specific_force_mps2(rec, imu, imu.t_s[0])) @ Rbs.T)[:, 1]
    yaw_rate = ((imu.gyr_radps - gyro_bias_radps(rec, imu)) @ Rbs.T)[:, 2]
    rolled = rolled_distance_m(rec, imu.t_s)
    n = int(imu.rate_hz) | 1
    box = np.ones(n) / n
    x = np.convolve(np.gradient(rolled, imu.t_s) * yaw_rate, box, "same")
    y = np.convolve(f_y, box, "same")
    A = np.column_stack([x, np.ones_like(x)])
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    resid_rms = np.sqrt(np.mean((y - A @ coef) ** 2))
    return float(coef[0]), float(
        resid_rms / np.sqrt(np.sum((x - x.mean()) ** 2) / n)
    )  # n samples per independent second


def longitudinal_distance_scale(rec, window_s: float = 3.0) -> tuple[float, float]:
    """Distance scale (and its 1-sigma) from the forward specific force: its integral over each
    ``window_s`` (half-overlapping) = scale x the wheels' nominal speed change + offset x window."""
    imu = chassis_imu(rec)
    Rbs = R_b_s(imu)
    f_x = ((imu.acc_mps2 - rest_specific_force_mps2(rec, imu, imu.t_s[0])) @ Rbs.T)[:, 0]
    speed = np.gradient(rolled_distance_m(rec, imu.t_s), imu.t_s)
    dv = cumulative_trapezoid(imu.t_s, f_x)
    n = int(round(window_s * imu.rate_hz))
    i = np.arange(0, len(imu) - n, n // 2)
    A = np.column_stack([speed[i + n] - speed[i], np.full(len(i), window_s)])
    y = dv[i + n] - dv[i]
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    x = A[:, 0]
    resid_rms = np.sqrt(np.mean((y - A @ coef) ** 2))
    return float(coef[0]), float(resid_rms / np.sqrt(np.sum((x - x.mean()) ** 2) / 2))  # 2 windows per span


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=None, help="simulated recordings (default: the cached paper preset)")
    ap.add_argument("--models", default="data/checkpoints/paper")
    ap.add_argument("--truth", choices=("distance", "radius"), default="distance", help="what the oracle is given")
    args = ap.parse_args()
    recs = [r for r in load_recordings(args.data or cached_simulation("paper")) if r.split == "test"]
    if not recs or any(r.ground_truth.exact_xy_n_m is None for r in recs):
        raise SystemExit("needs simulated test recordings (with truth.csv)")
    models = load_models(args.models, {"wminet_hi"})
    rows = []
    radius = args.truth == "radius"
    given = "true radius" if radius else "true scale"
    extra = f" {'graph_no_nn':>11} {'no_nn, ' + given:>18}" if radius else ""
    print(
        f"{'recording':<16} {'scale':>8} {'acc. scale':>16} {'fwd acc. scale':>16} {'odometry':>9} {'graph':>9} {'graph, ' + given:>18}"
        f"{extra}   PRMSE [m]"
    )
    for rec in recs:
        proto = Protocol.from_recording(rec)
        truth = rec.ground_truth.score_xy_n_m
        scale = radius_scale(rec) if radius else true_distance_scale(rec, proto)
        acc_scale, acc_sigma = accelerometer_distance_scale(rec)
        fwd_scale, fwd_sigma = longitudinal_distance_scale(rec)
        if radius:  # the over-spin left to the graph
            oracle = GraphConfig.for_recording(rec, rho_prior=scale, rho_sigma=1e-5)
        else:
            oracle = GraphConfig.for_recording(rec, rho_prior=scale, slip_prior=0.0, rho_sigma=1e-5, slip_sigma=1e-4)
        row = [
            prmse_m(truth, wheel_odometry(rec, proto).xy_n_m),
            prmse_m(truth, batch(rec, proto, models).xy_n_m),
            prmse_m(truth, batch(rec, proto, models, oracle).xy_n_m),
        ]
        if radius:
            row += [
                prmse_m(truth, batch(rec, proto, models, GraphConfig.for_recording(rec).without("nn")).xy_n_m),
                prmse_m(truth, batch(rec, proto, models, oracle.without("nn")).xy_n_m),
            ]
        rows.append(row)
        cells = "".join(f" {v:{w}.4f}" for v, w in zip(row, (9, 9, 18, 11, 18)))
        print(
            f"{rec.name:<16} {scale:8.4f} {acc_scale:8.4f} +-{acc_sigma:.4f} {fwd_scale:8.4f} +-{fwd_sigma:.4f}{cells}"
        )
    mean = np.mean(rows, axis=0)
    cells = "".join(f" {v:{w}.4f}" for v, w in zip(mean, (9, 9, 18, 11, 18)))
    print(
        f"{'mean':<16} {'':>8} {'':>16} {'':>16}{cells}   "
        f"(graph {mean[1] / mean[0]:.2f}x odometry; with the {given} {mean[2] / mean[0]:.2f}x)"
    )


if __name__ == "__main__":
    main()
