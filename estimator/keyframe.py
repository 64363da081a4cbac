"""The reference a scan is registered against: a keyframe, renewed after enough motion.

Matching every scan against the previous one composes one error per scan, and a robot that
stands still random-walks. Against a keyframe, a still robot gets the same answer every scan,
and errors compose only once per keyframe.
"""

from __future__ import annotations

import math

from estimator.features import Features
from estimator.line_index import LineIndex
from estimator.params import KeyframeParams, SegmentParams
from estimator.types import Pose2


class Keyframe:
    """A scan kept as the reference.

    Its point index is built on first use, so that the scan which becomes a keyframe can be
    published before that work is done (see `RobustEstimator.finish`).

    Attributes:
        pose: its laser frame in odom.
        features: its lines and corners.
        stamp_ns: its stamp.

    Args:
        params: the segmentation's parameters, for its index's clutter points.
    """

    __slots__ = ("_index", "_params", "features", "pose", "stamp_ns")

    def __init__(
        self, pose: Pose2, features: Features, stamp_ns: int, params: SegmentParams
    ) -> None:
        self.pose = pose
        self.features = features
        self.stamp_ns = stamp_ns
        self._params = params
        self._index: LineIndex | None = None

    @property
    def index(self) -> LineIndex:
        """Its points binned by bearing, for the point-to-line association."""
        if self._index is None:
            self._index = self.features.index(self._params)
        return self._index


def needs_new_keyframe(
    rel: Pose2, overlap: float, params: KeyframeParams, *, full_turn: bool = False
) -> bool:
    """Whether the scan at `rel` (in the keyframe frame) should replace the keyframe.

    After `params.dist_m` or `params.angle_rad` of motion the shared view starts to
    shrink; a matched share below `params.min_overlap` says so directly. A `full_turn` scan
    (a 360° lidar) sees the same scene at any heading, so turning alone renews nothing: in a
    spin at 1.2 rad/s a 10° rule would chain seven keyframes a second, each adding its error.
    """
    return (
        math.hypot(rel.x_m, rel.y_m) > params.dist_m
        or (not full_turn and abs(rel.theta_rad) > params.angle_rad)
        or overlap < params.min_overlap
    )
