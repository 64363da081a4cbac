"""Corners: where two neighbouring lines of one surface really meet.

Only consecutive segments of the same cluster (no range break between them) are candidates,
so an occluding edge in front of a far wall is never a corner. The lines must cross at a
real angle and the crossing must lie near both segments' adjacent ends: virtual
intersections of distant or near-parallel lines are rejected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    return (rho1_m * s2 - rho2_m * s1) * inv_det, (c1 * rho2_m - c2 * rho1_m) * inv_det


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
    a1, a2 = lines.alpha_rad[first], lines.alpha_rad[second]
    c1, s1, c2, s2 = np.cos(a1), np.sin(a1), np.cos(a2), np.sin(a2)
    # |sin| of the angle between the normals is the determinant of the 2×2 system.
    det = c1 * s2 - s1 * c2
    angle = np.arcsin(np.minimum(np.abs(det), 1.0))
    ok = angle >= min_angle_rad
    if not ok.any():
        return Corners.empty()
    r1, r2 = lines.rho_m[first], lines.rho_m[second]
    inv_det = 1.0 / np.where(ok, det, 1.0)  # near-parallel pairs are already rejected
    x, y = _crossing(c1, s1, r1, c2, s2, r2, inv_det)
    last, nxt = lines.last_xy[first], lines.first_xy[second]
    ok &= np.hypot(x - last[:, 0], y - last[:, 1]) <= max_gap_m
    ok &= np.hypot(x - nxt[:, 0], y - nxt[:, 1]) <= max_gap_m
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return Corners.empty()
    x, y, inv_det = x[idx], y[idx], inv_det[idx]
    c1, s1, c2, s2 = c1[idx], s1[idx], c2[idx], s2[idx]
    xy = np.column_stack((x, y))
    a = np.column_stack((a1[idx], a2[idx]))
    # p = A⁻¹ρ with rows n_i; δp = A⁻¹ [δρ_i − (d_i·p) δα_i], d_i = (−sin α_i, cos α_i).
    # A⁻¹ = [[s2, −s1], [−c2, c1]] / det: column j maps line j's perturbation to the corner.
    cov = np.zeros((idx.size, 2, 2))
    for col_x, col_y, line_idx, d_dot_p in (
        (s2 * inv_det, -c2 * inv_det, first[idx], c1 * y - s1 * x),
        (-s1 * inv_det, c1 * inv_det, second[idx], c2 * y - s2 * x),
    ):
        # var(δρ − (d·p) δα) from the line's (α, ρ) covariance.
        lc = lines.cov[line_idx]
        var = d_dot_p * d_dot_p * lc[:, 0, 0] - 2.0 * d_dot_p * lc[:, 0, 1] + lc[:, 1, 1]
        cov[:, 0, 0] += var * col_x * col_x
        cov[:, 0, 1] += var * col_x * col_y
        cov[:, 1, 1] += var * col_y * col_y
    cov[:, 1, 0] = cov[:, 0, 1]
    cov[:, 0, 0] += sigma_floor_m**2
    cov[:, 1, 1] += sigma_floor_m**2
    angle = angle[idx]
    return Corners(xy, cov, angle, a)
