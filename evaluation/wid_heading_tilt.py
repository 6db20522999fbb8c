"""Does projecting the chassis gyro on 'up' give the WID car a better heading than its body z axis?

An experiment on the WID trials, not a method: it scores headings against the RTK reference. Every
method that needs a heading integrates the chassis DOT's body-z rate (``chassis_yaw_at``; nominal
mounting, x right / y forward / z up). That DOT sits about 3 deg off level and the road is steep,
so the rate about the vertical differs from the body-z rate. Compared, with the same wheel
distance (wheel odometry) for the position:

- ``body_z``: what the methods use;
- ``up_rest``: the gyro projected on the standstill's gravity direction (mounting tilt plus the
  start's slope, fixed);
- ``up_1s`` / ``up_2s``: on the gravity direction over time, the specific force averaged over 1 / 2 s
  after removing the kinematic acceleration the wheels give (forward dv/dt, centripetal v x yaw rate);
- ``rtk``: the reference heading itself (an upper bound).

    python evaluation/wid_heading_tilt.py [--data ../shared/data/wid-car]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from wmigraph.baselines.odometry import rolled_distance_m
from wmigraph.datasets.wid import list_trials, load_trial
from wmigraph.errors import DataError
from wmigraph.heading import chassis_imu, chassis_yaw_at
from wmigraph.inertial import R_b_s, cumulative_trapezoid
from wmigraph.metrics import trajectory_metrics
from wmigraph.protocol import Protocol
from wmigraph.rest import gyro_bias_radps, rest_specific_force_mps2
from wmigraph.trajectory import dead_reckon


def _average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over an odd ``n`` samples, per column, edges held."""
    n = int(n) | 1
    pad = np.pad(x, ((n // 2, n // 2), (0, 0)), mode="edge")
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), pad]), axis=0)
    return (c[n:] - c[:-n]) / n


def headings(rec, proto) -> dict[str, np.ndarray]:
    """Heading [rad] at the protocol's epochs from each way of using the chassis gyro."""
    imu = chassis_imu(rec)
    w_s = imu.gyr_radps - gyro_bias_radps(rec, imu)

    def integrate(rate_radps):
        yaw = cumulative_trapezoid(imu.t_s, rate_radps)
        return proto.yaw0_rad + np.interp(proto.t_s, imu.t_s, yaw) - np.interp(proto.t_s[0], imu.t_s, yaw)

    up_rest = rest_specific_force_mps2(rec, imu, imu.t_s[0])
    out = {
        "body_z": chassis_yaw_at(rec, proto.t_s, proto.yaw0_rad),
        "up_rest": integrate(w_s @ (up_rest / np.linalg.norm(up_rest))),
    }
    # Kinematic acceleration from the wheels (body frame), moved into the sensor frame.
    rolled = rolled_distance_m(rec, imu.t_s)
    speed = _average(np.gradient(rolled, imu.t_s)[:, None], int(0.2 * imu.rate_hz))[:, 0]
    Rbs = R_b_s(imu)
    yaw_rate = (w_s @ Rbs.T)[:, 2]
    kin_s = np.column_stack([np.gradient(speed, imu.t_s), speed * yaw_rate, np.zeros_like(speed)]) @ Rbs
    for label, seconds in (("up_1s", 1.0), ("up_2s", 2.0)):
        up = _average(imu.acc_mps2 - kin_s, int(seconds * imu.rate_hz))
        out[label] = integrate(np.sum(w_s * up / np.linalg.norm(up, axis=1, keepdims=True), axis=1))
    out["rtk"] = rec.ground_truth.yaw_rad
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="../shared/data/wid-car", help="folder of WID trial folders")
    args = ap.parse_args()
    try:
        trials = list_trials(args.data)
    except DataError as e:
        raise SystemExit(f"error: {e}")
    print(f"{'trial':6s} {'heading':8s} {'rms deg':>8s} {'final deg':>9s} {'odo final %':>11s} {'odo PRMSE m':>11s}")
    for folder in trials:
        rec = load_trial(folder)
        proto = Protocol.from_recording(rec)
        gt = rec.ground_truth
        dist = rolled_distance_m(rec, proto.t_s)
        for label, yaw in headings(rec, proto).items():
            err_deg = np.degrees((yaw - gt.yaw_rad + np.pi) % (2 * np.pi) - np.pi)
            xy = dead_reckon(proto.xy0_n_m, np.diff(dist), 0.5 * (yaw[1:] + yaw[:-1]))
            m = trajectory_metrics(proto.t_s, gt.pos_n_m[:, :2], xy)
            print(
                f"{Path(folder).name[-2:]:6s} {label:8s} {np.sqrt(np.mean(err_deg**2)):8.2f} {err_deg[-1]:+9.2f} "
                f"{m['final_err_pct']:11.2f} {m['prmse_m']:11.2f}"
            )


if __name__ == "__main__":
    main()
