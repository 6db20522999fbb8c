"""Replay a ROS bag through the streaming smoother message by message, as a robot's loop feeds it:
each IMU message goes into ``StreamingSmoother.add`` the moment it is read, each completed epoch's
estimate comes back; the per-sample and per-epoch latency are printed and the online trajectory
(what the robot saw) is written as a TUM file.

    python examples/stream_bag.py BAG --rig RIG.yaml [--models DIR] [--lag 4] [--out online.tum]
    python examples/stream_bag.py --sample     # the shipped sample recording, written as a ROS 2 bag first

The start pose is the rig's ground-truth topic's first pose when it names one, else --x0/--y0/--yaw0.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from wmigraph.datasets.rosbag import first_pose, imu_samples, rig_of_recording, rig_recording_of, write_recording_bag
from wmigraph.graph import GraphConfig, StreamingSmoother
from wmigraph.pipeline import load_models
from wmigraph.recording_io import read_recording
from wmigraph.trajectory import Trajectory, write_tum

REPO = Path(__file__).resolve().parents[1]


def sample_bag(folder: Path) -> tuple[Path, Path]:
    """The shipped sample recording as a ROS 2 bag and its rig file."""
    rec = read_recording(REPO / "data" / "sample")
    bag, rig = folder / "sample", folder / "rig.yaml"
    write_recording_bag(rec, bag, "ros2")
    rig.write_text(yaml.safe_dump(rig_of_recording(rec)))
    return bag, rig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bag", nargs="?", type=Path)
    ap.add_argument("--rig", type=Path)
    ap.add_argument("--sample", action="store_true", help="replay the sample recording written as a bag")
    ap.add_argument("--models", type=Path, default=REPO / "data" / "checkpoints" / "paper")
    ap.add_argument("--lag", type=float, default=4.0, help="fixed lag [s]: bounded memory")
    ap.add_argument("--x0", type=float, default=0.0)
    ap.add_argument("--y0", type=float, default=0.0)
    ap.add_argument("--yaw0", type=float, default=0.0)
    ap.add_argument("--out", type=Path, default=Path("online.tum"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="wmigraph-bag-") as tmp:
        bag, rig_path = sample_bag(Path(tmp)) if args.sample else (args.bag, args.rig)
        if bag is None or rig_path is None:
            ap.error("give BAG and --rig, or --sample")
        rig = rig_recording_of(rig_path)
        start = first_pose(bag, rig_path) or (np.array([args.x0, args.y0]), args.yaw0)
        smoother = StreamingSmoother(
            rig,
            load_models(args.models, {"wminet_hi"}),
            start[0],
            start[1],
            GraphConfig.for_recording(rig, fixed_lag_s=args.lag),
        )
        per_sample, estimates = [], []
        for name, t, acc, gyr in imu_samples(bag, rig_path):
            t0 = time.perf_counter()
            new = smoother.add(name, t, acc, gyr)
            per_sample.append(time.perf_counter() - t0)
            for e in new:
                estimates.append(e)
                if e.k % 25 == 0:
                    print(
                        f"epoch {e.k:5d}  t {e.t_s:8.2f} s  x {e.xy_n_m[0]:8.3f}  y {e.xy_n_m[1]:8.3f} m  (data to {t:.2f} s)"
                    )
        estimates += smoother.finish()
    lat_us = np.array(per_sample) * 1e6
    epoch_ms = np.array(smoother.epoch_latency_s) * 1e3
    print(f"{len(per_sample)} samples, {len(estimates)} epochs")
    print(
        f"per sample (add): p50 {np.percentile(lat_us, 50):.1f} us, p99 {np.percentile(lat_us, 99):.1f} us, max {lat_us.max():.0f} us"
    )
    print(
        f"per epoch (inputs + iSAM2 update): p50 {np.percentile(epoch_ms, 50):.1f} ms, p99 {np.percentile(epoch_ms, 99):.1f} ms"
    )
    t = np.array([e.t_s for e in estimates])
    xy = np.array([e.xy_n_m for e in estimates])
    write_tum(args.out, Trajectory(t, xy, np.array([e.yaw_rad for e in estimates])))
    print(f"wrote {args.out} (the online estimates)")


if __name__ == "__main__":
    main()
