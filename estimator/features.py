"""One scan's geometric features: segments → TLS lines → corners."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator.corners import Corners, find_corners
from estimator.line_index import LineIndex
from estimator.lines import Lines, fit_lines
from estimator.params import RobustParams
from estimator.scan import FloatArray
from estimator.segments import IntArray, break_before, is_ring, seam_shift, split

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

    def index(self, params: RobustParams) -> LineIndex:
        """The points binned by bearing, for projective association (built for keyframes only:
        it costs as much as the rest of the extraction)."""
        return LineIndex.build(
            self.xy,
            self.lines,
            self.spacing_rad,
            params.clutter_max_gap_m,
            params.clutter_normal_radius_m,
            params.clutter_planarity,
        )


def extract(
    xy: FloatArray, angles_rad: FloatArray, spacing_rad: float, params: RobustParams
) -> Features:
    """Segment, fit and intersect one scan's points.

    A full-turn scan is rolled to start at a range break, so that a wall across the seam
    between the last and the first beam is one segment.

    Args:
        xy: (n, 2) valid points in acquisition order.
        angles_rad: (n,) their beam angles.
        spacing_rad: the beam spacing.
        params: the estimator's parameters.
    """
    ring = is_ring(angles_rad)
    breaks = break_before(
        xy, angles_rad, params.breakpoint_lambda_rad, params.range_sigma_m, ring=ring
    )
    closed = False  # a ring with no break at its (rolled) start: last and first lines meet
    shift = 0
    if ring:
        shift = seam_shift(xy, breaks)
        if shift:
            xy = np.roll(xy, -shift, axis=0)
            breaks = np.roll(breaks, -shift)
        closed = not breaks[0]
        breaks[0] = True
    cluster_start = np.flatnonzero(breaks)
    cluster_stop = np.append(cluster_start[1:], xy.shape[0])
    start, stop = split(
        xy,
        cluster_start,
        cluster_stop,
        params.split_tol_m,
        params.split_tol_per_m,
        params.segment_min_points,
    )
    lines = fit_lines(xy, start, stop, params.range_sigma_m)
    keep = (lines.length_m >= params.segment_min_length_m) & (lines.sigma_m <= params.split_tol_m)
    lines = lines.select(keep)
    # Corner candidates: consecutive lines of one cluster, at most two points apart.
    cluster_id = np.cumsum(breaks) - 1
    first, second = np.arange(len(lines) - 1), np.arange(1, len(lines))
    same_cluster = cluster_id[lines.start[1:]] == cluster_id[lines.stop[:-1] - 1]
    same_cluster &= lines.start[1:] - lines.stop[:-1] <= MAX_POINTS_BETWEEN
    first, second = first[same_cluster], second[same_cluster]
    n = xy.shape[0]
    if closed and len(lines) > 2 and lines.start[0] + n - lines.stop[-1] <= MAX_POINTS_BETWEEN:
        first, second = np.append(first, len(lines) - 1), np.append(second, 0)
    corners = _corners(lines, first, second, params)
    return Features(xy, lines, corners, spacing_rad, shift, (first, second))


def refit(features: Features, xy: FloatArray, params: RobustParams) -> Features:
    """The features of the same scan with its points moved a little (deskewed again): the
    segmentation is kept, the lines and corners are fitted afresh to the points `xy` (in the
    input order that `features` was extracted from)."""
    if features.shift:
        xy = np.roll(xy, -features.shift, axis=0)
    old = features.lines
    lines = fit_lines(xy, old.start, old.stop, params.range_sigma_m)
    corners = _corners(lines, *features.neighbours, params)
    return Features(xy, lines, corners, features.spacing_rad, features.shift, features.neighbours)


def _corners(lines: Lines, first: IntArray, second: IntArray, params: RobustParams) -> Corners:
    return find_corners(
        lines,
        first,
        second,
        params.corner_min_angle_rad,
        params.corner_max_gap_m,
        params.corner_sigma_floor_m,
    )
