"""Corners: where two neighbouring lines of one surface really meet.

Only consecutive segments of the same cluster (no range break between them) are candidates,
so an occluding edge in front of a far wall is never a corner. The lines must cross at a
real angle and the crossing must lie near both segments' adjacent ends: virtual
intersections of distant or near-parallel lines are rejected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator import kernels
from estimator.lines import Lines
from estimator.scan import FloatArray
from estimator.segments import IntArray


@dataclass(frozen=True, slots=True, eq=False)
class Corners:
    """Corners of one scan, laser frame.

    Attributes:
        xy: (m, 2) positions.
        cov: (m, 2, 2) position covariance, propagated from the two lines.
        angle_rad: (m,) the acute angle between the two lines, in (0, π/2].
        alpha_rad: (m, 2) normal angles of the two lines (first in scan order, then second).
    """

    xy: FloatArray
    cov: FloatArray
    angle_rad: FloatArray
    alpha_rad: FloatArray

    def __len__(self) -> int:
        return int(self.xy.shape[0])

    @staticmethod
    def empty() -> Corners:
        return Corners(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0), np.zeros((0, 2)))


def intersect(
    alpha1_rad: FloatArray, rho1_m: FloatArray, alpha2_rad: FloatArray, rho2_m: FloatArray
) -> FloatArray:
    """Crossing points of line pairs in normal form (rows); parallel pairs give inf/NaN."""
    c1, s1, c2, s2 = np.cos(alpha1_rad), np.sin(alpha1_rad), np.cos(alpha2_rad), np.sin(alpha2_rad)
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = _crossing(c1, s1, rho1_m, c2, s2, rho2_m, 1.0 / (c1 * s2 - s1 * c2))
    return np.column_stack((x, y))


def _crossing(
    c1: FloatArray,
    s1: FloatArray,
    rho1_m: FloatArray,
    c2: FloatArray,
    s2: FloatArray,
    rho2_m: FloatArray,
    inv_det: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Where x·cos α + y·sin α = ρ holds for both lines (Cramer's rule, 1/det given)."""
    return kernels.numpy_kernels.crossing(c1, s1, rho1_m, c2, s2, rho2_m, inv_det)


def find_corners(
    lines: Lines,
    first: IntArray,
    second: IntArray,
    min_angle_rad: float,
    max_gap_m: float,
    sigma_floor_m: float,
) -> Corners:
    """Corners between consecutive lines.

    Args:
        lines: the scan's lines in point order.
        first, second: the candidate pairs: neighbouring lines of one cluster (no range break
            between them), `first` ending where `second` begins.
        min_angle_rad: smallest angle between the two lines.
        max_gap_m: the crossing must lie this close to the last point of line i and to the
            first point of line i+1.
        sigma_floor_m: added to the propagated position noise (model error at real corners).

    Returns:
        The corners found.
    """
    if first.size == 0:
        return Corners.empty()
    xy, cov, angle, alpha = kernels.active().find_corners(
        lines.alpha_rad,
        lines.rho_m,
        lines.cov,
        lines.first_xy,
        lines.last_xy,
        np.ascontiguousarray(first, dtype=np.intp),
        np.ascontiguousarray(second, dtype=np.intp),
        float(min_angle_rad),
        float(max_gap_m),
        float(sigma_floor_m),
    )
    return Corners(xy, cov, angle, alpha)
