"""Projective point-to-line association: the keyframe's points binned by bearing.

A point moved into the reference frame looks up the reference beams at its bearing and takes
the line of the nearest one; no tree, one `searchsorted`. A point on no line gets the normal of
its neighbourhood where that is straight (`local_normals`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator import kernels
from estimator.kernels import numpy_kernels as K
from estimator.lines import Lines
from estimator.params import SegmentParams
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
# (The numbers are the kernels'; the registration's kernel reads the table by them.)
COL_NX, COL_NY, COL_J, COL_R = K.COL_NX, K.COL_NY, K.COL_J, K.COL_R
COL_RHO, COL_RHO2, COL_W2, COL_W = K.COL_RHO, K.COL_RHO2, K.COL_W2, K.COL_W
N_COLS = K.N_COLS
# Position of the sentinel (no reference at a bearing): farther than any gate.
_FAR_M = K.FAR_M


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
    def build(xy: FloatArray, lines: Lines, spacing_rad: float, params: SegmentParams) -> LineIndex:
        """Index all points of `xy`, each with its line where it has one.

        Args:
            xy: (n, 2) the scan's points, in beam order.
            lines: its lines (point ranges into `xy`).
            spacing_rad: the beam spacing.
            params: its clutter points: a point on no line counts only if a neighbour in beam
                order lies within `clutter_max_gap_m` plus `clutter_gap_spacings` beam spacings
                at its range (a surface seen at > ~25°); one whose neighbours within
                `clutter_normal_radius_m` (and `normal_window_rad` in bearing) are locally
                straight to `clutter_planarity` (see `local_normals`) is matched along their
                normal.
        """
        width, candidates, nearest, pos, table = kernels.active().build_index(
            np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2),
            np.ascontiguousarray(lines.start, dtype=np.intp),
            np.ascontiguousarray(lines.stop, dtype=np.intp),
            np.ascontiguousarray(lines.alpha_rad, dtype=np.float64),
            np.ascontiguousarray(lines.rho_m, dtype=np.float64),
            float(spacing_rad),
            float(params.clutter_max_gap_m),
            float(params.clutter_gap_spacings),
            float(params.clutter_normal_radius_m),
            float(params.clutter_planarity),
            float(params.normal_window_rad),
        )
        return LineIndex(float(width), candidates, nearest, pos, table, lines)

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
        return np.asarray(
            kernels.active().lookup(
                self.xy,
                self.table,
                self.candidates,
                self.nearest,
                self.bin_width_rad,
                np.ascontiguousarray(xy, dtype=np.complex128),
                bool(nearest_of_three),
            )
        )

    def __len__(self) -> int:
        return int(self.table.shape[1]) - 1


def local_normals(
    xy: FloatArray,
    spacing_rad: float,
    radius_m: float,
    planarity: float,
    window_rad: float,
    at: IntArray | None = None,
) -> tuple[np.ndarray, FloatArray, BoolArray]:
    """Surface normals of points from their neighbours in beam order, where they are straight.

    The window spans at least ±`NORMAL_MIN_BEAMS` (3) beams and about ±`window_rad` (so ±6
    beams of a 0.25° scanner at 1.5°); of it, the points within `radius_m` of the centre point
    are fitted by total least squares.

    Args:
        xy: (n, 2) points in beam order.
        spacing_rad: the beam spacing.
        radius_m, planarity: see Returns.
        window_rad: the bearing window either side (`SegmentParams.normal_window_rad`).
        at: the indices of the points wanted (default: all).

    Returns:
        For each point wanted: its unit normal as a complex number, the distance ρ of its fitted
        line from the origin along the normal, and whether the fit is trusted: three points or
        more whose smaller spread is below `planarity` times the larger (an eigenvalue ratio).
    """
    n = xy.shape[0]
    centre_i = np.arange(n) if at is None else np.ascontiguousarray(at, dtype=np.intp)
    normal, rho, straight = kernels.active().local_normals(
        np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2),
        float(spacing_rad),
        float(radius_m),
        float(planarity),
        float(window_rad),
        centre_i,
    )
    return np.asarray(normal), np.asarray(rho), np.asarray(straight)
