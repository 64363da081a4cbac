"""The estimator's outputs: poses, corners and the per-scan estimate."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from estimator.scan import FloatArray


def wrap_angle(theta_rad: float) -> float:
    """Wrap an angle to (-π, π]."""
    wrapped = math.atan2(math.sin(theta_rad), math.cos(theta_rad))
    return math.pi if wrapped == -math.pi else wrapped


@dataclass(frozen=True, slots=True)
class Pose2:
    """A rigid 2D transform / pose: frame B in frame A (x, y in metres, theta in radians)."""

    x_m: float = 0.0
    y_m: float = 0.0
    theta_rad: float = 0.0

    def compose(self, other: Pose2) -> Pose2:
        """self ∘ other: `other` expressed in self's frame, brought to self's parent frame."""
        c, s = math.cos(self.theta_rad), math.sin(self.theta_rad)
        return Pose2(
            self.x_m + c * other.x_m - s * other.y_m,
            self.y_m + s * other.x_m + c * other.y_m,
            wrap_angle(self.theta_rad + other.theta_rad),
        )

    def inverse(self) -> Pose2:
        c, s = math.cos(self.theta_rad), math.sin(self.theta_rad)
        return Pose2(
            -(c * self.x_m + s * self.y_m),
            -(-s * self.x_m + c * self.y_m),
            wrap_angle(-self.theta_rad),
        )

    def between(self, other: Pose2) -> Pose2:
        """inv(self) ∘ other: `other` in the frame of `self` (written out: one pose built, not
        two, on the estimator's per-scan path)."""
        c, s = math.cos(self.theta_rad), math.sin(self.theta_rad)
        dx, dy = other.x_m - self.x_m, other.y_m - self.y_m
        return Pose2(
            c * dx + s * dy, -s * dx + c * dy, wrap_angle(other.theta_rad - self.theta_rad)
        )

    def is_finite(self) -> bool:
        return math.isfinite(self.x_m) and math.isfinite(self.y_m) and math.isfinite(self.theta_rad)


@dataclass(frozen=True, slots=True)
class Corner:
    """A corner: the intersection of two neighbouring lines, in the laser frame of its scan."""

    x_m: float
    y_m: float
    angle_rad: float  # the angle between the two lines, in (0, π/2]
    matched: bool = False


def _zero_cov() -> FloatArray:
    return np.zeros((3, 3))


@dataclass(frozen=True, slots=True, eq=False)
class PoseEstimate:
    """What the estimator says after one scan.

    `pose` is the laser frame in the odometry frame (the laser frame at the first scan, or at the
    last `reset`). Every number here is finite: a scan that could not be used leaves the pose
    where the motion model puts it, with `updated` False and an inflated covariance.

    Attributes:
        stamp_ns: the scan's stamp.
        pose: laser in odom.
        velocity: (vx m/s, vy m/s, ω rad/s) of the laser, in the laser frame.
        covariance: 3×3 covariance of (x, y, theta) of `pose`'s latest increment, in odom axes.
        corners_seen: corners found in this scan.
        corners_matched: corners associated with the reference.
        residual_m: RMS residual of the final solve, metres.
        degenerate: some direction of the motion was unconstrained by the geometry.
        updated: the scan was used; False means the pose is predicted only.
        corners: the corners of this scan, laser frame, with match flags.
        compute_s: the estimator's own time for this scan.
        odometry_fused: wheel odometry entered this scan's solve.
        lidar_rejected: the lidar disagreed with the odometry beyond both uncertainties (a
            wrong minimum, an aliased rack, a person filling the view): the odometry carried
            the pose.
        lines: (k, 4) the lines extracted from this scan, laser frame: end points x1, y1, x2,
            y2 (m); the corners are their intersections. Empty where a mode does not say.
    """

    stamp_ns: int
    pose: Pose2
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    covariance: FloatArray = field(default_factory=_zero_cov)
    corners_seen: int = 0
    corners_matched: int = 0
    residual_m: float = 0.0
    degenerate: bool = False
    updated: bool = True
    corners: tuple[Corner, ...] = ()
    compute_s: float = 0.0
    odometry_fused: bool = False
    lidar_rejected: bool = False
    lines: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
