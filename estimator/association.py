"""Data association: gated, consistency-checked corner matches, and projective point-to-line.

Corners are matched by nearest neighbour around their predicted position, then a RANSAC over
pairs keeps the largest rigidly consistent set, so one wrong match cannot spoil a pose. Points
are matched to the reference's lines through the reference's beams sorted by bearing: a point
moved into the reference frame looks up the beams at its bearing and takes the line of the
nearest one; no tree, one `searchsorted`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator.corners import Corners
from estimator.lines import Lines
from estimator.scan import FloatArray
from estimator.segments import IntArray
from estimator.solve import apply, rigid_from_two_pairs


def match_corners(
    cur: Corners, ref: Corners, x_pred: FloatArray, gate_m: float, angle_gate_rad: float
) -> tuple[IntArray, IntArray]:
    """Mutual nearest neighbours within `gate_m` of the prediction, with similar line angles.

    Args:
        cur: corners of the current scan.
        ref: corners of the reference.
        x_pred: predicted transform current → reference.
        gate_m: position gate.
        angle_gate_rad: the corner angle and both line directions (rotated by the
            prediction) must agree within this.

    Returns:
        Indices into `cur` and `ref` of the matched pairs.
    """
    empty = np.zeros(0, np.intp)
    if len(cur) == 0 or len(ref) == 0:
        return empty, empty
    p = apply(x_pred, cur.xy)
    d2 = np.sum((p[:, None, :] - ref.xy[None, :, :]) ** 2, axis=2)
    # Line directions are compared modulo π (a normal may flip with the side of the origin).
    da = cur.alpha_rad[:, None, :] + x_pred[2] - ref.alpha_rad[None, :, :]
    dir_ok = np.all(np.abs(np.sin(da)) < np.sin(angle_gate_rad), axis=2)
    shape_ok = np.abs(cur.angle_rad[:, None] - ref.angle_rad[None, :]) < angle_gate_rad
    d2 = np.where(dir_ok & shape_ok, d2, np.inf)
    best_ref = np.argmin(d2, axis=1)
    best_cur = np.argmin(d2, axis=0)
    i = np.arange(len(cur))
    ok = (best_cur[best_ref] == i) & (d2[i, best_ref] < gate_m * gate_m)
    return i[ok], best_ref[ok]


def consistent_pairs(src: FloatArray, dst: FloatArray, inlier_m: float) -> np.ndarray:
    """The largest set of pairs agreeing with one rigid transform (RANSAC over all pairs).

    Every two matches propose a transform; the proposal with the most inliers wins (ties: the
    smaller squared error). Exhaustive up to a few dozen matches, which is all a scan holds.

    Returns:
        A boolean inlier mask over the matches; all False with fewer than two matches.
    """
    m = src.shape[0]
    mask = np.zeros(m, dtype=bool)
    if m < 2:
        return mask
    ia, ib = np.triu_indices(m, k=1)
    # Pairs whose two chords differ in length cannot be the same rigid pair.
    len_s = np.hypot(*(src[ib] - src[ia]).T)
    len_d = np.hypot(*(dst[ib] - dst[ia]).T)
    good = (np.abs(len_s - len_d) < 2.0 * inlier_m) & (len_s > 2.0 * inlier_m)
    ia, ib = ia[good], ib[good]
    if ia.size == 0:
        return mask
    theta, t = rigid_from_two_pairs(src[ia], src[ib], dst[ia], dst[ib])
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    px = c * src[None, :, 0] - s * src[None, :, 1] + t[:, 0:1]
    py = s * src[None, :, 0] + c * src[None, :, 1] + t[:, 1:2]
    err2 = (px - dst[None, :, 0]) ** 2 + (py - dst[None, :, 1]) ** 2
    inl = err2 < inlier_m * inlier_m
    count = inl.sum(axis=1)
    score = count - np.sum(np.where(inl, err2, 0.0), axis=1) / (inlier_m * inlier_m * (m + 1))
    return np.asarray(inl[int(np.argmax(score))])


# Rows of `LineIndex.table`: one `take` brings a reference point's whole constraint. A point on
# a line constrains along the line's normal (n, ρ). A point on no line (clutter, door jambs,
# short edges: what pins a corridor's axis) constrains in both axes, as two "lines" through it:
# normal (1, 0) with ρ = x, and a second one, normal (0, 1) with ρ₂ = y and weight W2 = 1.
# An isolated point (a wall at grazing incidence, far away, beams metres apart) has no reliable
# counterpart in another scan and weighs nothing (W = 0): it would drag a corridor along.
COL_NX, COL_NY, COL_RHO, COL_RHO2, COL_W2, COL_W, COL_X, COL_Y = range(8)
N_COLS = 8


@dataclass(frozen=True, slots=True, eq=False)
class LineIndex:
    """A reference scan's points binned by bearing, for projective association.

    Attributes:
        bin_width_rad: width of a bearing bin (half the beam spacing).
        nearest: (n_bins,) the reference point nearest in bearing to each bin's centre, or the
            sentinel m where the nearest is more than two beam spacings away (a gap).
        table: (8, m + 1): per reference point, sorted by bearing, its constraint (rows
            `COL_*`, so that one `take` gathers each as a contiguous array): the normal
            (nx, ny) and ρ of its line, the second residual's ρ₂ and weight W2 (zero on a
            line), the point's weight W and its position; the last column is a sentinel of
            weight 0.
        lines: the reference's lines.
    """

    bin_width_rad: float
    nearest: IntArray
    table: FloatArray
    lines: Lines

    @staticmethod
    def build(xy: FloatArray, lines: Lines, spacing_rad: float, max_gap_m: float) -> LineIndex:
        """Index all points of `xy`, each with its line where it has one.

        Args:
            xy: (n, 2) the scan's points, in beam order.
            lines: its lines (point ranges into `xy`).
            spacing_rad: the beam spacing.
            max_gap_m: a point on no line counts only if a neighbour in beam order lies within
                this plus 2.5 beam spacings at its range (a surface seen at > ~25°).
        """
        n = xy.shape[0]
        x, y = xy[:, 0], xy[:, 1]
        table = np.zeros((n, N_COLS))
        gap = np.hypot(np.diff(x), np.diff(y))
        near = np.minimum(np.append(gap, np.inf), np.insert(gap, 0, np.inf))
        table[:, COL_W] = near < max_gap_m + 2.5 * spacing_rad * np.hypot(x, y)
        table[:, COL_X] = x
        table[:, COL_Y] = y
        # Points on no line: two axis-aligned constraints through the point itself.
        table[:, COL_NX] = 1.0
        table[:, COL_RHO] = x
        table[:, COL_RHO2] = y
        table[:, COL_W2] = 1.0
        if len(lines):
            length = lines.stop - lines.start
            line = np.repeat(np.arange(len(lines)), length)
            offsets = np.cumsum(length) - length
            idx = np.arange(int(length.sum())) - np.repeat(offsets - lines.start, length)
            table[idx, COL_NX] = np.cos(lines.alpha_rad)[line]
            table[idx, COL_NY] = np.sin(lines.alpha_rad)[line]
            table[idx, COL_RHO] = lines.rho_m[line]
            table[idx, COL_RHO2] = 0.0
            table[idx, COL_W2] = 0.0
            table[idx, COL_W] = 1.0
        bearing = np.arctan2(y, x)
        order = np.argsort(bearing)
        bearing, table = bearing[order], table[order]
        # Column n is a sentinel for bearings with no reference point: weight 0, far away.
        table = np.vstack((table, np.zeros(N_COLS)))
        table[n, COL_X] = table[n, COL_Y] = 1e9
        table = np.ascontiguousarray(table.T)
        if n < 2:
            return LineIndex(1.0, np.full(8, n, np.intp), table, lines)
        spacing = max(spacing_rad, 1e-4)
        width = 0.5 * spacing
        n_bins = int(np.ceil(2.0 * np.pi / width))
        centres = -np.pi + (np.arange(n_bins) + 0.5) * width
        # Bearings padded by one turn either side so that the ±π cut needs no special case.
        padded = np.concatenate((bearing - 2.0 * np.pi, bearing, bearing + 2.0 * np.pi))
        k = np.searchsorted(padded, centres)
        d_lo, d_hi = centres - padded[k - 1], padded[k] - centres
        nearest = np.where(d_lo <= d_hi, k - 1, k) % n
        nearest[np.minimum(d_lo, d_hi) > 2.0 * spacing] = n
        return LineIndex(width, nearest, table, lines)

    def lookup(self, x_m: FloatArray, y_m: FloatArray, *, nearest_of_three: bool) -> FloatArray:
        """The reference constraint seen at each point's bearing (reference frame).

        Args:
            x_m, y_m: the points, reference frame.
            nearest_of_three: take the nearest in space of the point at the bearing and its two
                neighbours (finer, for the last iterations), not just the one at the bearing.

        Returns:
            (8, n) columns of `table`; a point with no reference at its bearing gets the
            sentinel column, of weight 0.
        """
        b = np.arctan2(y_m, x_m)
        bins = ((b + np.pi) * (1.0 / self.bin_width_rad)).astype(np.intp) % self.nearest.shape[0]
        best = self.nearest[bins]
        if nearest_of_three:
            m = self.table.shape[1] - 1  # real points; column m is the sentinel
            xs, ys = self.table[COL_X], self.table[COL_Y]
            ref = best
            best_d2 = (xs[ref] - x_m) ** 2 + (ys[ref] - y_m) ** 2
            for k in (ref - 1, (ref + 1) % m):
                d2 = (xs[k] - x_m) ** 2 + (ys[k] - y_m) ** 2
                closer = d2 < best_d2
                best = np.where(closer, k, best)
                best_d2 = np.minimum(d2, best_d2)
        return np.asarray(self.table.take(best, axis=1))

    def __len__(self) -> int:
        return int(self.table.shape[1]) - 1


def rotation_from_lines(
    cur: Lines, ref: Lines, theta_pred_rad: float, window_rad: float, sigma_rad: float
) -> float:
    """The rotation that best aligns the two scans' line directions, near a prediction.

    Every (current, reference) line pair votes for the rotation turning one onto the other
    (directions modulo π, so a normal flipped by the side of the origin votes the same), with
    a Gaussian kernel and a weight of the product of the lines' lengths; the mode within
    ±`window_rad` of the prediction wins. It is what walls say about rotation regardless of
    translation, so a bad constant-velocity guess (a robot starting to turn) is corrected
    before the point-to-line refinement, whose basin is a few degrees wide.

    Returns:
        The rotation (rad), or `theta_pred_rad` when no pair votes inside the window.
    """
    if len(cur) == 0 or len(ref) == 0:
        return theta_pred_rad
    w = np.minimum(cur.length_m, 3.0)[:, None] * np.minimum(ref.length_m, 3.0)[None, :]
    d = ref.alpha_rad[None, :] - cur.alpha_rad[:, None] - theta_pred_rad
    # Offsets from the prediction, wrapped to (−π/2, π/2].
    d = (np.remainder(d + 0.5 * np.pi, np.pi) - 0.5 * np.pi).ravel()
    near = np.abs(d) < window_rad + 3.0 * sigma_rad
    d, w = d[near], w.ravel()[near]
    if d.size == 0:
        return theta_pred_rad
    grid = np.arange(-window_rad, window_rad + 1e-9, 0.5 * sigma_rad)
    score = np.exp(-0.5 * ((grid[:, None] - d[None, :]) / sigma_rad) ** 2) @ w
    k = int(np.argmax(score))
    # Parabolic refinement of the peak between its neighbours.
    if 0 < k < grid.size - 1:
        s0, s1, s2 = float(score[k - 1]), float(score[k]), float(score[k + 1])
        den = s0 - 2.0 * s1 + s2
        off = 0.5 * (s0 - s2) / den if den < 0.0 else 0.0
        return theta_pred_rad + float(grid[k]) + off * 0.5 * sigma_rad
    return theta_pred_rad + float(grid[k])
