import copy
import shutil
from pathlib import Path

import numpy as np
import pytest

from wmigraph.sim.simulator import SimConfig

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "sample"
SHARED_DATA = REPO.parent / "shared" / "data"


def sim_config(preset="sample", error_scale=None, rate_hz=None, duration_s=None, radial_m=None, roughness=True, **group):
    """A simulator config derived from a preset, with the knobs the physics tests turn."""
    cfg = SimConfig.load(preset)
    cfg.vehicle = copy.deepcopy(cfg.vehicle)
    if error_scale is not None:
        cfg.sensor = cfg.sensor.scaled(error_scale)
    if rate_hz is not None:
        cfg.imu_rate_hz = float(rate_hz)
    if radial_m is not None:
        cfg.vehicle["mounting"]["wheel_imu_radial_offset_m"] = radial_m
    if not roughness:
        cfg.vehicle["simulation"]["roughness"] = {}
    cfg.groups = [dict(cfg.groups[0], **group, **({"duration_s": duration_s} if duration_s else {}))]
    return cfg


@pytest.fixture
def sample_copy(tmp_path):
    """A writable copy of the shipped sample recording."""
    dst = tmp_path / "rec"
    shutil.copytree(SAMPLE, dst)
    return dst


@pytest.fixture(scope="session")
def rng():
    return np.random.default_rng(0)
