"""Projective point-to-line association: the keyframe's points binned by bearing.

A point moved into the reference frame looks up the reference beams at its bearing and takes
the line of the nearest one; no tree, one `searchsorted`. A point on no line gets the normal of
its neighbourhood where that is straight (`local_normals`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimator.lines import Lines
from estimator.scan import BoolArray, FloatArray
from estimator.segments import IntArray

# Rows of `LineIndex.table`: one `take` brings a reference point's whole constraint. A point on
# a line constrains along the line's normal (n, ρ). A point on no line (clutter, door jambs,
# short edges: what pins a corridor's axis) constrains along the normal of its neighbourhood
# where that is straight; elsewhere in both axes, as two "lines" through it: normal (1, 0) with
# ρ = x, and a second one, normal (0, 1) with ρ₂ = y and weight W2 = 1.
# An isolated point (a wall at grazing incidence, far away, beams metres apart) has no reliable
# counterpart in another scan and weighs nothing (W = 0): it would drag a corridor along.
# Rows COL_J and COL_R are zero here: the registration fills them in the gathered block with
# each query point's rotation Jacobian and residual, so that the block's first four rows are
# (∂r/∂tx, ∂r/∂ty, ∂r/∂θ, r) and one matrix product gives H, g and Σwr² together.
COL_NX, COL_NY, COL_J, COL_R, COL_RHO, COL_RHO2, COL_W2, COL_W = range(8)
N_COLS = 8
# Position of the sentinel (no reference at a bearing): farther than any gate.
_FAR_M = 1e9


@dataclass(frozen=True, slots=True, eq=False)
class LineIndex:
    """A reference scan's points binned by bearing, for projective association.

    Everything a registration iteration needs is precomputed here once per keyframe, so that
    an iteration costs a few whole-array numpy calls whatever the scene.

    Attributes:
        bin_width_rad: width of a bearing bin (half the beam spacing).
        candidates: (n_bins + 1, 3) per bin, the reference point nearest in bearing to the
            bin's centre (middle column) and its two neighbours in bearing (wrapping round),
            or the sentinel m three times where the nearest is more than two beam spacings
            away (a gap). The extra last bin repeats the first (a bearing of exactly +π).
        nearest: (n_bins + 1,) the middle column, contiguous.
        xy: (m + 1,) complex positions x + iy of the reference points, sorted by bearing; the
            sentinel m is far away.
        table: (8, m + 1): per reference point, sorted by bearing, its constraint (rows
            `COL_*`, so that one `take` gathers each as a contiguous array): the normal
            (nx, ny) and ρ of its line or straight neighbourhood, the second residual's ρ₂
            and weight W2 (zero unless the point is on neither), the point's weight W; the
            last column is the sentinel, of weight 0.
        lines: the reference's lines.
    """

    bin_width_rad: float
    candidates: IntArray
    nearest: IntArray
    xy: np.ndarray
    table: FloatArray
    lines: Lines

    @staticmethod
    def build(
        xy: FloatArray,
        lines: Lines,
        spacing_rad: float,
        max_gap_m: float,
        normal_radius_m: float = 0.2,
        planarity: float = 0.1,
    ) -> LineIndex:
        """Index all points of `xy`, each with its line where it has one.

        Args:
            xy: (n, 2) the scan's points, in beam order.
            lines: its lines (point ranges into `xy`).
            spacing_rad: the beam spacing.
            max_gap_m: a point on no line counts only if a neighbour in beam order lies within
                this plus 2.5 beam spacings at its range (a surface seen at > ~25°).
            normal_radius_m, planarity: a point on no line whose neighbours within this radius
                are locally straight (see `local_normals`) is matched along their normal.
        """
        n = xy.shape[0]
        x, y = xy[:, 0], xy[:, 1]
        table = np.zeros((N_COLS, n + 1))
        gap = np.hypot(np.diff(x), np.diff(y))
        near = np.minimum(np.append(gap, np.inf), np.insert(gap, 0, np.inf))
        table[COL_W, :n] = near < max_gap_m + 2.5 * spacing_rad * np.hypot(x, y)
        # The points of each line (idx), and each one's line.
        length = lines.stop - lines.start
        line = np.repeat(np.arange(len(lines)), length)
        offsets = np.cumsum(length) - length
        idx = np.arange(int(length.sum())) - np.repeat(offsets - lines.start, length)
        # Points on no line: two axis-aligned constraints through the point itself ...
        table[COL_NX, :n] = 1.0
        table[COL_RHO, :n] = x
        table[COL_RHO2, :n] = y
        table[COL_W2, :n] = 1.0
        # ... unless the points around it are straight (furniture, short wall pieces): then
        # one along their normal. A point of another scan matches this one's surface, not its
        # beam: it lies anywhere between the neighbouring beams, and pinning it to this point
        # in both axes biases the pose by up to half a beam spacing.
        off_line = np.ones(n, dtype=bool)
        off_line[idx] = False
        if len(lines) > 1:
            # A split point between two lines is their corner, well defined in both axes.
            off_line[lines.stop[:-1][lines.start[1:] - lines.stop[:-1] == 1]] = False
        at = np.flatnonzero(off_line)
        normal, rho, straight = local_normals(xy, spacing_rad, normal_radius_m, planarity, at)
        at = at[straight]
        table[COL_NX, at] = normal[straight].real
        table[COL_NY, at] = normal[straight].imag
        table[COL_RHO, at] = rho[straight]
        table[COL_W2, at] = 0.0
        if len(lines):
            table[COL_NX, idx] = np.cos(lines.alpha_rad)[line]
            table[COL_NY, idx] = np.sin(lines.alpha_rad)[line]
            table[COL_RHO, idx] = lines.rho_m[line]
            table[COL_RHO2, idx] = 0.0
            table[COL_W2, idx] = 0.0
            table[COL_W, idx] = 1.0
        bearing = np.arctan2(y, x)
        order = np.argsort(bearing)
        bearing = bearing[order]
        table[:, :n] = table[:, order]
        pos = np.full(n + 1, _FAR_M, dtype=np.complex128)
        pos[:n] = x[order] + 1j * y[order]
        if n < 2:
            none = np.full(9, n, np.intp)
            return LineIndex(1.0, np.full((9, 3), n, np.intp), none, pos, table, lines)
        spacing = max(spacing_rad, 1e-4)
        width = 0.5 * spacing
        n_bins = int(np.ceil(2.0 * np.pi / width))
        centres = -np.pi + (np.arange(n_bins + 1) % n_bins + 0.5) * width
        # Bearings padded by one turn either side so that the ±π cut needs no special case.
        padded = np.concatenate((bearing - 2.0 * np.pi, bearing, bearing + 2.0 * np.pi))
        k = np.searchsorted(padded, centres)
        d_lo, d_hi = centres - padded[k - 1], padded[k] - centres
        nearest = np.where(d_lo <= d_hi, k - 1, k) % n
        candidates = np.stack(((nearest - 1) % n, nearest, (nearest + 1) % n), axis=1)
        candidates[np.minimum(d_lo, d_hi) > 2.0 * spacing] = n
        return LineIndex(
            width, candidates, np.ascontiguousarray(candidates[:, 1]), pos, table, lines
        )

    def lookup(self, xy: np.ndarray, *, nearest_of_three: bool) -> FloatArray:
        """The reference constraint seen at each point's bearing (reference frame).

        Args:
            xy: (n,) complex points x + iy, reference frame.
            nearest_of_three: take the nearest in space of the point at the bearing and its two
                neighbours (finer, for the last iterations), not just the one at the bearing.

        Returns:
            (N_COLS, n) a fresh copy of the columns of `table` (rows `COL_*`); a point with no
            reference at its bearing gets the sentinel, of weight 0.
        """
        # Bins from 0 to n_bins inclusive (+π lands in the extra bin): no modulo needed.
        # `take` rather than fancy indexing: several times faster on arrays of this size.
        bins = ((np.angle(xy) + np.pi) * (1.0 / self.bin_width_rad)).astype(np.intp)
        if nearest_of_three:
            cand = self.candidates.take(bins, axis=0)
            # |complex| is one vectorised call here, cheaper than the squared norm's three.
            dist = np.abs(self.xy.take(cand) - xy[:, None])
            best = cand.ravel().take(dist.argmin(axis=1) + np.arange(0, 3 * xy.shape[0], 3))
        else:
            best = self.nearest.take(bins)
        return np.asarray(self.table.take(best, axis=1))

    def __len__(self) -> int:
        return int(self.table.shape[1]) - 1


def local_normals(
    xy: FloatArray,
    spacing_rad: float,
    radius_m: float,
    planarity: float,
    at: IntArray | None = None,
) -> tuple[np.ndarray, FloatArray, BoolArray]:
    """Surface normals of points from their neighbours in beam order, where they are straight.

    The window spans at least ±3 beams and about ±1.5° (so ±6 beams of a 0.25° scanner); of it,
    the points within `radius_m` of the centre point are fitted by total least squares.

    Args:
        xy: (n, 2) points in beam order.
        spacing_rad: the beam spacing.
        radius_m, planarity: see Returns.
        at: the indices of the points wanted (default: all).

    Returns:
        For each point wanted: its unit normal as a complex number, the distance ρ of its fitted
        line from the origin along the normal, and whether the fit is trusted: three points or
        more whose smaller spread is below `planarity` times the larger (an eigenvalue ratio).
    """
    n = xy.shape[0]
    centre_i = np.arange(n) if at is None else at
    if centre_i.size == 0:
        return np.zeros(0, complex), np.zeros(0), np.zeros(0, bool)
    half = max(3, round(math.radians(1.5) / max(spacing_rad, 1e-4)))
    z = xy[:, 0] + 1j * xy[:, 1]
    # Padding beyond either end is NaN: never within the radius.
    padded = np.concatenate((np.full(half, np.nan, complex), z, np.full(half, np.nan, complex)))
    zc = z.take(centre_i)
    d = padded.take(centre_i[:, None] + np.arange(2 * half + 1)) - zc[:, None]
    near = np.abs(d) < radius_m
    d = np.where(near, d, 0.0)
    count = np.maximum(near.sum(axis=1), 1)
    mean = d.sum(axis=1) / count
    # The second moment as a complex number: Σ d² / n − mean² = (sxx − syy) + 2i·sxy, and
    # the spread (sxx + syy) alongside; its direction is twice the surface's.
    moment = (d * d).sum(axis=1) / count - mean * mean
    spread = (d * d.conj()).real.sum(axis=1) / count - (mean * mean.conj()).real
    # Eigenvalues (spread ± |moment|) / 2: straight when the smaller is well under the larger.
    straight = (count >= 3) & (spread - np.abs(moment) < planarity * (spread + np.abs(moment)))
    normal = 1j * np.exp(0.5j * np.angle(moment))
    rho = ((zc + mean) * normal.conj()).real
    return normal, rho, straight
