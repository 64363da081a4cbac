"""What the estimator found in one scan: its points, lines, corners, the reference it matched
against and the pose change. Shared by `lidarloc plot scan` and the MCAP recordings.

The estimator is pure and returns only the pose and the corners (`PoseEstimate`); its lines stay
inside. To show the very lines it fitted (deskewed as it deskewed them), `FeatureTap` wraps the
robust estimator's feature extraction while it is active and keeps the last `Features`. The
paper mode's lines are computed again from its public steps (`group_points`, `fit_lines`): it
neither deskews nor keeps state beyond the previous scan's intersections, so that is exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np

from estimator import Estimator, Mode, make_estimator
from estimator.features import Features
from estimator.odometry import OdometryTrack
from estimator.scan import MAX_PLAUSIBLE_RANGE_M, BoolArray, FloatArray, Scan
from estimator.types import Pose2, PoseEstimate


@dataclass(frozen=True, slots=True, eq=False)
class Found:
    """One scan as the estimator saw it. Laser frame of this scan unless a name says otherwise.

    Attributes:
        index: the scan's number in its source (0 = first).
        stamp_ns: the scan's stamp.
        mode: the estimator mode.
        points_xy: (n, 2) the points the estimator used (robust: deskewed).
        segments: (k, 2, 2) each fitted line's two end points.
        corners: (m, 3) x, y, angle between the two lines (rad).
        matched: (m,) the corner was matched with the reference.
        pairs: (p, 2, 2) matched corners: (this scan's, the reference's) moved into this scan's
            frame by the estimated pose change; their gap is the match's residual.
        ref_segments: (j, 2, 2) the reference's lines moved into this scan's frame.
        ref_corners: (r, 2) the reference's corners moved into this scan's frame.
        ref_label: what the reference is ("keyframe" or "previous scan").
        pose: the laser's pose in odom after the scan.
        previous: the laser's pose in odom before it (after the previous scan).
        updated: the scan was used (False: the pose is predicted only).
    """

    index: int
    stamp_ns: int
    mode: str
    points_xy: FloatArray
    segments: FloatArray
    corners: FloatArray
    matched: BoolArray
    pairs: FloatArray
    ref_segments: FloatArray
    ref_corners: FloatArray
    ref_label: str
    pose: Pose2
    previous: Pose2
    updated: bool

    @property
    def step(self) -> Pose2:
        """The pose change over this scan, in the previous laser frame."""
        return self.previous.between(self.pose)


# The name `estimator.robust` calls its feature extraction by (imported from features.py).
_TAPPED = "extract"


class FeatureTap:
    """While active (a context manager), keeps the `Features` each robust-estimator update
    extracted: `take()` returns the last since the previous `take()`.

    It replaces `estimator.robust.extract` for the process while active (the estimator calls it
    once per usable scan); one tap at a time.
    """

    def __init__(self) -> None:
        self._last: Features | None = None
        self._original: Any = None

    def __enter__(self) -> FeatureTap:
        import estimator.robust as robust

        original = getattr(robust, _TAPPED)
        if self._original is not None or getattr(original, "_lidarloc_tap", False):
            raise RuntimeError("a FeatureTap is already active")
        self._original = original

        def tapped(*args: Any, **kwargs: Any) -> Features:
            features: Features = original(*args, **kwargs)
            self._last = features
            return features

        tapped._lidarloc_tap = True  # type: ignore[attr-defined]
        setattr(robust, _TAPPED, tapped)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        import estimator.robust as robust

        if self._original is not None:
            setattr(robust, _TAPPED, self._original)
            self._original = None

    def take(self) -> Features | None:
        last, self._last = self._last, None
        return last


def valid_points(scan: Scan) -> FloatArray:
    """The scan's usable points as the estimators filter them (before any deskew)."""
    with np.errstate(invalid="ignore"):
        ok = (
            scan.valid
            & np.isfinite(scan.ranges_m)
            & np.isfinite(scan.angles_rad)
            & (scan.ranges_m > 0.0)
            & (scan.ranges_m < min(scan.max_range_m, MAX_PLAUSIBLE_RANGE_M))
        )
    r, a = scan.ranges_m[ok], scan.angles_rad[ok]
    return np.column_stack((r * np.cos(a), r * np.sin(a)))


def robust_segments(features: Features | None) -> FloatArray:
    """(k, 2, 2) end points of the robust estimator's lines."""
    if features is None or len(features.lines) == 0:
        return np.zeros((0, 2, 2))
    return np.stack((features.lines.first_xy, features.lines.last_xy), axis=1)


def paper_segments(xy: FloatArray) -> FloatArray:
    """(k, 2, 2) the paper mode's lines y = a + b·x over their groups' x extent, in fit order."""
    from estimator.paper import PaperParams, fit_lines, group_points

    prm = PaperParams()
    if xy.shape[0] == 0:
        return np.zeros((0, 2, 2))
    labels = group_points(xy, prm.split_angle_rad)
    lines = fit_lines(xy, labels, prm.min_group_points, prm.vertical_var_m2)
    # The groups fit_lines kept, in order (its own rule: enough points, not vertical).
    n = np.bincount(labels).astype(np.float64)
    sx = np.bincount(labels, weights=xy[:, 0])
    sxx = np.bincount(labels, weights=xy[:, 0] ** 2)
    big = n >= prm.min_group_points
    kept = np.flatnonzero(big & ~(big & (n * sxx - sx * sx <= prm.vertical_var_m2 * n * n)))
    out = np.zeros((kept.size, 2, 2))
    for k, group in enumerate(kept.tolist()):
        x = xy[labels == group, 0]
        x0, x1 = float(x.min()), float(x.max())
        a, b = float(lines.a[k]), float(lines.b[k])
        out[k] = ((x0, a + b * x0), (x1, a + b * x1))
    return out


def corners_of(estimate: PoseEstimate) -> tuple[FloatArray, BoolArray]:
    """(m, 3) x, y, angle and (m,) matched flags of the estimate's corners."""
    c = estimate.corners
    xyz = np.array([(k.x_m, k.y_m, k.angle_rad) for k in c], dtype=np.float64).reshape(-1, 3)
    return xyz, np.array([k.matched for k in c], dtype=bool)


class Replay:
    """Runs an estimator scan by scan and says what it found in each (see `Found`).

    Args:
        mode: the estimator mode.
    """

    def __init__(self, mode: Mode = "robust") -> None:
        self.mode = mode
        self.estimator: Estimator = make_estimator(mode)
        self._tap = FeatureTap()
        self._pose = Pose2()
        self._index = 0
        self._previous_corners = np.zeros((0, 2))  # paper: the previous scan's intersections

    def __enter__(self) -> Replay:
        if self.mode == "robust":
            self._tap.__enter__()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._tap.__exit__(exc_type, exc, tb)

    def step(
        self, scan: Scan, odometry: OdometryTrack | None = None, *, detail: bool = True
    ) -> Found | None:
        """Feed the next scan; with `detail`, what the estimator found in it (else None: the
        cheap way through the scans before the one to show)."""
        reference = self._reference() if detail else None
        estimate = self.estimator.update(scan, odometry)
        self.estimator.finish()
        previous, self._pose = self._pose, estimate.pose
        index, self._index = self._index, self._index + 1
        features = self._tap.take() if self.mode == "robust" else None
        corners, matched = corners_of(estimate)
        if self.mode == "paper":
            previous_corners, self._previous_corners = self._previous_corners, corners[:, :2]
        if not detail:
            return None
        if self.mode == "robust":
            xy = features.xy if features is not None else valid_points(scan)
            segments = robust_segments(features)
            ref_pose, ref_segments, ref_corners = reference or (
                previous,
                np.zeros((0, 2, 2)),
                np.zeros((0, 2)),
            )
            label = "keyframe"
        else:
            xy = valid_points(scan)
            segments = paper_segments(xy)
            ref_pose, ref_segments, ref_corners = previous, np.zeros((0, 2, 2)), previous_corners
            label = "previous scan"
        # The reference moved into this scan's frame by the estimated pose.
        to_here = estimate.pose.between(ref_pose)
        ref_segments = _apply(to_here, ref_segments.reshape(-1, 2)).reshape(-1, 2, 2)
        ref_corners = _apply(to_here, ref_corners)
        pairs = _pairs(corners[matched, :2], ref_corners)
        return Found(
            index=index,
            stamp_ns=scan.stamp_ns,
            mode=self.mode,
            points_xy=xy,
            segments=segments,
            corners=corners,
            matched=matched,
            pairs=pairs,
            ref_segments=ref_segments,
            ref_corners=ref_corners,
            ref_label=label,
            pose=estimate.pose,
            previous=previous,
            updated=estimate.updated,
        )

    def _reference(self) -> tuple[Pose2, FloatArray, FloatArray] | None:
        """The robust estimator's keyframe before this update: its pose, lines and corners (its
        own frame). Read from the estimator's private state: nothing public exposes it."""
        kf = getattr(self.estimator, "_keyframe", None)
        if kf is None:
            return None
        feats: Features = kf.features
        return kf.pose, robust_segments(feats), np.asarray(feats.corners.xy).reshape(-1, 2)


def _apply(pose: Pose2, xy: FloatArray) -> FloatArray:
    """Points given in `pose`'s frame, in its parent frame."""
    if xy.shape[0] == 0:
        return np.zeros((0, 2))
    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    return np.column_stack(
        (pose.x_m + c * xy[:, 0] - s * xy[:, 1], pose.y_m + s * xy[:, 0] + c * xy[:, 1])
    )


def _pairs(cur: FloatArray, ref: FloatArray) -> FloatArray:
    """(p, 2, 2): each matched corner with its nearest reference corner (both in this frame)."""
    if cur.shape[0] == 0 or ref.shape[0] == 0:
        return np.zeros((0, 2, 2))
    d2 = np.sum((cur[:, None, :] - ref[None, :, :]) ** 2, axis=2)
    return np.stack((cur, ref[np.argmin(d2, axis=1)]), axis=1)


__all__ = [
    "FeatureTap",
    "Found",
    "Replay",
    "corners_of",
    "paper_segments",
    "robust_segments",
    "valid_points",
]
