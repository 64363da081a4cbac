"""The robot base's simulated wheel odometry (drivers/sim/odometry.py)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from drivers.sim.odometry import WheelOdometry
from drivers.sim.path import Arc, PathMotion, Spin, Straight, Wait
from drivers.sim.scenarios import make_scenario
from drivers.sim.trajectory import ConstantTwist, default_trajectory
from estimator.types import Pose2

NO_NOISE = {
    "dist_noise_m_per_sqrt_m": 0.0,
    "heading_noise_rad_per_sqrt_rad": 0.0,
    "heading_noise_rad_per_sqrt_m": 0.0,
}
PERFECT = {"scale_error_dist": 0.0, "scale_error_rot": 0.0, **NO_NOISE}
LONG_STRAIGHT = PathMotion([Wait(0.5), Straight(60.0), Wait(0.5)], start=Pose2(2.0, 1.0, 0.7))


def relative_truth(motion: object, stamps: np.ndarray) -> np.ndarray:
    """The true poses at the stamps in the frame of the first one: (n, 3)."""
    poses = motion.poses_at(stamps)  # type: ignore[attr-defined]
    first = Pose2(*poses[0])
    rel = [first.between(Pose2(*p)) for p in poses]
    return np.array([[p.x_m, p.y_m, p.theta_rad] for p in rel])


class TestSampling:
    def test_rate_phase_and_jitter(self) -> None:
        """50 Hz on a random phase, each stamp within ±1 ms of its nominal time, not exact."""
        odom = WheelOdometry(LONG_STRAIGHT, seed=4, start_s=1.0, duration_s=20.0)
        stamps, poses = odom.samples()
        assert poses.shape == (len(stamps), 3)
        assert 0.0 <= odom.phase_s < 0.02
        nominal = 1.0 + odom.phase_s + 0.02 * np.arange(len(stamps))
        offset = stamps - nominal
        assert np.abs(offset).max() <= 0.001
        assert offset.std() > 0.0003  # jittered (uniform ±1 ms: σ ≈ 0.58 ms)
        assert np.all(np.diff(stamps) > 0.0)
        assert np.mean(np.diff(stamps)) == pytest.approx(0.02, abs=1e-5)
        assert stamps[0] >= 1.0 - 0.001 and stamps[-1] <= 21.0 + 0.001
        assert len(stamps) in (999, 1000, 1001)
        assert stamps.flags.writeable is False

    def test_deterministic_per_seed(self) -> None:
        a = WheelOdometry(LONG_STRAIGHT, seed=7, duration_s=30.0).samples()
        b = WheelOdometry(LONG_STRAIGHT, seed=7, duration_s=30.0).samples()
        c = WheelOdometry(LONG_STRAIGHT, seed=8, duration_s=30.0).samples()
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        assert not np.allclose(a[0], c[0], atol=1e-6)
        assert not np.allclose(a[1], c[1], atol=1e-4)

    def test_starts_at_identity(self) -> None:
        _, poses = WheelOdometry(LONG_STRAIGHT, seed=1, duration_s=10.0).samples()
        np.testing.assert_array_equal(poses[0], 0.0)


class TestErrors:
    def test_perfect_odometry_follows_the_truth(self) -> None:
        """With no scale error and no noise the odometry is the truth relative to the first
        sample, on straights, reverse, arcs and spins (exact increments, no integration drift)."""
        route = make_scenario("warehouse-turns").motion
        odom = WheelOdometry(route, seed=2, duration_s=route.end_s, **PERFECT)
        stamps, poses = odom.samples()
        truth = relative_truth(route, stamps)
        np.testing.assert_allclose(poses[:, :2], truth[:, :2], atol=1e-6)
        dth = np.angle(np.exp(1j * (poses[:, 2] - truth[:, 2])))
        assert np.abs(dth).max() < 1e-9
        # A motion without a closed-form odometer (integrated by quadrature) still tracks well.
        loop = default_trajectory()
        stamps, poses = WheelOdometry(loop, duration_s=30.0, **PERFECT).samples()
        np.testing.assert_allclose(poses[:, :2], relative_truth(loop, stamps)[:, :2], atol=1e-3)

    def test_distance_scale_error_shows(self) -> None:
        """Over a 60 m straight the odometry reports 1.02 × the distance, within the noise."""
        odom = WheelOdometry(LONG_STRAIGHT, seed=5, duration_s=LONG_STRAIGHT.end_s + 1.0)
        assert odom.scale_error_dist == 0.02
        stamps, poses = odom.samples()
        true_m = float(np.hypot(*relative_truth(LONG_STRAIGHT, stamps)[-1, :2]))
        odom_m = float(np.hypot(*poses[-1, :2]))
        assert true_m == pytest.approx(60.0, abs=1e-9)
        # Noise: 3 mm/√m over 60 m ≈ 2.3 cm σ, i.e. 0.04 % of the distance.
        assert odom_m / true_m == pytest.approx(1.0 + odom.scale_error_dist, abs=0.002)

    def test_rotation_scale_error_shows(self) -> None:
        """Spinning 4π in place, the odometry turns by 1.015 × 4π and stays put."""
        spin = PathMotion([Spin(4 * math.pi), Spin(-math.pi)])
        odom = WheelOdometry(spin, seed=6, duration_s=spin.end_s + 0.5)
        _, poses = odom.samples()
        heading = np.unwrap(poses[:, 2])
        peak = float(heading.max())
        # 0.2°/√rad over 4π is about 0.7° σ: 0.3 % of the turn.
        assert peak / (4 * math.pi) == pytest.approx(1.0 + odom.scale_error_rot, abs=0.004)
        assert heading[-1] / (3 * math.pi) == pytest.approx(1.015, abs=0.006)
        np.testing.assert_allclose(poses[:, :2], 0.0, atol=1e-12)

    def test_noise_is_a_random_walk_in_distance(self) -> None:
        """Without scale errors, the distance error across seeds has σ ≈ noise·√distance."""
        motion = ConstantTwist(Pose2(), vx_mps=1.0)
        errors = []
        for seed in range(60):
            odom = WheelOdometry(motion, seed=seed, duration_s=40.0, scale_error_dist=0.0)
            stamps, poses = odom.samples()
            errors.append(np.hypot(*poses[-1, :2]) - (stamps[-1] - stamps[0]))
        expected = 0.003 * math.sqrt(40.0)
        assert float(np.std(errors)) == pytest.approx(expected, rel=0.35)
        assert abs(float(np.mean(errors))) < 3 * expected / math.sqrt(60)

    def test_drift_is_unbounded(self) -> None:
        """The heading error of an arc-driving robot keeps growing with time (never corrected)."""
        route = PathMotion([Arc(2 * math.pi, 1.0)] * 6)
        odom = WheelOdometry(route, seed=3, duration_s=route.end_s, **NO_NOISE)
        stamps, poses = odom.samples()
        truth = relative_truth(route, stamps)
        err = np.hypot(*(poses[:, :2] - truth[:, :2]).T)
        quarter = len(err) // 4
        assert err[-quarter:].max() > 3.0 * err[:quarter].max() > 0.0


class TestInterface:
    def test_pose_at_interpolates(self) -> None:
        odom = WheelOdometry(LONG_STRAIGHT, seed=9, duration_s=10.0)
        stamps, poses = odom.samples()
        mid = 0.5 * (stamps[100] + stamps[101])
        pose = odom.pose_at(float(mid))
        expected = 0.5 * (poses[100] + poses[101])
        assert (pose.x_m, pose.y_m, pose.theta_rad) == pytest.approx(tuple(expected), abs=1e-12)
        assert odom.pose_at(float(stamps[0]) - 5.0) == Pose2()

    def test_sixty_seconds_is_fast(self) -> None:
        """A 60 s run (3000 samples) of the turning scenario generates in well under a second."""
        route = make_scenario("warehouse-turns").motion
        start = time.perf_counter()
        WheelOdometry(route, duration_s=60.0).samples()
        WheelOdometry(default_trajectory(), duration_s=60.0).samples()
        assert time.perf_counter() - start < 0.3

    def test_bad_arguments(self) -> None:
        with pytest.raises(ValueError):
            WheelOdometry(LONG_STRAIGHT, duration_s=0.0)
        with pytest.raises(ValueError):
            WheelOdometry(LONG_STRAIGHT, duration_s=1.0, jitter_s=0.02)
        with pytest.raises(ValueError):
            WheelOdometry(LONG_STRAIGHT, duration_s=1.0, dist_noise_m_per_sqrt_m=-1.0)
