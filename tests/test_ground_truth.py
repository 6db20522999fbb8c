"""Ground-truth processing in the dataset adapters that does not need the real files."""

import numpy as np

from wmigraph.datasets.wid import reference_heading


def test_wid_reference_heading_carries_the_heading_back_through_the_slow_start():
    """A car at rest pointing 90 deg turns to 100 deg while pulling away slowly, then drives fast
    and straight. The track's direction back-filled to the start says 100 deg; the reference
    unit's gyro carries the fast part's heading back to the true 90 deg."""
    t = np.arange(0.0, 30.0, 0.2)
    rows = np.arange(0.0, 30.0, 0.01)
    heading = np.deg2rad(90.0 + 10.0 * np.clip((t - 5.0) / 5.0, 0.0, 1.0))
    speed = np.clip((t - 5.0) / 5.0, 0.0, 1.0) * 4.0  # 0 -> 4 m/s over the turn
    step = speed[:-1] * np.diff(t)
    xy = np.vstack(
        [[0.0, 0.0], np.cumsum(np.column_stack([step * np.cos(heading[:-1]), step * np.sin(heading[:-1])]), axis=0)]
    )
    rate = np.gradient(np.interp(rows, t, heading), rows) + np.deg2rad(0.5)  # with a 0.5 deg/s bias
    yaw = reference_heading(t, xy, rows, rate, "GNSS.csv.gz")
    assert abs(np.rad2deg(yaw[0]) - 90.0) < 0.3
    fast = speed >= 2.0
    np.testing.assert_allclose(np.rad2deg(yaw[fast]), np.rad2deg(heading[fast]), atol=1.0)
