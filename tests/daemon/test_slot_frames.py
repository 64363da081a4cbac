"""The latest-only hand-over and the laser-to-robot mount transform."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from daemon.frames import MountTransform
from daemon.slot import LatestSlot
from estimator.types import Pose2


class TestLatestSlot:
    def test_newer_value_replaces_and_counts_a_drop(self) -> None:
        """Two puts before a take leave only the newer value; one drop is counted."""
        slot: LatestSlot[int] = LatestSlot()
        assert slot.put(1) is False
        assert slot.put(2) is True
        item = slot.take(0.0)
        assert item is not None and item.value == 2
        assert slot.dropped == 1
        assert slot.take(0.0) is None

    def test_discontinuity_survives_replacement(self) -> None:
        """A gap mark on a dropped value carries over to the value that replaced it."""
        slot: LatestSlot[int] = LatestSlot()
        slot.put(1, discontinuity=True)
        slot.put(2)
        item = slot.take(0.0)
        assert item is not None and (item.value, item.discontinuity) == (2, True)
        slot.put(3)
        item = slot.take(0.0)
        assert item is not None and item.discontinuity is False

    def test_close_wakes_a_waiting_taker(self) -> None:
        """A worker blocked in take() returns at once when the slot is closed."""
        slot: LatestSlot[int] = LatestSlot()
        result: list[object] = []
        taker = threading.Thread(target=lambda: result.append(slot.take(30.0)))
        taker.start()
        slot.close()
        taker.join(2.0)
        assert not taker.is_alive()
        assert result == [None]


poses = st.builds(
    Pose2,
    st.floats(-5, 5),
    st.floats(-5, 5),
    st.floats(-math.pi, math.pi),
)


class TestMount:
    @given(mount=poses, laser=poses)
    def test_laser_and_robot_poses_are_inverse(self, mount: Pose2, laser: Pose2) -> None:
        """laser_pose(robot_pose(L)) == L for any mount."""
        transform = MountTransform(mount)
        back = transform.laser_pose(transform.robot_pose(laser))
        assert back.x_m == pytest.approx(laser.x_m, abs=1e-9)
        assert back.y_m == pytest.approx(laser.y_m, abs=1e-9)
        assert math.cos(back.theta_rad - laser.theta_rad) == pytest.approx(1.0)

    def test_first_pose_is_the_odom_origin(self) -> None:
        """The laser at odom' identity puts the robot at odom identity, whatever the mount."""
        robot = MountTransform(Pose2(0.3, -0.1, 2.0)).robot_pose(Pose2())
        assert (robot.x_m, robot.y_m, robot.theta_rad) == pytest.approx((0, 0, 0), abs=1e-12)

    def test_a_turning_robot_with_a_forward_laser(self) -> None:
        """A laser 0.5 m ahead of the axle that sees a pure turn of 90° means the robot only turned.

        The laser moves on a circle of radius 0.5 m: in odom' it ends at (-0.5, 0.5) relative to
        its start after a +90° turn about the axle; the robot must not have moved.
        """
        transform = MountTransform(Pose2(0.5, 0.0, 0.0))
        laser = Pose2(-0.5, 0.5, math.pi / 2)
        robot = transform.robot_pose(laser)
        assert (robot.x_m, robot.y_m, robot.theta_rad) == pytest.approx((0, 0, math.pi / 2))
        # its velocity: the laser moves sideways at ω·0.5 while the robot only turns
        assert transform.robot_velocity((0.0, 0.5, 1.0)) == pytest.approx((0.0, 0.0, 1.0))

    def test_covariance_is_propagated_and_stays_symmetric(self) -> None:
        """A yaw-only uncertainty becomes position uncertainty through the lever arm."""
        transform = MountTransform(Pose2(0.5, 0.0, 0.0))
        cov = np.diag([0.0, 0.0, 0.01])
        out = transform.robot_covariance(Pose2(), cov)
        assert np.allclose(out, out.T)
        assert out[2, 2] == pytest.approx(0.01)
        assert out[1, 1] == pytest.approx(0.01 * 0.5**2)  # lever 0.5 m along x → y variance
