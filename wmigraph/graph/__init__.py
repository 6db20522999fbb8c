"""The factor-graph smoother (GTSAM): two wheel-IMU chains, learned displacements, wheelbase and
physical wheel constraints, IMU preintegration. Navigation frame ENU z-up (``MakeSharedU``)."""
