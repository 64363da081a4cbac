"""Pure pose estimation from 2D lidar scans: segments → lines → corners → matches → pose.

numpy only and no I/O: `estimator/` imports neither serial, zenoh nor structlog (a test checks it);
its hot loops are kernels on arrays (`estimator/kernels/`), compiled by numba where it is installed.
`make_estimator(mode)` picks the strategy: "robust" (the default) or "paper" (the published
method, kept faithful so the gain of the robust mode can be measured against it).
"""

from __future__ import annotations

from typing import Literal, Protocol

from estimator.odometry import OdometryLimits, OdometryNoise, OdometryTrack
from estimator.scan import Scan
from estimator.types import Corner, Pose2, PoseEstimate, wrap_angle

Mode = Literal["robust", "paper"]
MODES: tuple[Mode, ...] = ("robust", "paper")


class Estimator(Protocol):
    """A scan-to-pose odometry. One instance follows one sensor; it is not thread-safe."""

    def update(self, scan: Scan, odometry: OdometryTrack | None = None) -> PoseEstimate:
        """Take the next scan (in acquisition order) and return the pose after it.

        `odometry`, the robot's wheel odometry up to (at least) the scan's stamp, is fused
        where it covers the scan's time; without it the estimator carries on alone.
        """
        ...

    def reset(self, pose: Pose2 = Pose2()) -> None:  # noqa: B008 (Pose2 is frozen)
        """Forget the past and continue from `pose` (laser in odom) at the next scan."""
        ...

    def finish(self) -> None:
        """Do now the work the last update left for the next one (a new keyframe's index), so
        that a caller can publish the pose first. Optional: `update` does it when it is not."""
        ...


def make_estimator(mode: Mode = "robust") -> Estimator:
    """The estimator for `mode`, with the one set of parameters that serves every log."""
    if mode == "robust":
        from estimator.robust import RobustEstimator

        return RobustEstimator()
    if mode == "paper":
        from estimator.paper import PaperEstimator

        return PaperEstimator()
    raise ValueError(f"unknown estimator mode {mode!r}; expected one of {', '.join(MODES)}")


__all__ = [
    "MODES",
    "Corner",
    "Estimator",
    "Mode",
    "OdometryLimits",
    "OdometryNoise",
    "OdometryTrack",
    "Pose2",
    "PoseEstimate",
    "Scan",
    "make_estimator",
    "wrap_angle",
]
