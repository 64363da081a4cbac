"""Scan segmentation: range breaks (adaptive breakpoints), the 360° seam, split into lines.

Points are the valid beams in acquisition order. A *cluster* is a run of points with no range
break; clusters are split recursively (iterative end-point fit) until every segment is straight
within a range-dependent tolerance. The loops run in `estimator.kernels` (compiled where numba
is installed, else all segments of one level at once in numpy).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from estimator import kernels
from estimator.scan import BoolArray, FloatArray

IntArray = npt.NDArray[np.intp]


def break_before(
    xy: FloatArray, angles_rad: FloatArray, lambda_rad: float, sigma_m: float, *, ring: bool
) -> BoolArray:
    """Where a range break separates point i from point i−1 (Borges & Aldon's adaptive test).

    The largest gap a continuous wall seen at incidence ≥ λ can leave between beams Δφ apart at
    range r is r·sin Δφ / sin(λ − Δφ); 3σ of range noise is added on top. Δφ is the angle
    between the two valid beams, so dropped beams between them widen the threshold.

    Args:
        xy: (n, 2) points in acquisition order.
        angles_rad: (n,) their beam angles.
        lambda_rad: shallowest incidence still seen as one surface.
        sigma_m: range noise.
        ring: the scan is a full turn, so point 0 follows point n−1.

    Returns:
        (n,) bool, True where a new cluster starts. Entry 0 is the break between the last and
        the first point when `ring`, else always True.
    """
    return np.asarray(
        kernels.active().break_before(
            _points(xy), _floats(angles_rad), float(lambda_rad), float(sigma_m), bool(ring)
        )
    )


def is_ring(angles_rad: FloatArray) -> bool:
    """Whether the beams cover a full turn, so that the last and first beams are neighbours.

    True when the gap from the last beam round to the first is at most 1.5 beam increments
    (the smallest step between consecutive valid beams).
    """
    return bool(kernels.active().is_ring(_floats(angles_rad)))


def split(
    xy: FloatArray,
    starts: IntArray,
    stops: IntArray,
    tol_m: float,
    tol_per_m: float,
    min_points: int,
) -> tuple[IntArray, IntArray]:
    """Split runs of points recursively at the point farthest from the chord.

    A run is split while its farthest point lies more than `tol_m + tol_per_m · range` from the
    chord joining its end points. The split point itself goes to neither half: at a corner it
    lies on both lines and would bend both fits. Runs shorter than `min_points` are dropped.

    Args:
        xy: (n, 2) points.
        starts, stops: index ranges [start, stop) of the runs to split.
        tol_m, tol_per_m: the straightness tolerance, constant and per metre of range.
        min_points: shortest run kept.

    Returns:
        starts, stops of straight segments, in point order.
    """
    out_s, out_e = kernels.active().split(
        _points(xy),
        np.ascontiguousarray(starts, dtype=np.intp),
        np.ascontiguousarray(stops, dtype=np.intp),
        float(tol_m),
        float(tol_per_m),
        int(min_points),
    )
    return np.asarray(out_s), np.asarray(out_e)


def _points(xy: FloatArray) -> FloatArray:
    """(n, 2) points as the kernels take them: C-contiguous float64 (a copy only if not)."""
    return np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)


def _floats(values: FloatArray) -> FloatArray:
    """(n,) values as the kernels take them: C-contiguous float64."""
    return np.ascontiguousarray(values, dtype=np.float64)
