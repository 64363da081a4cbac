"""One scan's geometric features: segments → TLS lines → corners."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator import kernels
from estimator.corners import Corners, find_corners
from estimator.line_index import LineIndex
from estimator.lines import Lines, fit_lines
from estimator.params import CornerParams, SegmentParams
from estimator.scan import FloatArray
from estimator.segments import IntArray

# Neighbouring lines may be this many points apart (the split point, a dropped short run).
MAX_POINTS_BETWEEN = 2


@dataclass(frozen=True, slots=True, eq=False)
class Features:
    """What a scan contributes as a reference and as a query.

    Attributes:
        xy: (n, 2) points in the laser frame, in the (possibly rolled) beam order of `lines`.
        lines: straight segments, in point order.
        corners: corners between neighbouring lines.
        spacing_rad: the beam spacing.
        shift: how far the input points were rolled to give `xy` (a full-turn scan starts at a
            range break).
        neighbours: the (first, second) line indices tried as corners.
    """

    xy: FloatArray
    lines: Lines
    corners: Corners
    spacing_rad: float
    shift: int
    neighbours: tuple[IntArray, IntArray]

    def index(self, params: SegmentParams) -> LineIndex:
        """The points binned by bearing, for projective association (built for keyframes only:
        it costs as much as the rest of the extraction); `params` sets its clutter points."""
        return LineIndex.build(self.xy, self.lines, self.spacing_rad, params)


def extract(
    xy: FloatArray,
    angles_rad: FloatArray,
    spacing_rad: float,
    segments: SegmentParams,
    corners: CornerParams,
    range_sigma_m: float,
) -> Features:
    """Segment, fit and intersect one scan's points.

    A full-turn scan is rolled to start at a range break, so that a wall across the seam
    between the last and the first beam is one segment. The steps (`is_ring`, `break_before`,
    `seam_shift`, `split`, `fit_lines`, the lines kept, the neighbours, `find_corners`) run as one
    kernel (`estimator.kernels`).

    Args:
        xy: (n, 2) valid points in acquisition order.
        angles_rad: (n,) their beam angles.
        spacing_rad: the beam spacing.
        segments, corners: the segmentation's and the corners' parameters.
        range_sigma_m: the range noise (breakpoint test, floor of the lines' noise).
    """
    xy, shift, fit, start, stop, first, second, found = kernels.active().extract(
        np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2),
        np.ascontiguousarray(angles_rad, dtype=np.float64),
        float(segments.breakpoint_lambda_rad),
        float(range_sigma_m),
        float(segments.split_tol_m),
        float(segments.split_tol_per_m),
        int(segments.min_points),
        float(segments.min_length_m),
        MAX_POINTS_BETWEEN,
        float(corners.min_angle_rad),
        float(corners.max_gap_m),
        float(corners.sigma_floor_m),
    )
    return Features(
        xy,
        Lines(fit[0], fit[1], fit[2], fit[3], fit[4], fit[5], start, stop),
        Corners(*found),
        spacing_rad,
        int(shift),
        (first, second),
    )


def refit(
    features: Features, xy: FloatArray, corners: CornerParams, range_sigma_m: float
) -> Features:
    """The features of the same scan with its points moved a little (deskewed again): the
    segmentation is kept, the lines and corners are fitted afresh to the points `xy` (in the
    input order that `features` was extracted from)."""
    if features.shift:
        xy = np.roll(xy, -features.shift, axis=0)
    old = features.lines
    lines = fit_lines(xy, old.start, old.stop, range_sigma_m)
    found = _corners(lines, *features.neighbours, corners)
    return Features(xy, lines, found, features.spacing_rad, features.shift, features.neighbours)


def _corners(lines: Lines, first: IntArray, second: IntArray, params: CornerParams) -> Corners:
    return find_corners(
        lines, first, second, params.min_angle_rad, params.max_gap_m, params.sigma_floor_m
    )
