"""Simulated lidar scans: a sensor on a moving robot in a world, with noise and true poses.

Each beam is cast from the laser pose at its own time (scan start + beam offset), so a scan taken
while moving or turning shows the rotating-scan distortion of a real spinning lidar. Noise and
dropouts come from an RNG seeded by (seed, scan index): any scan can be re-rendered exactly, in
any order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.sim.sensor import SensorModel
from drivers.sim.trajectory import Motion
from drivers.sim.world import World
from estimator.scan import BoolArray, FloatArray, Scan
from estimator.types import Pose2, wrap_angle


@dataclass(frozen=True, slots=True, eq=False)
class SimScan:
    """One simulated revolution (or sweep).

    Attributes:
        index: the revolution's number; it starts at index / rate_hz.
        start_s: simulation time of the first beam.
        angles_rad: beam angles, laser frame, counter-clockwise, in acquisition order, (n,).
        ranges_m: measured ranges (noisy, in whole units of the sensor's range resolution), 0
            where there is no return or a dropout, (n,).
        valid: beams with a return, (n,).
        time_offsets_s: each beam's time since start_s, (n,).
        truth: the laser's pose in the world at start_s.
        true_ranges_m: noise-free distances to the first surface, inf where nothing is within
            max range, (n,); what `ranges_m` would be without noise, dropouts and range limits.
        max_range_m: the sensor's maximum range.
    """

    index: int
    start_s: float
    angles_rad: FloatArray
    ranges_m: FloatArray
    valid: BoolArray
    time_offsets_s: FloatArray
    truth: Pose2
    true_ranges_m: FloatArray
    max_range_m: float = 30.0

    def to_scan(self, epoch_ns: int = 0) -> Scan:
        """This scan as the estimator's `Scan`, stamped `epoch_ns` + start_s."""
        return Scan(
            stamp_ns=epoch_ns + round(self.start_s * 1e9),
            angles_rad=self.angles_rad,
            ranges_m=self.ranges_m,
            valid=self.valid,
            time_offsets_s=self.time_offsets_s,
            max_range_m=self.max_range_m,
            seq=self.index,
        )


class Simulator:
    """A lidar (`sensor`) mounted at `mount` on a robot moving along `trajectory` in `world`.

    Args:
        world: the scene.
        trajectory: the robot's motion (`Trajectory`, `ConstantTwist`, or anything with
            `poses_at`, `pose_at` and `velocity_at`).
        sensor: the lidar model.
        mount: the laser frame's pose on the robot.
        seed: seeds the noise; (seed, index) fixes a scan.
        people: include the world's moving people.
    """

    def __init__(
        self,
        world: World,
        trajectory: Motion,
        sensor: SensorModel,
        *,
        mount: Pose2 = Pose2(),  # noqa: B008 (frozen, immutable default)
        seed: int = 0,
        people: bool = True,
    ) -> None:
        self.world = world if people else world.without_movers()
        self.trajectory = trajectory
        self.sensor = sensor
        self.mount = mount
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        self.seed = int(seed)
        self._angles = sensor.beam_angles_rad()
        self._offsets = sensor.beam_offsets_s()
        self._angles.setflags(write=False)
        self._offsets.setflags(write=False)

    def start_s(self, index: int) -> float:
        """Time of the first beam of revolution `index`."""
        return index / self.sensor.rate_hz

    def laser_poses_at(self, t_s: FloatArray) -> FloatArray:
        """Laser poses in the world at times t_s: (n, 3) of x_m, y_m, theta_rad (not wrapped)."""
        robot = self.trajectory.poses_at(t_s)
        c, s = np.cos(robot[:, 2]), np.sin(robot[:, 2])
        m = self.mount
        return np.column_stack(
            (
                robot[:, 0] + c * m.x_m - s * m.y_m,
                robot[:, 1] + s * m.x_m + c * m.y_m,
                robot[:, 2] + m.theta_rad,
            )
        )

    def truth_robot_pose(self, t_s: float) -> Pose2:
        """The robot's pose in the world at t_s."""
        return self.trajectory.pose_at(t_s)

    def truth_laser_pose(self, t_s: float) -> Pose2:
        """The laser's pose in the world at t_s (robot pose ∘ mount)."""
        return self.trajectory.pose_at(t_s).compose(self.mount)

    def render(self, index: int) -> FloatArray:
        """Noise-free ranges of revolution `index`: (n,), inf where nothing is within range."""
        return self._render(index)[1]

    def _render(self, index: int) -> tuple[FloatArray, FloatArray]:
        """Laser poses at each beam's time, (n, 3), and the noise-free ranges, (n,)."""
        times = self.start_s(index) + self._offsets
        laser = self.laser_poses_at(times)
        ranges = self.world.cast(
            laser[:, :2], laser[:, 2] + self._angles, self.sensor.max_range_m, times
        )
        return laser, ranges

    def scan(self, index: int) -> SimScan:
        """The index-th revolution (index >= 0), starting at index / rate_hz."""
        if index < 0:
            raise ValueError(f"scan index must be >= 0, got {index}")
        sensor = self.sensor
        start = self.start_s(index)
        laser, true_ranges = self._render(index)
        rng = np.random.default_rng((self.seed, index))
        noise = rng.standard_normal(sensor.n_beams) * sensor.range_sigma_m
        dropped = rng.random(sensor.n_beams) < sensor.dropout_prob
        # The device reports whole range units (0.25 mm, 1 mm): so does the simulator.
        measured = true_ranges + noise  # inf (no hit) stays inf
        if sensor.range_resolution_m > 0.0:
            unit = sensor.range_resolution_m
            measured = np.round(measured / unit) * unit
        valid = (
            np.isfinite(measured)
            & (measured >= sensor.min_range_m)
            & (measured <= sensor.max_range_m)
            & ~dropped
        )
        ranges = np.where(valid, measured, 0.0)
        return SimScan(
            index=index,
            start_s=start,
            angles_rad=self._angles,
            ranges_m=ranges,
            valid=valid,
            time_offsets_s=self._offsets,
            # The first beam is at start_s: its laser pose is the truth.
            truth=Pose2(float(laser[0, 0]), float(laser[0, 1]), wrap_angle(float(laser[0, 2]))),
            true_ranges_m=true_ranges,
            max_range_m=sensor.max_range_m,
        )

    def index_at(self, t_s: float) -> int:
        """The revolution in progress at time t_s."""
        return max(math.floor(t_s * self.sensor.rate_hz), 0)
