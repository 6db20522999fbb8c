"""The streaming front end: raw samples in one at a time give the estimates of an
IncrementalSmoother on the recorded run (causal biases), with bounded buffers, across gaps and bad
samples, and a bag replayed message by message."""

import shutil

import numpy as np
import pandas as pd
import pytest
import yaml

from wmigraph.datasets.rosbag import first_pose, imu_samples, rig_of_recording, rig_recording_of, write_recording_bag
from wmigraph.errors import WmigraphError
from wmigraph.graph.builder import GraphConfig, GraphInputs
from wmigraph.graph.smoother import run_incremental
from wmigraph.graph.streaming import StreamingSmoother, samples_in_time_order
from wmigraph.pipeline import load_models
from wmigraph.protocol import Protocol
from wmigraph.recording_io import read_recording, rig_recording
from wmigraph.rest import rests_of


@pytest.fixture(scope="module")
def models(tiny_models):
    return load_models(tiny_models, {"wminet_hi"})


def _streamed(rec, proto, models, cfg, feed=None, rig=None):
    """The recording replayed sample by sample (``feed``: a changed sample sequence; ``rig``: what
    the smoother is told of the IMUs, default the recording)."""
    st = StreamingSmoother(rig or rec, models, proto.xy0_n_m, proto.yaw0_rad, cfg, epoch_times_s=proto.t_s)
    emitted, most = [], 0
    for j, (name, t, acc, gyr) in enumerate(feed if feed is not None else samples_in_time_order(rec)):
        emitted += st.add(name, t, acc, gyr)
        if j % 100 == 0:
            most = max(most, st.buffered_samples())
    emitted += st.finish()
    return st, emitted, most


def test_a_bag_streamed_gives_the_incremental_smoothers_estimates(sample, models, tmp_path):
    """The sample recording written as a ROS 2 bag and replayed message by message as a robot
    reads it (the rig file's IMUs; a rest at each end, the second one's bias causal only from its
    start; fixed lag: bounded memory): every running estimate and the final trajectory equal
    IncrementalSmoother's on the CSV recording with causal biases, to 1 mm (measured: 2e-7 m;
    without a lag alike, evaluation/streaming_check.py), each epoch emitted once and in order."""
    rec, proto = sample
    bag, rig_file = tmp_path / "bag", tmp_path / "rig.yaml"
    write_recording_bag(rec, bag, "ros2")
    rig_file.write_text(yaml.safe_dump(rig_of_recording(rec)))
    xy0, yaw0 = first_pose(bag, rig_file)  # a replay's start: the ground-truth topic's first pose
    assert np.allclose(xy0, rec.ground_truth.pos_n_m[0, :2]) and yaw0 == pytest.approx(rec.ground_truth.yaw_rad[0])
    cfg = GraphConfig.for_recording(rec, causal_biases=True, fixed_lag_s=3.0)
    ref = run_incremental(rec, proto, models, cfg)
    st, emitted, most = _streamed(rec, proto, models, cfg, imu_samples(bag, rig_file), rig_recording_of(rig_file))
    assert [e.k for e in emitted] == list(range(len(proto.t_s)))
    run = np.array([e.xy_n_m for e in emitted])
    assert np.abs(run - ref.running_result().xy_n_m).max() < 1e-3
    assert np.abs(st.final().xy_n_m - ref.final().xy_n_m).max() < 1e-3
    assert np.allclose(np.array(st.rests), rests_of(rec).intervals_s, atol=1e-9)
    # Buffers: the longest rest (10 s, waited out whole) and a few seconds more, never the recording.
    rate = sum(s.rate_hz for s in rec.imus.values())
    assert most < rate * 17.0 < sum(len(s) for s in rec.imus.values())


def test_a_net_trained_without_the_lever_swing_streams_as_it_smooths(sample, models):
    """A net whose predictions need the lever's swing added (``swing_removed``): the streaming
    front end adds it from its own running heading, the recorded run's from the chassis gyro; the
    two give the same estimates, and not those of the net without the swing (the one-epoch net
    trusted, ungated: front and rear swing opposite ways, so it is the heading that moves: 8e-5 rad;
    streamed against recorded: 1.3e-6 rad, 2e-7 m)."""
    rec, proto = sample
    model, ckpt = models["wminet_hi"]
    swung = {"wminet_hi": (model, {**ckpt, "train_config": {**ckpt["train_config"], "swing_removed": True}})}
    cfg = GraphConfig.for_recording(rec, causal_biases=True, fixed_lag_s=3.0, nn_var_inflate=1.0, nn_gate_chi2=0.0)
    ref = run_incremental(rec, proto, swung, cfg).running_result()
    _, emitted, _ = _streamed(rec, proto, swung, cfg)
    assert np.abs(np.array([e.xy_n_m for e in emitted]) - ref.xy_n_m).max() < 1e-6
    assert np.abs(np.array([e.yaw_rad for e in emitted]) - ref.yaw_rad).max() < 1e-5
    plain = run_incremental(rec, proto, models, cfg).running_result()
    assert np.abs(plain.yaw_rad - ref.yaw_rad).max() > 4e-5


def test_the_biases_of_a_later_rest_are_not_known_before_it(sample, models):
    """Causal biases differ from the whole recording's (which smooth over the final rest too) only
    by what the future rest says: before the second rest they equal the first rest's alone."""
    rec, proto = sample
    inputs = GraphInputs(rec, proto, models, GraphConfig.for_recording(rec, causal_biases=True))
    whole = GraphInputs(rec, proto, models, GraphConfig.for_recording(rec))
    second = rests_of(rec).intervals_s[1, 0]
    ch_c, ch_w = inputs.chains[0], whole.chains[0]
    before = ch_c.imu.t_s < second
    first_only = ch_c.bias_s[before]
    assert np.ptp(first_only, axis=0).max() < 1e-6  # one rest: one (stationary) bias
    assert np.abs(ch_c.bias_s[~before][-1] - ch_w.bias_s[-1]).max() < 1e-9  # after both: the same
    assert np.abs(first_only[0] - ch_w.bias_s[0]).max() > 1e-7  # the whole recording's knew more


def test_gaps_nan_and_repeated_samples(sample, models, tmp_path):
    """A wheel IMU silent for 1.6 s (the others go on after STALL_S), a chassis gap (waited for),
    NaN samples and repeated stamps (dropped and counted): the estimates stay those of the
    recording with the same gaps (measured: 2e-7 m)."""
    rec, proto = sample
    folder = tmp_path / "gaps"
    from conftest import SAMPLE

    shutil.copytree(SAMPLE, folder)
    for name, (a, b) in {"front_left": (14.0, 15.6), "chassis": (21.0, 22.5)}.items():
        df = pd.read_csv(folder / f"imu_{name}.csv")
        df[(df.t_s < a) | (df.t_s > b)].to_csv(folder / f"imu_{name}.csv", index=False)
    gapped = read_recording(folder)
    gapped_proto = Protocol.from_recording(gapped)
    cfg = GraphConfig.for_recording(gapped, causal_biases=True)
    ref = run_incremental(gapped, gapped_proto, models, cfg).running_result()

    def feed():
        for j, (name, t, acc, gyr) in enumerate(samples_in_time_order(gapped)):
            yield name, t, acc, gyr
            if j % 997 == 0:
                yield name, t, np.full(3, np.nan), gyr
                yield name, t, acc, gyr

    st, emitted, _ = _streamed(gapped, gapped_proto, models, cfg, feed())
    assert sum(b.dropped for b in st.buffers.values()) == 2 * (sum(len(s) for s in gapped.imus.values()) // 997 + 1)
    run = np.array([e.xy_n_m for e in emitted])
    assert np.isfinite(run).all() and np.abs(run - ref.xy_n_m).max() < 1e-3


def test_streaming_refuses_what_it_cannot_do(sample, models):
    rec, proto = sample
    rig = rig_recording(
        {
            "geometry": rec.geometry.to_dict(),
            "imus": {n: {**s.mounting.to_dict(), "rate_hz": s.rate_hz} for n, s in rec.imus.items()},
        },
        "rig.json",
    )
    assert all(len(s) == 0 for s in rig.imus.values())
    with pytest.raises(WmigraphError, match="GNSS"):
        StreamingSmoother(rig, models, proto.xy0_n_m, proto.yaw0_rad, GraphConfig(gnss=True))
    with pytest.warns(DeprecationWarning, match="max_spin_radps=.... is ignored"):
        StreamingSmoother(rig, models, proto.xy0_n_m, proto.yaw0_rad, max_spin_radps=10.0)
    st = StreamingSmoother(rig, models, proto.xy0_n_m, proto.yaw0_rad)
    with pytest.raises(WmigraphError, match="unknown IMU 'nope'"):
        st.add("nope", 0.0, np.zeros(3), np.zeros(3))
    up = np.array([0.0, 0.0, 9.81])
    for j in range(5 * 120 + 1):  # the chassis alone for 5 s: waited for the wheels
        assert st.add("chassis", j / 120.0, up, np.zeros(3)) == []
    with pytest.raises(WmigraphError, match="no sample of front_left, front_right, rear_left, rear_right"):
        st.add("chassis", 5.1, up, np.zeros(3))
