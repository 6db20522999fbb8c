"""What the heading is worth under GNSS outages: graph_gnss with the true heading held (an
experiment that reads the simulator's truth, which no method may).

The yaw correction's reference is set to the truth (true yaw - chassis-gyro yaw) and the
correction itself held at zero (tight priors), so every direction the factors use is the true
heading; the wheel IMU chains are in and the fixes independent at x0.5 (the configuration this
oracle first ran in, beside graph_gnss's training choice). Prints the maximum error per outage
beside gnss_odometry's, and how far the chassis gyro's heading drifts from the truth against the
yaw correction graph_gnss estimates with the wheel IMU chains and without them (its choice).

    python evaluation/gnss_oracle_heading.py --data /tmp/outages/outages_train_01 --outages 60:180
"""

from __future__ import annotations

import argparse

import numpy as np

from wmigraph.baselines.gnss_odometry import gnss_odometry
from wmigraph.datasets import load_recording
from wmigraph.graph.methods import _gnss_config
from wmigraph.graph.smoother import BatchSmoother
from wmigraph.heading import chassis_yaw_at
from wmigraph.outages import OutageSchedule, outage_errors, withhold
from wmigraph.protocol import Protocol


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="one simulated recording folder (with truth.csv and gnss.csv)")
    ap.add_argument("--outages", default="60:180")
    args = ap.parse_args()
    rec = load_recording(args.data)
    gt, proto = rec.ground_truth, Protocol.from_recording(rec)
    iv = OutageSchedule.parse(args.outages).intervals(gt.t_s[0], gt.t_s[-1])
    given = withhold(rec, iv)
    cfg = _gnss_config(
        given,
        imu=True,
        gnss_sigma_inflate=0.5,
        gnss_correlation_s=0.0,
        heading0_sigma_rad=1e-5,
        heading_arw_radps=1e-6,
        heading_bias_sigma_radps=1e-7,
        heading_scale_sigma=1e-6,
    )
    sm = BatchSmoother(given, proto, {}, cfg, covariance=False)
    sm.inputs.dpsi_ref = gt.exact_yaw_rad - chassis_yaw_at(rec, gt.t_s, proto.yaw0_rad)
    sm.graph, sm.initial = sm.build()
    oracle = sm.solve_built()
    for name, xy in (
        ("gnss_odometry", gnss_odometry(given, proto).xy_n_m),
        ("graph_gnss, true heading", oracle.xy_n_m),
    ):
        errs = [r["max_err_m"] for r in outage_errors(gt.t_s, gt.score_xy_n_m, xy, iv)]
        print(f"{rec.name} {name}: max error per outage " + " / ".join(f"{e:.2f}" for e in errs) + " m")
    true_dpsi = np.rad2deg(sm.inputs.dpsi_ref)
    print(f"true yaw correction (truth - gyro heading): {true_dpsi.min():+.1f} .. {true_dpsi.max():+.1f} deg")
    for label, imu in (("with the wheel IMU chains", True), ("without (graph_gnss)", False)):
        res = BatchSmoother(given, proto, {}, _gnss_config(given, imu=imu), covariance=False).solve()
        est = np.rad2deg(res.vehicle_series[:, 2])
        print(
            f"graph_gnss {label}: yaw correction {est.min():+.1f} .. {est.max():+.1f} deg, "
            f"largest error against the truth {np.abs(est - true_dpsi).max():.1f} deg"
        )


if __name__ == "__main__":
    main()
