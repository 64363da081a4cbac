"""Lidar models for the simulator: beam layout, timing, range limits and noise.

Angles are in the laser frame (x along the sensor's 0° mark, counter-clockwise, REP 103). A
`clockwise` sensor (RPLIDAR, LD06/LD19) acquires its beams at laser-frame angles that *decrease*;
the device-side clockwise angle is then −(laser angle) mod 2π, which the fake devices encode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimator.scan import FloatArray

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class SensorModel:
    """One lidar model.

    Attributes:
        name: the model's key in `SENSORS`.
        n_beams: beams per scan.
        fov_rad: angle covered by the scan. 2π for a spinning 360° sensor (no beam repeated at the
            wrap); less for a sweep with both ends included (UTM-30LX: 270°, 1081 beams).
        first_angle_rad: laser-frame angle of the first beam acquired.
        rate_hz: revolutions per second.
        min_range_m: readings closer than this are no-returns.
        max_range_m: readings farther than this are no-returns.
        range_sigma_m: standard deviation of the Gaussian range noise.
        dropout_prob: probability that a beam which hit something returns nothing.
        clockwise: the sensor sweeps clockwise seen from above (laser-frame angle decreasing).
        range_resolution_m: the device's range unit (what its protocol can express); measured
            ranges are whole multiples of it. 0 leaves them unquantised.
        interlace: sweeps interleaved in one scan (a SICK LMS 2xx at 0.5°: 2): beam i is taken
            in revolution i mod `interlace`, so neighbouring beams are a revolution apart.
    """

    name: str
    n_beams: int
    fov_rad: float
    first_angle_rad: float
    rate_hz: float
    min_range_m: float
    max_range_m: float
    range_sigma_m: float
    dropout_prob: float
    clockwise: bool = False
    range_resolution_m: float = 0.001
    interlace: int = 1

    def __post_init__(self) -> None:
        if self.n_beams < 2 or not 0.0 < self.fov_rad <= TWO_PI + 1e-12:
            raise ValueError(f"{self.name}: need n_beams >= 2 and 0 < fov_rad <= 2π")
        if not (self.rate_hz > 0.0 and 0.0 <= self.min_range_m < self.max_range_m):
            raise ValueError(f"{self.name}: need rate_hz > 0 and 0 <= min_range < max_range")
        if self.range_sigma_m < 0.0 or not 0.0 <= self.dropout_prob <= 1.0:
            raise ValueError(f"{self.name}: need range_sigma_m >= 0 and dropout_prob in [0, 1]")
        if self.interlace < 1:
            raise ValueError(f"{self.name}: need interlace >= 1")
        if self.range_resolution_m < 0.0:
            raise ValueError(f"{self.name}: need range_resolution_m >= 0")

    @property
    def full_circle(self) -> bool:
        return self.fov_rad >= TWO_PI - 1e-9

    @property
    def angle_step_rad(self) -> float:
        """Angle between consecutive beams (positive)."""
        return self.fov_rad / (self.n_beams if self.full_circle else self.n_beams - 1)

    @property
    def beam_period_s(self) -> float:
        """Time between consecutive beams: the head turns one angle step at `rate_hz` rev/s."""
        return self.angle_step_rad / (TWO_PI * self.rate_hz)

    @property
    def samples_per_s(self) -> float:
        return 1.0 / self.beam_period_s

    def beam_angles_rad(self) -> FloatArray:
        """Laser-frame angles of the beams in acquisition order, wrapped to (−π, π]."""
        sign = -1.0 if self.clockwise else 1.0
        raw = self.first_angle_rad + sign * self.angle_step_rad * np.arange(self.n_beams)
        return np.asarray(np.pi - np.mod(np.pi - raw, TWO_PI), dtype=np.float64)

    def beam_offsets_s(self) -> FloatArray:
        """Time of each beam since the scan's first beam, seconds."""
        i = np.arange(self.n_beams)
        return i * self.beam_period_s + (i % self.interlace) / self.rate_hz


SENSORS: dict[str, SensorModel] = {
    # Slamtec RPLIDAR A1/A2 class, standard SCAN: 360 samples per revolution at 10 Hz (3.6 kHz),
    # 0.15–12 m, about 1 cm noise; clockwise, 0° at the cable side mark; ranges in 0.25 mm units.
    "rplidar": SensorModel(
        name="rplidar",
        n_beams=360,
        fov_rad=TWO_PI,
        first_angle_rad=0.0,
        rate_hz=10.0,
        min_range_m=0.15,
        max_range_m=12.0,
        range_sigma_m=0.01,
        dropout_prob=0.01,
        clockwise=True,
        range_resolution_m=0.00025,
    ),
    # LDROBOT LD06 (and LD19): 4500 samples/s at 10 Hz = 450 per revolution, 0.02–12 m, mm units,
    # clockwise; its accuracy is about ±45 mm, i.e. σ ≈ 1.5 cm.
    "ld06": SensorModel(
        name="ld06",
        n_beams=450,
        fov_rad=TWO_PI,
        first_angle_rad=0.0,
        rate_hz=10.0,
        min_range_m=0.02,
        max_range_m=12.0,
        range_sigma_m=0.015,
        dropout_prob=0.01,
        clockwise=True,
    ),
    # Hokuyo UTM-30LX: 1081 steps of 0.25° over 270° (steps 0..1080, front at step 540), 40 Hz,
    # counter-clockwise from −135°, 0.1–30 m, σ ≈ 1 cm, mm units.
    "hokuyo": SensorModel(
        name="hokuyo",
        n_beams=1081,
        fov_rad=math.radians(270.0),
        first_angle_rad=math.radians(-135.0),
        rate_hz=40.0,
        min_range_m=0.1,
        max_range_m=30.0,
        range_sigma_m=0.01,
        dropout_prob=0.005,
        clockwise=False,
    ),
}
