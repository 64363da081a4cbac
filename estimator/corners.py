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
    det = c1 * s2 - s1 * c2
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (rho1_m * s2 - rho2_m * s1) / det
        y = (c1 * rho2_m - c2 * rho1_m) / det
    return np.column_stack((x, y))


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
    r1, r2 = lines.rho_m[first], lines.rho_m[second]
    angle = np.arccos(np.minimum(np.abs(np.cos(a1 - a2)), 1.0))
    if not (angle >= min_angle_rad).any():
        return Corners.empty()
    xy = intersect(a1, r1, a2, r2)
    with np.errstate(invalid="ignore"):
        gap1 = np.hypot(*(xy - lines.last_xy[first]).T)
        gap2 = np.hypot(*(xy - lines.first_xy[second]).T)
        ok = (angle >= min_angle_rad) & (gap1 <= max_gap_m) & (gap2 <= max_gap_m)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return Corners.empty()
    xy = xy[idx]
    a = np.column_stack((a1[idx], a2[idx]))
    # p = A⁻¹ρ with rows n_i; δp = A⁻¹ [δρ_i − (d_i·p) δα_i], d_i = (−sin α_i, cos α_i).
    rows = np.stack((np.cos(a), np.sin(a)), axis=-1)  # (m, 2 lines, 2)
    a_inv = np.linalg.inv(rows)
    d_dot_p = -np.sin(a) * xy[:, None, 0] + np.cos(a) * xy[:, None, 1]  # (m, 2)
    cov = np.zeros((idx.size, 2, 2))
    for j, line_idx in enumerate((first[idx], second[idx])):
        g = np.stack((-d_dot_p[:, j], np.ones(idx.size)), axis=-1)  # ∂(ρ − d·p α)/∂(α, ρ)
        var = np.einsum("mi,mij,mj->m", g, lines.cov[line_idx], g)
        col = a_inv[:, :, j]
        cov += var[:, None, None] * col[:, :, None] * col[:, None, :]
    cov += sigma_floor_m**2 * np.eye(2)
    return Corners(xy, cov, angle[idx], a)
