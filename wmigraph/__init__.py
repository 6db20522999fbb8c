"""wmigraph: wheel-mounted IMU positioning with learned displacements and a GTSAM factor-graph backend.

Navigation frame: local ENU, z up (see :mod:`wmigraph.frames`).
"""

from wmigraph.recording import GroundTruth, ImuStream, Mounting, Recording, VehicleGeometry

__all__ = ["GroundTruth", "ImuStream", "Mounting", "Recording", "VehicleGeometry"]
__version__ = "0.5.0"
