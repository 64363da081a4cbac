"""Scan segmentation: range breaks (adaptive breakpoints), the 360° seam, split into lines.

Points are the valid beams in acquisition order. A *cluster* is a run of points with no range
break; clusters are split recursively (iterative end-point fit, all segments of one level at
once in numpy) until every segment is straight within a range-dependent tolerance.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from estimator.scan import BoolArray, FloatArray

IntArray = npt.NDArray[np.intp]

_NO_INDEX = np.iinfo(np.intp).max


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
    n = xy.shape[0]
    out = np.ones(n, dtype=bool)
    if n < 2:
        return out
    # Pair i is (i−1, i); pair 0 is (n−1, 0), the seam, used only for a ring.
    prev = np.concatenate((xy[-1:], xy[:-1]))
    d = xy - prev
    gap_m = np.hypot(d[:, 0], d[:, 1])
    dphi = _wrapped_steps(np.concatenate((angles_rad[-1:], angles_rad[:-1])), angles_rad)
    r_prev = np.hypot(prev[:, 0], prev[:, 1])
    # Beams λ or more apart can never be one surface (the formula's denominator ends there).
    room = np.maximum(np.sin(lambda_rad - np.minimum(dphi, lambda_rad)), 1e-9)
    out = (gap_m > r_prev * np.sin(dphi) / room + 3.0 * sigma_m) | (dphi >= lambda_rad)
    if not ring:
        out[0] = True
    return out


def _wrapped_steps(a_rad: FloatArray, b_rad: FloatArray) -> FloatArray:
    """|b − a| wrapped to [0, π]."""
    return np.asarray(np.abs(np.remainder(b_rad - a_rad + np.pi, 2.0 * np.pi) - np.pi))


def is_ring(angles_rad: FloatArray) -> bool:
    """Whether the beams cover a full turn, so that the last and first beams are neighbours.

    True when the gap from the last beam round to the first is at most 1.5 beam increments
    (the smallest step between consecutive valid beams).
    """
    if angles_rad.shape[0] < 3:
        return False
    steps = _wrapped_steps(angles_rad[:-1], angles_rad[1:])
    moving = steps[steps > 1e-9]
    if moving.size == 0:
        return False
    return bool(2.0 * math.pi - float(steps.sum()) <= 1.5 * float(moving.min()))


def seam_shift(xy: FloatArray, breaks: BoolArray) -> int:
    """How far to roll a ring of points so that no straight run crosses its start.

    At a break if there is one; else (a closed room seen without a gap) at the point farthest
    from the first one, an extreme point of the outline and so a corner, not mid-wall.
    """
    where = np.flatnonzero(breaks)
    if where.size:
        return int(where[0])
    d2 = (xy[:, 0] - xy[0, 0]) ** 2 + (xy[:, 1] - xy[0, 1]) ** 2
    return int(np.argmax(d2)) if xy.shape[0] else 0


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
    done_s: list[IntArray] = []
    done_e: list[IntArray] = []
    s, e = starts.astype(np.intp), stops.astype(np.intp)
    keep = e - s >= min_points
    s, e = s[keep], e[keep]
    # Points as complex numbers: a chord and every point's offset along it are one subtraction
    # and one product per level (numpy's per-call cost, not arithmetic, is the budget here).
    z = xy[:, 0] + 1j * xy[:, 1]
    r = np.abs(z)
    while s.size:
        length = e - s
        offsets = np.cumsum(length) - length
        seg = np.repeat(np.arange(s.size), length)
        idx = np.arange(offsets[-1] + length[-1]) - (offsets - s).take(seg)
        za = z.take(s)
        chord = z.take(e - 1) - za
        # Im(conj(c)·(p − a)) is the distance to the chord times its length |c|.
        dist = np.abs((chord.conj().take(seg) * (z.take(idx) - za.take(seg))).imag)
        dmax = np.maximum.reduceat(dist, offsets)
        tol = (tol_m + tol_per_m * 0.5 * (r.take(s) + r.take(e - 1))) * np.abs(chord)
        bent = dmax > tol
        if not bent.any():
            done_s.append(s)
            done_e.append(e)
            break
        done_s.append(s[~bent])
        done_e.append(e[~bent])
        # First farthest point of every segment (the index itself where it is the farthest).
        at_max = np.where(dist >= dmax.take(seg), idx, _NO_INDEX)
        cut = np.minimum.reduceat(at_max, offsets)[bent]
        s = np.concatenate((s[bent], cut + 1))
        e = np.concatenate((cut, e[bent]))
        keep = e - s >= min_points
        s, e = s[keep], e[keep]
    out_s = np.concatenate(done_s) if done_s else np.zeros(0, np.intp)
    out_e = np.concatenate(done_e) if done_e else np.zeros(0, np.intp)
    order = np.argsort(out_s, kind="stable")
    return out_s[order], out_e[order]
