"""Robot motion for the simulator (drivers/sim/trajectory.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.sim.trajectory import ConstantTwist, Trajectory, default_trajectory
from drivers.sim.world import default_warehouse
from estimator.types import Pose2


@pytest.fixture(scope="module")
def trajectory() -> Trajectory:
    return default_trajectory()


def body_velocity_by_differences(motion: object, t: np.ndarray, h: float) -> np.ndarray:
    """Central differences of poses, rotated into the body frame: (n, 3) of vx, vy, ω."""
    before = motion.poses_at(t - h)  # type: ignore[attr-defined]
    after = motion.poses_at(t + h)  # type: ignore[attr-defined]
    mid = motion.poses_at(t)  # type: ignore[attr-defined]
    dx, dy = (after[:, 0] - before[:, 0]) / (2 * h), (after[:, 1] - before[:, 1]) / (2 * h)
    dth = np.angle(np.exp(1j * (after[:, 2] - before[:, 2]))) / (2 * h)
    c, s = np.cos(mid[:, 2]), np.sin(mid[:, 2])
    return np.column_stack((c * dx + s * dy, -s * dx + c * dy, dth))


class TestDefaultTrajectory:
    def test_finite_differences_match_velocity(self, trajectory: Trajectory) -> None:
        """Poses differentiated numerically give velocity_at, on straights, turns and the ramp."""
        t = np.random.default_rng(0).uniform(0.0, 2.5 * trajectory.loop_s, 3000)
        numeric = body_velocity_by_differences(trajectory, t, h=1e-4)
        np.testing.assert_allclose(numeric, trajectory.velocities_at(t), atol=1e-5)
        assert trajectory.velocity_at(float(t[0])) == pytest.approx(
            tuple(trajectory.velocities_at(t[:1])[0])
        )

    def test_velocity_is_continuous(self, trajectory: Trajectory) -> None:
        """Velocity changes at a bounded rate everywhere (no jumps): the motion is C1."""
        t = np.arange(0.0, trajectory.loop_s + 6.0, 1e-3)
        v = trajectory.velocities_at(t)
        rate = np.abs(np.diff(v, axis=0)) / 1e-3
        assert rate[:, 0].max() < 1.5  # m/s²
        assert rate[:, 2].max() < 3.0  # rad/s²

    def test_standstill_then_loop_forever(self, trajectory: Trajectory) -> None:
        """The robot rests for 2 s, then repeats the same loop with period loop_s."""
        rest = trajectory.poses_at(np.linspace(0.0, 2.0, 50))
        np.testing.assert_array_equal(rest, np.repeat(rest[:1], 50, axis=0))
        assert trajectory.velocity_at(1.0) == (0.0, 0.0, 0.0)
        t = np.linspace(5.0, 5.0 + trajectory.loop_s, 400)
        np.testing.assert_allclose(
            trajectory.poses_at(t + 3 * trajectory.loop_s), trajectory.poses_at(t), atol=1e-6
        )
        pose = trajectory.pose_at(17.0)
        assert isinstance(pose, Pose2)
        np.testing.assert_allclose(
            [pose.x_m, pose.y_m, pose.theta_rad], trajectory.poses_at([17.0])[0]
        )

    def test_speed_and_turn_rate_limits(self, trajectory: Trajectory) -> None:
        """Once up to speed the robot drives forwards at 0.5–1.2 m/s, turning at most 1 rad/s."""
        t = np.linspace(4.0, 4.0 + trajectory.loop_s, 20000)
        v = trajectory.velocities_at(t)
        assert v[:, 0].min() >= 0.5 - 1e-4 and v[:, 0].max() <= 1.2 + 1e-4
        np.testing.assert_array_equal(v[:, 1], 0.0)
        assert 0.5 < np.abs(v[:, 2]).max() <= 1.0

    @pytest.mark.parametrize("seed", [0, 1])
    def test_keeps_clear_of_geometry_and_people(self, trajectory: Trajectory, seed: int) -> None:
        """Every pose of the loop is at least 0.5 m from walls, racks, pillars and people."""
        world = default_warehouse(seed)
        t = np.linspace(0.0, trajectory.loop_s + 4.0, 1500)  # ~10 cm apart
        xy = trajectory.poses_at(t)[:, :2]
        assert world.clearance(xy).min() >= 0.5
        walks = world.mover_centres(np.linspace(0.0, 200.0, 800))  # (m, k, 2)
        for k, mover in enumerate(world.movers):
            gap = np.hypot(*(xy[:, None, :] - walks[None, ::4, k, :]).transpose(2, 0, 1))
            assert gap.min() >= 0.5 + mover.radius_m

    def test_visits_every_aisle(self, trajectory: Trajectory) -> None:
        """The loop drives along aisle 1, 2 and 3 (y = 9.1, 14.5, 19.9) and the staging area."""
        xy = trajectory.poses_at(np.linspace(4.0, 4.0 + trajectory.loop_s, 5000))[:, :2]
        for aisle_y in (9.1, 14.5, 19.9, 3.0):
            on_it = np.abs(xy[:, 1] - aisle_y) < 0.01
            assert np.ptp(xy[on_it, 0]) > 20.0


class TestTrajectoryShapes:
    def test_square_loop_closes_with_rounded_corners(self) -> None:
        """A square of waypoints gives a closed loop along its sides that cuts each corner by a
        smooth turn and turns by exactly one full circle per lap."""
        square = Trajectory([(0, 0), (10, 0), (10, 10), (0, 10)], standstill_s=0.0)
        lap_start = square.ramp_s
        t = np.linspace(lap_start, lap_start + square.loop_s, 8000)
        poses = square.poses_at(t)
        assert poses[:, :2].min() >= -1e-6 and poses[:, :2].max() <= 10.0 + 1e-6  # within 1 µm
        for corner in [(0, 0), (10, 0), (10, 10), (0, 10)]:
            assert np.hypot(*(poses[:, :2] - corner).T).min() > 0.3
        assert 36.0 < square.length_m < 40.0
        np.testing.assert_allclose(poses[-1], poses[0], atol=1e-6)
        turned = np.unwrap(poses[:, 2])
        assert turned[-1] - turned[0] == pytest.approx(2 * math.pi, abs=1e-6)

    def test_rejects_impossible_paths(self) -> None:
        """Edges too short for their turns and near-U-turn corners raise ValueError."""
        with pytest.raises(ValueError, match="too short"):
            Trajectory([(0, 0), (1, 0), (1, 1), (0, 1)])
        with pytest.raises(ValueError, match="170"):
            Trajectory([(0, 0), (10, 0), (0, 0.1)])


class TestConstantTwist:
    def test_circle_closed_form(self) -> None:
        """Driving at 1 m/s turning at 1 rad/s traces a unit circle: after π s the robot is at
        (0, 2) facing backwards, and finite differences match the twist."""
        motion = ConstantTwist(Pose2(0.0, 0.0, 0.0), vx_mps=1.0, omega_radps=1.0)
        x, y, th = motion.poses_at([math.pi])[0]
        assert (x, y) == pytest.approx((0.0, 2.0), abs=1e-12)
        assert abs(th) == pytest.approx(math.pi, abs=1e-12)
        t = np.linspace(0.1, 10.0, 50)
        numeric = body_velocity_by_differences(motion, t, h=1e-5)
        np.testing.assert_allclose(numeric, np.tile([1.0, 0.0, 1.0], (50, 1)), atol=1e-6)

    def test_straight_and_spin(self) -> None:
        """Without rotation it moves in a straight line in its start heading; ω alone spins."""
        start = Pose2(1.0, 2.0, math.pi / 2)
        straight = ConstantTwist(start, vx_mps=0.5, vy_mps=0.25)
        np.testing.assert_allclose(straight.poses_at([2.0])[0], [0.5, 3.0, math.pi / 2])
        spin = ConstantTwist(start, omega_radps=-1.0).pose_at(0.5)
        assert (spin.x_m, spin.y_m, spin.theta_rad) == pytest.approx((1.0, 2.0, math.pi / 2 - 0.5))
