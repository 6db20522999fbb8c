"""The comparison methods. Each takes a recording (and models) and returns a reference-point
:class:`wmigraph.trajectory.Trajectory` at the ground-truth epochs, starting from the protocol's
initial state (:class:`wmigraph.protocol.Protocol`): the ground-truth position and yaw at the first
epoch (the simulator's noise-free truth where a recording has it). Nothing else of the ground
truth is read."""

# Re-exported for code written against the earlier layout; they live below the baselines and the
# graph, which share them.
from wmigraph.protocol import Protocol  # noqa: F401
from wmigraph.recording import pick_imu  # noqa: F401
