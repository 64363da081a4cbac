"""Pure pose estimation from 2D lidar scans: segments → lines → corners → matches → pose.

numpy only and no I/O: `estimator/` imports neither serial, zenoh nor structlog (a test checks it).
`make_estimator(mode)` picks the strategy: "robust" (the default) or "paper" (the published
method, kept faithful so the gain of the robust mode can be measured against it).
"""

from __future__ import annotations

from typing import Literal, Protocol

from estimator.scan import Scan
from estimator.types import Corner, Pose2, PoseEstimate, wrap_angle

Mode = Literal["robust", "paper"]
MODES: tuple[Mode, ...] = ("robust", "paper")


class Estimator(Protocol):
    """A scan-to-pose odometry. One instance follows one sensor; it is not thread-safe."""

    def update(self, scan: Scan, motion_prior: Pose2 | None = None) -> PoseEstimate:
        """Take the next scan (in acquisition order) and return the pose after it.

        `motion_prior` is the motion since the previous scan (in the previous laser frame) from
        another source, such as wheel odometry; it replaces the estimator's own prediction.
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
    "Pose2",
    "PoseEstimate",
    "Scan",
    "make_estimator",
    "wrap_angle",
]
