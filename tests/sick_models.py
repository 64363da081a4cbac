"""Simulated SICK scanners, as in the classic CARMEN logs, for the tests of the log reader and of
`lidarloc eval` (import by name: `tests/` is on sys.path through its conftest)."""

from __future__ import annotations

import dataclasses
import math

from drivers.sim.sensor import SensorModel

# A SICK-like front laser, as in the classic CARMEN logs: 181 beams over 180°, 5 Hz.
SICK = SensorModel(
    name="sick",
    n_beams=181,
    fov_rad=math.pi,
    first_angle_rad=-math.pi / 2,
    rate_hz=5.0,
    min_range_m=0.1,
    max_range_m=30.0,
    range_sigma_m=0.01,
    dropout_prob=0.01,
    range_resolution_m=0.01,
)


# A SICK LMS 2xx at 0.5°: 361 beams over 180°, its mirror at 75 Hz, each scan two interleaved
# sweeps a revolution (13.3 ms) apart; logged at 5 Hz (every 15th revolution).
LMS_INTERLACED = dataclasses.replace(
    SICK, name="lms-0.5deg", n_beams=361, rate_hz=75.0, interlace=2
)
