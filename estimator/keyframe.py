"""The reference a scan is registered against: a keyframe, renewed after enough motion.

Matching every scan against the previous one composes one error per scan, and a robot that
stands still random-walks. Against a keyframe, a still robot gets the same answer every scan,
and errors compose only once per keyframe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from estimator.association import LineIndex
from estimator.features import Features
from estimator.params import RobustParams
from estimator.types import Pose2


@dataclass(frozen=True, slots=True, eq=False)
class Keyframe:
    """A scan kept as the reference.

    Attributes:
        pose: its laser frame in odom.
        features: its lines and corners.
        index: its points binned by bearing, for the point-to-line association.
        stamp_ns: its stamp.
    """

    pose: Pose2
    features: Features
    index: LineIndex
    stamp_ns: int

    @staticmethod
    def of(pose: Pose2, features: Features, stamp_ns: int, params: RobustParams) -> Keyframe:
        """The keyframe of a scan with `features` at `pose`."""
        return Keyframe(pose, features, features.index(params), stamp_ns)


def needs_new_keyframe(rel: Pose2, overlap: float, params: RobustParams) -> bool:
    """Whether the scan at `rel` (in the keyframe frame) should replace the keyframe.

    After `keyframe_dist_m` or `keyframe_angle_rad` of motion the shared view starts to
    shrink; a matched share below `keyframe_min_overlap` says so directly.
    """
    return (
        math.hypot(rel.x_m, rel.y_m) > params.keyframe_dist_m
        or abs(rel.theta_rad) > params.keyframe_angle_rad
        or overlap < params.keyframe_min_overlap
    )
