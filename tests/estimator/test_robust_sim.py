"""The robust estimator on the project's simulated warehouse: spinning 360° lidars with the
seam and motion distortion, and a 270° Hokuyo, against the simulator's true poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.sim.sensor import SENSORS
from drivers.sim.simulator import Simulator
from drivers.sim.trajectory import default_trajectory
from drivers.sim.world import default_warehouse
from estimator.robust import RobustEstimator


@pytest.mark.parametrize("model", ["rplidar", "ld06", "hokuyo"])
def test_one_second_motion_error_in_the_warehouse(model: str) -> None:
    """Over the first seconds of the default drive (8 s, or 120 scans), the motion over every
    1 s window is right within 2 cm and 0.25° on average (8 cm, 1° at worst), and every scan
    is used."""
    sensor = SENSORS[model]
    sim = Simulator(default_warehouse(), default_trajectory(), sensor, seed=3)
    n_scans = min(int(8 * sensor.rate_hz), 120)
    est = RobustEstimator()
    est.reset(sim.scan(0).truth)
    truth, found = [], []
    for i in range(n_scans):
        s = sim.scan(i)
        e = est.update(s.to_scan())
        assert e.updated
        truth.append(s.truth)
        found.append(e.pose)
    k = int(sensor.rate_hz)
    trans, rot = [], []
    for i in range(n_scans - k):
        err = truth[i].between(truth[i + k]).between(found[i].between(found[i + k]))
        trans.append(math.hypot(err.x_m, err.y_m))
        rot.append(abs(math.degrees(err.theta_rad)))
    assert np.mean(trans) < 0.02
    assert np.mean(rot) < 0.25
    assert max(trans) < 0.08
    assert max(rot) < 1.0
