"""From the estimator's laser frame to the robot: the mount transform.

The estimator tracks the laser in odom' (the laser frame at its first scan). With M the laser's
pose on the robot (`lidar.mount`), the robot in odom (the robot frame at the first scan) is

    T_odom_robot = M ∘ T_odom'_laser ∘ M⁻¹

and, the other way round, a commanded robot pose P becomes the laser pose M⁻¹ ∘ P ∘ M.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimator.scan import FloatArray
from estimator.types import Pose2

Velocity = tuple[float, float, float]  # vx m/s, vy m/s, ω rad/s in the body's own frame


@dataclass(frozen=True, slots=True)
class MountTransform:
    """Converts laser-frame estimates to robot-frame poses for one mount."""

    mount: Pose2

    @property
    def identity(self) -> bool:
        return self.mount == Pose2()

    def robot_pose(self, laser_in_odom: Pose2) -> Pose2:
        """The robot in odom for the laser at `laser_in_odom` (in odom')."""
        if self.identity:
            return laser_in_odom
        return self.mount.compose(laser_in_odom).compose(self.mount.inverse())

    def laser_pose(self, robot_in_odom: Pose2) -> Pose2:
        """The laser in odom' that puts the robot at `robot_in_odom`."""
        if self.identity:
            return robot_in_odom
        return self.mount.inverse().compose(robot_in_odom).compose(self.mount)

    def robot_velocity(self, laser_velocity: Velocity) -> Velocity:
        """Body velocity (vx, vy, ω) of the robot from the laser's, both in their own frames.

        Rigid body: v_laser = v_robot + ω × p_mount (in robot axes), so
        v_robot = R(yaw) v_laser − ω × p_mount.
        """
        vx_l, vy_l, omega = laser_velocity
        if self.identity:
            return (vx_l, vy_l, omega)
        c, s = math.cos(self.mount.theta_rad), math.sin(self.mount.theta_rad)
        vx = c * vx_l - s * vy_l + omega * self.mount.y_m
        vy = s * vx_l + c * vy_l - omega * self.mount.x_m
        return (vx, vy, omega)

    def robot_covariance(self, laser_in_odom: Pose2, cov_laser: FloatArray) -> FloatArray:
        """The (x, y, θ) covariance of the robot pose, first-order propagated: J Σ Jᵀ."""
        if self.identity:
            return cov_laser
        c_m, s_m = math.cos(self.mount.theta_rad), math.sin(self.mount.theta_rad)
        c_l, s_l = math.cos(laser_in_odom.theta_rad), math.sin(laser_in_odom.theta_rad)
        inv = self.mount.inverse()
        # d/dθ of R_L · inv.t, rotated into odom axes by R_M
        dx = -s_l * inv.x_m - c_l * inv.y_m
        dy = c_l * inv.x_m - s_l * inv.y_m
        jac = np.array(
            [
                [c_m, -s_m, c_m * dx - s_m * dy],
                [s_m, c_m, s_m * dx + c_m * dy],
                [0.0, 0.0, 1.0],
            ]
        )
        result: FloatArray = jac @ cov_laser @ jac.T
        return result
