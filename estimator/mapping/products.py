"""The map an optimised run makes: the grid, and the vector layer of merged lines and corners.

Each keyframe's lines and corners are brought into the map frame by its optimised pose; the
same wall seen from many keyframes becomes one line (same direction and distance within the
graph's noise, overlapping along its length), the same corner one corner. Their covariances
are those of the information-weighted means, with a floor for the graph's own error (a mean
over a hundred sightings is not a tenth of a millimetre good). Corners seen only once (a
person's legs, a chair) are dropped.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from estimator.mapping.model import Map
from estimator.mapping.raster import rasterise, to_map_frame
from estimator.scan import FloatArray

if TYPE_CHECKING:
    from estimator.mapping.builder import Recorder, SlamResult

# Two sightings are one line within these ...
LINE_ALPHA_TOL_RAD = math.radians(3.0)
LINE_RHO_TOL_M = 0.06
# ... if their extents overlap or leave a gap of at most this.
LINE_GAP_M = 0.3
# Floors of a merged feature's uncertainty: the pose graph's error.
LINE_FLOOR_RHO_M = 0.01
LINE_FLOOR_ALPHA_RAD = math.radians(0.3)
CORNER_FLOOR_M = 0.01
# Two sightings are one corner within this distance and angle.
CORNER_MERGE_M = 0.15
CORNER_ANGLE_TOL_RAD = math.radians(10.0)
# A corner must be seen by this many keyframes to be kept.
CORNER_MIN_SIGHTINGS = 2


def make_map(slam: SlamResult, recorder: Recorder, resolution_m: float = 0.05) -> Map:
    """The map of an optimised run (see the module doc)."""
    poses = slam.keyframe_poses
    kfs = slam.keyframes
    points = tuple(np.ascontiguousarray(k.features.xy) for k in kfs)
    grid = rasterise(poses, points, resolution_m)
    lines, line_cov = merge_lines(
        [
            (p, k.features.lines.first_xy, k.features.lines.last_xy, k.features.lines.cov)
            for p, k in zip(poses, kfs, strict=True)
        ]
    )
    corners, corner_cov, corner_alpha = merge_corners(
        [
            (
                p,
                k.features.corners.xy,
                k.features.corners.cov,
                k.features.corners.angle_rad,
                k.features.corners.alpha_rad,
            )
            for p, k in zip(poses, kfs, strict=True)
        ]
    )
    return Map(
        grid=grid,
        lines=lines,
        line_cov=line_cov,
        corners=corners,
        corner_cov=corner_cov,
        keyframes=poses.copy(),
        keyframe_stamps_ns=np.array([k.stamp_ns for k in kfs], dtype=np.int64),
        keyframe_points=points,
        corner_alpha_rad=corner_alpha,
    )


def merge_lines(
    sightings: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]],
) -> tuple[FloatArray, FloatArray]:
    """Lines seen from keyframes — (pose, first_xy, last_xy, cov of (α, ρ)) each, laser frame
    — merged in the map frame: (n, 4) end points and (n, 2, 2) covariances of (ρ, α)."""
    segs, covs = [], []
    for pose, a, b, cov in sightings:
        if a.shape[0]:
            segs.append(np.column_stack((to_map_frame(pose, a), to_map_frame(pose, b))))
            # (α, ρ) → (ρ, α); a rotation and translation leave the covariance's shape alone
            # up to the lever of ρ, small against the floors below at indoor ranges.
            covs.append(cov[:, ::-1, ::-1])
    if not segs:
        return np.zeros((0, 4)), np.zeros((0, 2, 2))
    seg = np.concatenate(segs)
    cov = np.concatenate(covs)
    length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    order = np.argsort(-length, kind="stable")
    # Merged lines as (α, ρ, s_lo, s_hi) with s along the direction, and their information.
    m_alpha: list[float] = []
    m_rho: list[float] = []
    m_lo: list[float] = []
    m_hi: list[float] = []
    m_info: list[FloatArray] = []
    m_sum: list[FloatArray] = []  # information-weighted sums of (ρ, α)
    for k in order.tolist():
        x1, y1, x2, y2 = seg[k].tolist()
        if length[k] <= 1e-6:
            continue
        alpha = math.atan2(x2 - x1, -(y2 - y1))  # the normal of the direction (dx, dy)
        rho = x1 * math.cos(alpha) + y1 * math.sin(alpha)
        if rho < 0:
            alpha, rho = alpha + math.pi, -rho
        alpha = math.remainder(alpha, math.tau)
        s1 = -x1 * math.sin(alpha) + y1 * math.cos(alpha)
        s2 = -x2 * math.sin(alpha) + y2 * math.cos(alpha)
        lo, hi = min(s1, s2), max(s1, s2)
        info = np.linalg.inv(cov[k] + np.diag([LINE_FLOOR_RHO_M**2, LINE_FLOOR_ALPHA_RAD**2]))
        found = -1
        if m_alpha:
            da = np.abs(np.remainder(np.array(m_alpha) - alpha + math.pi, math.tau) - math.pi)
            dr = np.abs(np.array(m_rho) - rho)
            gap = np.maximum(np.array(m_lo) - hi, lo - np.array(m_hi))
            near = np.flatnonzero(
                (da < LINE_ALPHA_TOL_RAD) & (dr < LINE_RHO_TOL_M) & (gap < LINE_GAP_M)
            )
            if near.size:
                found = int(near[np.argmin(dr[near])])
        if found < 0:
            m_alpha.append(alpha)
            m_rho.append(rho)
            m_lo.append(lo)
            m_hi.append(hi)
            m_info.append(info)
            m_sum.append(info @ np.array([rho, 0.0]))
            continue
        # α is accumulated as an offset from the merged line's own α (no wrap-around).
        a0 = m_alpha[found]
        d_alpha = math.remainder(alpha - a0, math.tau)
        m_info[found] = m_info[found] + info
        m_sum[found] = m_sum[found] + info @ np.array([rho, d_alpha])
        est = np.linalg.solve(m_info[found], m_sum[found])
        m_rho[found] = float(est[0])
        m_alpha[found] = math.remainder(a0 + float(est[1]), math.tau)
        # Keep sums relative to the new α.
        m_sum[found] = m_info[found] @ np.array([m_rho[found], 0.0])
        m_lo[found] = min(m_lo[found], lo)
        m_hi[found] = max(m_hi[found], hi)
    alpha_a = np.array(m_alpha)
    rho_a = np.array(m_rho)
    n = np.column_stack((np.cos(alpha_a), np.sin(alpha_a)))
    t = np.column_stack((-n[:, 1], n[:, 0]))
    p_lo = n * rho_a[:, None] + t * np.array(m_lo)[:, None]
    p_hi = n * rho_a[:, None] + t * np.array(m_hi)[:, None]
    cov_out = np.linalg.inv(np.array(m_info)) + np.diag(
        [LINE_FLOOR_RHO_M**2, LINE_FLOOR_ALPHA_RAD**2]
    )
    return np.column_stack((p_lo, p_hi)), cov_out


def merge_corners(
    sightings: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Corners seen from keyframes — (pose, xy, cov, angle, alpha (m, 2)) each, laser frame —
    merged in the map frame: (n, 3) x, y, angle; (n, 2, 2) covariances; (n, 2) the two lines'
    normal angles in the map frame."""
    xy_l, cov_l, ang_l, alpha_l = [], [], [], []
    for pose, xy, cov, ang, alpha in sightings:
        if xy.shape[0]:
            c, s = math.cos(float(pose[2])), math.sin(float(pose[2]))
            rot = np.array([[c, -s], [s, c]])
            xy_l.append(to_map_frame(pose, xy))
            cov_l.append(rot @ cov @ rot.T)
            ang_l.append(ang)
            alpha_l.append(np.remainder(alpha + float(pose[2]) + math.pi, math.tau) - math.pi)
    if not xy_l:
        return np.zeros((0, 3)), np.zeros((0, 2, 2)), np.zeros((0, 2))
    xy = np.concatenate(xy_l)
    cov = np.concatenate(cov_l) + np.eye(2) * 1e-8
    ang = np.concatenate(ang_l)
    alpha = np.concatenate(alpha_l)
    info = np.linalg.inv(cov)
    # Greedy clustering in a hash grid of the merge distance.
    cell = np.floor(xy / CORNER_MERGE_M).astype(np.int64)
    buckets: dict[tuple[int, int], list[int]] = {}
    label = np.full(xy.shape[0], -1)
    centres: list[tuple[float, float]] = []  # each cluster's first sighting
    c_ang: list[float] = []
    pts = xy.tolist()
    angles = ang.tolist()
    for k in range(xy.shape[0]):
        cx, cy = int(cell[k, 0]), int(cell[k, 1])
        best, best_d = -1, CORNER_MERGE_M
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for j in buckets.get((cx + dx, cy + dy), ()):
                    d = math.dist(pts[k], centres[j])
                    if d < best_d and abs(angles[k] - c_ang[j]) < CORNER_ANGLE_TOL_RAD:
                        best, best_d = j, d
        if best < 0:
            best = len(centres)
            centres.append((pts[k][0], pts[k][1]))
            c_ang.append(angles[k])
            buckets.setdefault((cx, cy), []).append(best)
        label[k] = best
    n = len(centres)
    first = np.full(n, -1)
    for k in range(xy.shape[0] - 1, -1, -1):
        first[label[k]] = k
    counts = np.bincount(label, minlength=n)
    info_sum = np.zeros((n, 2, 2))
    np.add.at(info_sum, label, info)
    vec_sum = np.zeros((n, 2))
    np.add.at(vec_sum, label, np.einsum("nij,nj->ni", info, xy))
    keep = counts >= CORNER_MIN_SIGHTINGS
    pos = np.linalg.solve(info_sum[keep], vec_sum[keep][:, :, None])[:, :, 0]
    cov_out = np.linalg.inv(info_sum[keep]) + np.eye(2) * CORNER_FLOOR_M**2
    sel = first[keep]
    return np.column_stack((pos, ang[sel])), cov_out, alpha[sel]
