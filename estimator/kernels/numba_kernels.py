"""The compiled kernels: the reference's arithmetic (`numpy_kernels`) as loops, compiled by numba.

Same names, signatures and results (to 1e-9; the tests compare the two on every scene) as the
numpy reference. The loops follow the reference's operations in its order, so that most
results are identical to the bit; sums may round differently (numpy sums pairwise, a loop in
order), by a unit in the last place. No fastmath: contracting or reordering the arithmetic
would move results by more than that.

Compiled on first call with `cache=True` (the compiled code is kept in `NUMBA_CACHE_DIR`, or
`__pycache__` beside this file, so a later start only loads it), `nogil=True` (a daemon's other
threads run while a kernel does) and numpy's error model (a division by zero gives inf or NaN,
as in the reference, instead of raising).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np
import numpy.typing as npt

from estimator.kernels.numpy_kernels import (
    COL_J,
    COL_NX,
    COL_NY,
    COL_R,
    COL_RHO,
    COL_RHO2,
    COL_W,
    COL_W2,
    FAR_M,
    GAP_SPACINGS,
    MIN_SPACING_RAD,
    N_COLS,
    NORMAL_MIN_BEAMS,
)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]
ComplexArray = npt.NDArray[np.complex128]

NAME = "numba"

_F = TypeVar("_F", bound=Callable[..., Any])


def _jit(func: _F) -> _F:
    """numba's `njit` with the options every kernel here uses (see the module doc)."""
    return cast(_F, numba.njit(cache=True, nogil=True, error_model="numpy")(func))


_TAU = 2.0 * math.pi


@_jit
def _norm(x: float, y: float) -> float:
    """√(x² + y²): numpy's `hypot` to a unit in the last place (it guards against overflow, which
    metres here never reach), at a tenth of its cost."""
    return math.sqrt(x * x + y * y)


@_jit
def _pymod(a: float, b: float) -> float:
    """numpy's `remainder` of floats (the sign of `b`), step for step as numpy computes it."""
    mod = np.fmod(a, b)
    if mod != 0.0:
        if (b < 0.0) != (mod < 0.0):
            mod += b
    else:
        mod = np.copysign(0.0, b)
    return float(mod)


@_jit
def _ieee_remainder(x: float, y: float) -> float:
    """Python's `math.remainder(x, y)` for y > 0: x − n·y, n the nearest integer to x / y (ties
    to even); exact where |x| ≤ y / 2, as in every use here (an angle near the prediction)."""
    if abs(x) <= 0.5 * y:
        return x
    n = np.rint(x / y)
    return float(x - n * y)


@_jit
def _wrapped_step(a_rad: float, b_rad: float) -> float:
    """|b − a| wrapped to [0, π]."""
    x = b_rad - a_rad + math.pi
    # Within [0, 2π) the remainder is x itself (the reference's result, without an fmod).
    return abs((x if 0.0 <= x < _TAU else _pymod(x, _TAU)) - math.pi)


# --- segmentation -------------------------------------------------------------------------------


@_jit
def break_before(
    xy: FloatArray, angles_rad: FloatArray, lambda_rad: float, sigma_m: float, ring: bool
) -> BoolArray:
    """See `numpy_kernels.break_before`."""
    n = xy.shape[0]
    out = np.ones(n, dtype=np.bool_)
    if n < 2:
        return out
    for i in range(n):
        j = i - 1 if i > 0 else n - 1
        gap_m = _norm(xy[i, 0] - xy[j, 0], xy[i, 1] - xy[j, 1])
        dphi = _wrapped_step(angles_rad[j], angles_rad[i])
        r_prev = _norm(xy[j, 0], xy[j, 1])
        room = max(math.sin(lambda_rad - min(dphi, lambda_rad)), 1e-9)
        out[i] = (gap_m > r_prev * math.sin(dphi) / room + 3.0 * sigma_m) or (dphi >= lambda_rad)
    if not ring:
        out[0] = True
    return out


@_jit
def is_ring(angles_rad: FloatArray) -> bool:
    """See `numpy_kernels.is_ring`."""
    n = angles_rad.shape[0]
    if n < 3:
        return False
    total = 0.0
    smallest = np.inf
    for i in range(n - 1):
        step = _wrapped_step(angles_rad[i], angles_rad[i + 1])
        total += step
        if step > 1e-9 and step < smallest:
            smallest = step
    if smallest == np.inf:
        return False
    return 2.0 * math.pi - total <= 1.5 * smallest


@_jit
def split(
    xy: FloatArray,
    starts: IntArray,
    stops: IntArray,
    tol_m: float,
    tol_per_m: float,
    min_points: int,
) -> tuple[IntArray, IntArray]:
    """See `numpy_kernels.split` (here one segment at a time, from a stack)."""
    n = xy.shape[0]
    shortest = max(min_points, 1)
    r = np.empty(n)
    for i in range(n):
        r[i] = math.hypot(xy[i, 0], xy[i, 1])
    # Every split drops a point, so there are never more segments than points (+ the input's).
    cap = n + starts.shape[0] + 1
    stack_s = np.empty(cap, np.intp)
    stack_e = np.empty(cap, np.intp)
    out_s = np.empty(cap, np.intp)
    out_e = np.empty(cap, np.intp)
    top = 0
    for k in range(starts.shape[0]):
        if stops[k] - starts[k] >= shortest:
            stack_s[top] = starts[k]
            stack_e[top] = stops[k]
            top += 1
    n_out = 0
    while top > 0:
        top -= 1
        s, e = stack_s[top], stack_e[top]
        ax, ay = xy[s, 0], xy[s, 1]
        cx, cy = xy[e - 1, 0] - ax, xy[e - 1, 1] - ay
        dmax = -1.0
        cut = s
        for i in range(s, e):
            # Im(conj(c)·(p − a)): the distance to the chord times its length |c|.
            dist = abs(cx * (xy[i, 1] - ay) - cy * (xy[i, 0] - ax))
            if dist > dmax:
                dmax, cut = dist, i
        tol = (tol_m + tol_per_m * 0.5 * (r[s] + r[e - 1])) * math.hypot(cx, cy)
        if dmax > tol:
            if cut - s >= shortest:
                stack_s[top], stack_e[top] = s, cut
                top += 1
            if e - (cut + 1) >= shortest:
                stack_s[top], stack_e[top] = cut + 1, e
                top += 1
        else:
            out_s[n_out], out_e[n_out] = s, e
            n_out += 1
    order = np.argsort(out_s[:n_out], kind="mergesort")
    return out_s[:n_out][order], out_e[:n_out][order]


# --- lines and corners --------------------------------------------------------------------------


@_jit
def fit_lines(
    xy: FloatArray, start: IntArray, stop: IntArray, noise_floor_m: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """See `numpy_kernels.fit_lines`."""
    n_pts = xy.shape[0]
    # Prefix sums in the reference's order, so that every segment's moments are the same.
    prefix = np.zeros((5, n_pts + 1))
    for i in range(n_pts):
        x, y = xy[i, 0], xy[i, 1]
        prefix[0, i + 1] = prefix[0, i] + x
        prefix[1, i + 1] = prefix[1, i] + y
        prefix[2, i + 1] = prefix[2, i] + x * x
        prefix[3, i + 1] = prefix[3, i] + y * y
        prefix[4, i + 1] = prefix[4, i] + x * y
    k = start.shape[0]
    alpha_out = np.empty(k)
    rho_out = np.empty(k)
    cov = np.empty((k, 2, 2))
    sigma_out = np.empty(k)
    first_xy = np.empty((k, 2))
    last_xy = np.empty((k, 2))
    for j in range(k):
        a, b = start[j], stop[j]
        n = float(b - a)
        mx = (prefix[0, b] - prefix[0, a]) / n
        my = (prefix[1, b] - prefix[1, a]) / n
        sxx = max(prefix[2, b] - prefix[2, a] - n * mx * mx, 0.0)
        syy = max(prefix[3, b] - prefix[3, a] - n * my * my, 0.0)
        sxy = prefix[4, b] - prefix[4, a] - n * mx * my
        alpha = 0.5 * math.atan2(-2.0 * sxy, syy - sxx)
        c, s = math.cos(alpha), math.sin(alpha)
        if c * mx + s * my < 0.0:
            c, s = -c, -s
        alpha = math.atan2(s, c)
        rho = c * mx + s * my
        half_trace = 0.5 * (sxx + syy)
        diff = sxx - syy
        root = math.sqrt(0.25 * (diff * diff) + sxy * sxy)
        lam_min = max(half_trace - root, 0.0)
        lam_max = max(half_trace + root, 1e-12)
        sigma = math.sqrt(lam_min / max(n - 2.0, 1.0))
        floor = max(sigma, noise_floor_m)
        var_pt = floor * floor
        d_dot_c = c * my - s * mx
        var_a = var_pt / lam_max
        cross = d_dot_c * var_a
        cov[j, 0, 0] = var_a
        cov[j, 0, 1] = cross
        cov[j, 1, 0] = cross
        cov[j, 1, 1] = var_pt / n + d_dot_c * cross
        alpha_out[j], rho_out[j], sigma_out[j] = alpha, rho, sigma
        # Both end points projected on the line.
        for out, i in ((first_xy, a), (last_xy, b - 1)):
            dist = xy[i, 0] * c + xy[i, 1] * s - rho
            out[j, 0] = xy[i, 0] - dist * c
            out[j, 1] = xy[i, 1] - dist * s
    return alpha_out, rho_out, cov, sigma_out, first_xy, last_xy


@_jit
def find_corners(
    alpha_rad: FloatArray,
    rho_m: FloatArray,
    line_cov: FloatArray,
    first_xy: FloatArray,
    last_xy: FloatArray,
    first: IntArray,
    second: IntArray,
    min_angle_rad: float,
    max_gap_m: float,
    sigma_floor_m: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """See `numpy_kernels.find_corners`."""
    m = first.shape[0]
    xy = np.empty((m, 2))
    cov = np.zeros((m, 2, 2))
    angle_out = np.empty(m)
    a_out = np.empty((m, 2))
    floor2 = sigma_floor_m * sigma_floor_m
    count = 0
    for q in range(m):
        i1, i2 = first[q], second[q]
        a1, a2 = alpha_rad[i1], alpha_rad[i2]
        c1, s1, c2, s2 = math.cos(a1), math.sin(a1), math.cos(a2), math.sin(a2)
        det = c1 * s2 - s1 * c2
        angle = math.asin(min(abs(det), 1.0))
        if not angle >= min_angle_rad:
            continue
        r1, r2 = rho_m[i1], rho_m[i2]
        inv_det = 1.0 / det
        x = (r1 * s2 - r2 * s1) * inv_det
        y = (c1 * r2 - c2 * r1) * inv_det
        if not _norm(x - last_xy[i1, 0], y - last_xy[i1, 1]) <= max_gap_m:
            continue
        if not _norm(x - first_xy[i2, 0], y - first_xy[i2, 1]) <= max_gap_m:
            continue
        xy[count, 0], xy[count, 1] = x, y
        a_out[count, 0], a_out[count, 1] = a1, a2
        angle_out[count] = angle
        # p = A⁻¹ρ; column j of A⁻¹ maps line j's perturbation δρ − (d·p) δα to the corner.
        for col_x, col_y, line, d_dot_p in (
            (s2 * inv_det, -c2 * inv_det, i1, c1 * y - s1 * x),
            (-s1 * inv_det, c1 * inv_det, i2, c2 * y - s2 * x),
        ):
            var = (
                d_dot_p * d_dot_p * line_cov[line, 0, 0]
                - 2.0 * d_dot_p * line_cov[line, 0, 1]
                + line_cov[line, 1, 1]
            )
            cov[count, 0, 0] += var * col_x * col_x
            cov[count, 0, 1] += var * col_x * col_y
            cov[count, 1, 1] += var * col_y * col_y
        cov[count, 1, 0] = cov[count, 0, 1]
        cov[count, 0, 0] += floor2
        cov[count, 1, 1] += floor2
        count += 1
    return xy[:count].copy(), cov[:count].copy(), angle_out[:count].copy(), a_out[:count].copy()


# --- the keyframe's line index ------------------------------------------------------------------


@_jit
def local_normals(
    xy: FloatArray,
    spacing_rad: float,
    radius_m: float,
    planarity: float,
    window_rad: float,
    at: IntArray,
) -> tuple[ComplexArray, FloatArray, BoolArray]:
    """See `numpy_kernels.local_normals`."""
    n = xy.shape[0]
    m = at.shape[0]
    normal = np.zeros(m, np.complex128)
    rho = np.zeros(m)
    straight = np.zeros(m, np.bool_)
    if m == 0:
        return normal, rho, straight
    half = max(NORMAL_MIN_BEAMS, int(np.rint(window_rad / max(spacing_rad, MIN_SPACING_RAD))))
    radius2 = radius_m * radius_m
    for q in range(m):
        i = at[q]
        zx, zy = xy[i, 0], xy[i, 1]
        count = 0
        sx = sy = 0.0  # Σ d
        mxx = mxy = 0.0  # Σ d² (complex: real, imaginary)
        spread_sum = 0.0  # Σ |d|²
        for j in range(i - half, i + half + 1):
            if j < 0 or j >= n:
                continue
            dx, dy = xy[j, 0] - zx, xy[j, 1] - zy
            if not dx * dx + dy * dy < radius2:
                continue
            count += 1
            sx += dx
            sy += dy
            mxx += dx * dx - dy * dy
            mxy += dx * dy + dy * dx
            spread_sum += dx * dx + dy * dy
        count = max(count, 1)
        # numpy divides a complex by the (real) count through its reciprocal.
        inv = 1.0 / count
        mean_x, mean_y = sx * inv, sy * inv
        moment_x = mxx * inv - (mean_x * mean_x - mean_y * mean_y)
        moment_y = mxy * inv - (mean_x * mean_y + mean_y * mean_x)
        spread = spread_sum / count - (mean_x * mean_x + mean_y * mean_y)
        size = _norm(moment_x, moment_y)
        straight[q] = count >= 3 and spread - size < planarity * (spread + size)
        half_angle = 0.5 * math.atan2(moment_y, moment_x)
        nx, ny = -math.sin(half_angle), math.cos(half_angle)
        normal[q] = complex(nx, ny)
        rho[q] = (zx + mean_x) * nx + (zy + mean_y) * ny
    return normal, rho, straight


@_jit
def build_index(
    xy: FloatArray,
    start: IntArray,
    stop: IntArray,
    alpha_rad: FloatArray,
    rho_m: FloatArray,
    spacing_rad: float,
    max_gap_m: float,
    gap_spacings: float,
    normal_radius_m: float,
    planarity: float,
    window_rad: float,
) -> tuple[float, IntArray, IntArray, ComplexArray, FloatArray]:
    """See `numpy_kernels.build_index`."""
    n = xy.shape[0]
    unsorted = np.zeros((N_COLS, n + 1))
    reach = gap_spacings * spacing_rad
    for i in range(n):
        near = np.inf
        if i + 1 < n:
            near = _norm(xy[i + 1, 0] - xy[i, 0], xy[i + 1, 1] - xy[i, 1])
        if i > 0:
            near = min(near, _norm(xy[i, 0] - xy[i - 1, 0], xy[i, 1] - xy[i - 1, 1]))
        unsorted[COL_W, i] = 1.0 if near < max_gap_m + reach * _norm(xy[i, 0], xy[i, 1]) else 0.0
        # Points on no line: two axis-aligned constraints through the point itself.
        unsorted[COL_NX, i] = 1.0
        unsorted[COL_RHO, i] = xy[i, 0]
        unsorted[COL_RHO2, i] = xy[i, 1]
        unsorted[COL_W2, i] = 1.0
    off_line = np.ones(n, np.bool_)
    for j in range(start.shape[0]):
        for i in range(start[j], stop[j]):
            off_line[i] = False
    for j in range(start.shape[0] - 1):
        # A split point between two lines is their corner, well defined in both axes.
        if start[j + 1] - stop[j] == 1:
            off_line[stop[j]] = False
    at = np.flatnonzero(off_line)
    normal, rho, straight = local_normals(
        xy, spacing_rad, normal_radius_m, planarity, window_rad, at
    )
    for q in range(at.shape[0]):
        if straight[q]:
            i = at[q]
            unsorted[COL_NX, i] = normal[q].real
            unsorted[COL_NY, i] = normal[q].imag
            unsorted[COL_RHO, i] = rho[q]
            unsorted[COL_W2, i] = 0.0
    for j in range(start.shape[0]):
        c, s = math.cos(alpha_rad[j]), math.sin(alpha_rad[j])
        for i in range(start[j], stop[j]):
            unsorted[COL_NX, i] = c
            unsorted[COL_NY, i] = s
            unsorted[COL_RHO, i] = rho_m[j]
            unsorted[COL_RHO2, i] = 0.0
            unsorted[COL_W2, i] = 0.0
            unsorted[COL_W, i] = 1.0
    bearing = np.empty(n)
    for i in range(n):
        bearing[i] = math.atan2(xy[i, 1], xy[i, 0])
    order = np.argsort(bearing, kind="mergesort")
    table = np.zeros((N_COLS, n + 1))
    pos = np.full(n + 1, complex(FAR_M, 0.0), dtype=np.complex128)
    sorted_bearing = np.empty(n)
    for q in range(n):
        i = order[q]
        for row in range(N_COLS):
            table[row, q] = unsorted[row, i]
        pos[q] = complex(xy[i, 0], xy[i, 1])
        sorted_bearing[q] = bearing[i]
    if n < 2:
        return 1.0, np.full((9, 3), n, np.intp), np.full(9, n, np.intp), pos, table
    spacing = max(spacing_rad, MIN_SPACING_RAD)
    width = 0.5 * spacing
    n_bins = int(np.ceil(2.0 * np.pi / width))
    # Bearings padded by one turn either side so that the ±π cut needs no special case.
    padded = np.empty(3 * n)
    for q in range(n):
        padded[q] = sorted_bearing[q] - 2.0 * np.pi
        padded[n + q] = sorted_bearing[q]
        padded[2 * n + q] = sorted_bearing[q] + 2.0 * np.pi
    candidates = np.empty((n_bins + 1, 3), np.intp)
    nearest_out = np.empty(n_bins + 1, np.intp)
    for b in range(n_bins + 1):
        centre = -np.pi + ((b % n_bins) + 0.5) * width
        k = np.searchsorted(padded, centre)
        d_lo, d_hi = centre - padded[k - 1], padded[k] - centre
        nearest = (k - 1 if d_lo <= d_hi else k) % n
        if min(d_lo, d_hi) > GAP_SPACINGS * spacing:
            candidates[b, 0] = candidates[b, 1] = candidates[b, 2] = n
        else:
            candidates[b, 0] = (nearest - 1 + n) % n
            candidates[b, 1] = nearest
            candidates[b, 2] = (nearest + 1) % n
        nearest_out[b] = candidates[b, 1]
    return width, candidates, nearest_out, pos, table


# atan(t)/t ≈ 1 + a₂t² + … + a₁₆t¹⁶ on [0, 1], error ≤ 2e-8 rad (Abramowitz & Stegun 4.4.49).
_ATAN_A = (
    -0.3333314528,
    0.1999355085,
    -0.1420889944,
    0.1065626393,
    -0.0752896400,
    0.0429096138,
    -0.0161657367,
    0.0028662257,
)
# The polynomial's error bound with room for rounding: a bearing this close to a bin's edge is
# taken from the exact atan2.
_ATAN_MARGIN_RAD = 1e-7


@_jit
def _fast_atan2(y: float, x: float) -> float:
    """atan2(y, x) within 2e-8 rad, several times cheaper than libm's (see `_bin`)."""
    ax, ay = abs(x), abs(y)
    if ax >= ay:
        t = ay / ax
        flip = False
    else:
        t = ax / ay
        flip = True
    t2 = t * t
    p = _ATAN_A[7]
    for c in range(6, -1, -1):
        p = p * t2 + _ATAN_A[c]
    a = t * (1.0 + t2 * p)
    if flip:
        a = 0.5 * math.pi - a
    if x < 0.0:
        a = math.pi - a
    return -a if y < 0.0 else a


@_jit
def _bin(px: float, py: float, inv_width: float, n_bins: int) -> int:
    """The bearing bin of (px, py): int((atan2(y, x) + π) / width), −1 if not finite.

    The same bin as the exact atan2 gives: the fast one decides wherever the bearing is not
    within its error bound of a bin's edge (nearly always), the exact one elsewhere.
    """
    if px != 0.0 or py != 0.0:
        at = (_fast_atan2(py, px) + math.pi) * inv_width
        margin = _ATAN_MARGIN_RAD * inv_width
        lo, hi = math.floor(at - margin), math.floor(at + margin)
        if lo == hi and lo >= 0.0 and hi < n_bins:
            return int(lo)
    at = (math.atan2(py, px) + math.pi) * inv_width
    if not (at >= 0.0 and at < n_bins):
        return -1
    return int(at)


@_jit
def _best(
    pos: ComplexArray,
    candidates: IntArray,
    nearest: IntArray,
    inv_width: float,
    px: float,
    py: float,
    nearest_of_three: bool,
) -> int:
    """The reference point whose constraint the point (px, py) takes (see `lookup`)."""
    b = _bin(px, py, inv_width, nearest.shape[0])
    if b < 0:
        # Only a non-finite point gets here (the reference raises): the sentinel, weight 0.
        return int(pos.shape[0] - 1)
    if not nearest_of_three:
        return int(nearest[b])
    # The nearest in space of the three (the squared distance orders them as |d| does).
    best = candidates[b, 0]
    dx, dy = pos[best].real - px, pos[best].imag - py
    best_d2 = dx * dx + dy * dy
    for c in range(1, 3):
        k = candidates[b, c]
        dx, dy = pos[k].real - px, pos[k].imag - py
        d2 = dx * dx + dy * dy
        if d2 < best_d2:
            best, best_d2 = k, d2
    return int(best)


@_jit
def lookup(
    pos: ComplexArray,
    table: FloatArray,
    candidates: IntArray,
    nearest: IntArray,
    bin_width_rad: float,
    xy: ComplexArray,
    nearest_of_three: bool,
) -> FloatArray:
    """See `numpy_kernels.lookup`."""
    n = xy.shape[0]
    out = np.empty((N_COLS, n))
    inv_width = 1.0 / bin_width_rad
    for i in range(n):
        k = _best(pos, candidates, nearest, inv_width, xy[i].real, xy[i].imag, nearest_of_three)
        for row in range(N_COLS):
            out[row, i] = table[row, k]
    return out


# --- registration -------------------------------------------------------------------------------


@_jit
def corner_sums(src: FloatArray, dst: FloatArray, info: FloatArray) -> FloatArray:
    """See `numpy_kernels.corner_sums`."""
    m = src.shape[0]
    if m == 0:
        return np.zeros(0)
    out = np.zeros(15)
    for q in range(m):
        i00, i01, i10, i11 = info[q, 0, 0], info[q, 0, 1], info[q, 1, 0], info[q, 1, 1]
        ex, ey = src[q, 0], src[q, 1]
        fx, fy = -ey, ex
        qx, qy = dst[q, 0], dst[q, 1]
        iex, iey = i00 * ex + i01 * ey, i10 * ex + i11 * ey
        ifx, ify = i00 * fx + i01 * fy, i10 * fx + i11 * fy
        iqx, iqy = i00 * qx + i01 * qy, i10 * qx + i11 * qy
        out[0] += i00
        out[1] += i01
        out[2] += i10
        out[3] += i11
        out[4] += iex
        out[5] += iey
        out[6] += ifx
        out[7] += ify
        out[8] += iqx
        out[9] += iqy
        out[10] += fx * ifx + fy * ify
        out[11] += fx * iex + fy * iey
        out[12] += ex * iex + ey * iey
        out[13] += fx * iqx + fy * iqy
        out[14] += ex * iqx + ey * iqy
    return out


@_jit
def register(
    query_xy: FloatArray,
    pos: ComplexArray,
    table: FloatArray,
    candidates: IntArray,
    nearest: IntArray,
    bin_width_rad: float,
    x0: FloatArray,
    x_prior: FloatArray,
    prior_info: FloatArray,
    sums: FloatArray,
    gate2: FloatArray,
    kscale: FloatArray,
    steps: IntArray,
    fine_from: int,
    sigma2: float,
    converged_m: float,
    converged_rad: float,
) -> tuple[FloatArray, FloatArray, float, float, int, bool]:
    """See `numpy_kernels.register`: the association and the normal equations' sums in one
    pass over the points per iteration."""
    n = query_xy.shape[0]
    inv_width = 1.0 / bin_width_rad
    x_m, y_m, theta = x0[0], x0[1], x0[2]
    p00, p01, p02 = prior_info[0, 0], prior_info[0, 1], prior_info[0, 2]
    p11, p12, p22 = prior_info[1, 1], prior_info[1, 2], prior_info[2, 2]
    px0, py0, pth0 = x_prior[0], x_prior[1], x_prior[2]
    has_corners = sums.shape[0] > 0
    h_geo = np.zeros((3, 3))
    sum_wr2 = 0.0
    wsum = 0.0
    matched = 0
    n_steps = steps.shape[0]
    k = 0
    while k < n_steps:
        it = steps[k]
        fine = it >= fine_from
        g2_it, ks_it = gate2[it], kscale[it]
        c, s = math.cos(theta), math.sin(theta)
        h00 = h01 = h02 = h11 = h12 = h22 = g0 = g1 = g2 = 0.0
        sum_wr2 = wsum = 0.0
        matched = 0
        for i in range(n):
            qx, qy = query_xy[i, 0], query_xy[i, 1]
            # R q, then + t (as the reference's complex product and sum).
            rqx, rqy = qx * c - qy * s, qx * s + qy * c
            px, py = rqx + x_m, rqy + y_m
            ref = _best(pos, candidates, nearest, inv_width, px, py, fine)
            nx, ny = table[COL_NX, ref], table[COL_NY, ref]
            w2 = table[COL_W2, ref]
            r = nx * px + ny * py - table[COL_RHO, ref]
            jac = ny * rqx - nx * rqy
            r2 = w2 * (py - table[COL_RHO2, ref])
            d2 = r * r + r2 * r2
            # Cauchy IRLS weight in units of the nominal point noise, zero beyond the gate.
            weight = (table[COL_W, ref] * (1.0 if d2 < g2_it else 0.0)) / (d2 * ks_it + sigma2)
            if weight == 0.0:
                continue
            wsum += weight
            matched += 1
            wn, wny, wj = weight * nx, weight * ny, weight * jac
            h00 += wn * nx
            h01 += wn * ny
            h02 += wn * jac
            g0 += wn * r
            h11 += wny * ny
            h12 += wny * jac
            g1 += wny * r
            h22 += wj * jac
            g2 += wj * r
            sum_wr2 += weight * r * r
            if w2 != 0.0:
                # The second residual: Jacobian (0, 1, (Rq)_x), residual r₂.
                ww = weight * w2
                h11 += ww
                h12 += ww * rqx
                g1 += ww * r2
                h22 += ww * rqx * rqx
                g2 += ww * rqx * r2
                sum_wr2 += ww * r2 * r2
        if has_corners:
            # The corner terms (see `numpy_kernels.corner_system`).
            s00, s01, s11 = sums[0], sums[1], sums[3]
            ex, ey, fx, fy, qx_, qy_ = sums[4], sums[5], sums[6], sums[7], sums[8], sums[9]
            fif, fie, eie, fiq, eiq = sums[10], sums[11], sums[12], sums[13], sums[14]
            w0, w1 = c * fx - s * ex, c * fy - s * ey
            h00 += s00
            h01 += s01
            h02 += w0
            h11 += s11
            h12 += w1
            h22 += c * c * fif - 2.0 * c * s * fie + s * s * eie
            g0 += c * ex + s * fx + s00 * x_m + s01 * y_m - qx_
            g1 += c * ey + s * fy + s01 * x_m + s11 * y_m - qy_
            g2 += (
                (c * c - s * s) * fie
                + c * s * (fif - eie)
                + w0 * x_m
                + w1 * y_m
                - (c * fiq - s * eiq)
            )
        h_geo[0, 0], h_geo[0, 1], h_geo[0, 2] = h00, h01, h02
        h_geo[1, 0], h_geo[1, 1], h_geo[1, 2] = h01, h11, h12
        h_geo[2, 0], h_geo[2, 1], h_geo[2, 2] = h02, h12, h22
        # Pull towards the prediction: + P (x − x_prior) in the gradient, + P in H.
        e0, e1 = x_m - px0, y_m - py0
        e2 = _ieee_remainder(theta - pth0, _TAU)
        ok, dx, dy, dth = _solve3(
            h00 + p00,
            h01 + p01,
            h02 + p02,
            h11 + p11,
            h12 + p12,
            h22 + p22,
            -(g0 + p00 * e0 + p01 * e1 + p02 * e2),
            -(g1 + p01 * e0 + p11 * e1 + p12 * e2),
            -(g2 + p02 * e0 + p12 * e1 + p22 * e2),
        )
        if not ok:
            return x0.copy(), np.zeros((3, 3)), 0.0, 0.0, 0, False
        x_m, y_m, theta = x_m + dx, y_m + dy, theta + dth
        # Converged before the gate is narrow: go straight to the narrowest step.
        still = abs(dx) + abs(dy) < converged_m and abs(dth) < converged_rad
        k = n_steps - 1 if still and k < n_steps - 2 else k + 1
    x = np.array([x_m, y_m, _ieee_remainder(theta, _TAU)])
    return x, h_geo, sum_wr2, wsum, matched, True


@_jit
def _solve3(
    a00: float,
    a01: float,
    a02: float,
    a11: float,
    a12: float,
    a22: float,
    b0: float,
    b1: float,
    b2: float,
) -> tuple[bool, float, float, float]:
    """`numpy_kernels.solve3` with a success flag first."""
    if not a00 > 0.0:
        return False, 0.0, 0.0, 0.0
    l00 = math.sqrt(a00)
    l10, l20 = a01 / l00, a02 / l00
    d1 = a11 - l10 * l10
    if not d1 > 0.0:
        return False, 0.0, 0.0, 0.0
    l11 = math.sqrt(d1)
    l21 = (a12 - l20 * l10) / l11
    d2 = a22 - l20 * l20 - l21 * l21
    if not d2 > 0.0:
        return False, 0.0, 0.0, 0.0
    l22 = math.sqrt(d2)
    y0 = b0 / l00
    y1 = (b1 - l10 * y0) / l11
    y2 = (b2 - l20 * y0 - l21 * y1) / l22
    x2 = y2 / l22
    x1 = (y1 - l21 * x2) / l11
    x0 = (y0 - l10 * x1 - l20 * x2) / l00
    if not (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2)):
        return False, 0.0, 0.0, 0.0
    return True, x0, x1, x2


# --- corner matching and the rotation vote ------------------------------------------------------


@_jit
def match_corners(
    cur_xy: FloatArray,
    cur_alpha_rad: FloatArray,
    cur_angle_rad: FloatArray,
    ref_xy: FloatArray,
    ref_alpha_rad: FloatArray,
    ref_angle_rad: FloatArray,
    x_pred: FloatArray,
    gate_m: float,
    angle_gate_rad: float,
) -> tuple[IntArray, IntArray]:
    """See `numpy_kernels.match_corners`."""
    nc, nr = cur_xy.shape[0], ref_xy.shape[0]
    if nc == 0 or nr == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    c, s = math.cos(x_pred[2]), math.sin(x_pred[2])
    sin_gate = math.sin(angle_gate_rad)
    d2 = np.empty((nc, nr))
    for i in range(nc):
        px = c * cur_xy[i, 0] - s * cur_xy[i, 1] + x_pred[0]
        py = s * cur_xy[i, 0] + c * cur_xy[i, 1] + x_pred[1]
        for j in range(nr):
            # Line directions are compared modulo π (a normal may flip with the origin's side).
            ok = abs(cur_angle_rad[i] - ref_angle_rad[j]) < angle_gate_rad
            for col in range(2):
                da = cur_alpha_rad[i, col] + x_pred[2] - ref_alpha_rad[j, col]
                ok = ok and abs(math.sin(da)) < sin_gate
            dx, dy = px - ref_xy[j, 0], py - ref_xy[j, 1]
            d2[i, j] = dx * dx + dy * dy if ok else np.inf
    best_ref = np.empty(nc, np.intp)
    for i in range(nc):
        best_ref[i] = np.argmin(d2[i])
    best_cur = np.empty(nr, np.intp)
    for j in range(nr):
        best_cur[j] = np.argmin(d2[:, j])
    count = 0
    ci = np.empty(nc, np.intp)
    ri = np.empty(nc, np.intp)
    for i in range(nc):
        j = best_ref[i]
        if best_cur[j] == i and d2[i, j] < gate_m * gate_m:
            ci[count], ri[count] = i, j
            count += 1
    return ci[:count].copy(), ri[:count].copy()


@_jit
def consistent_pairs(src: FloatArray, dst: FloatArray, inlier_m: float) -> BoolArray:
    """See `numpy_kernels.consistent_pairs`."""
    m = src.shape[0]
    mask = np.zeros(m, np.bool_)
    if m < 2:
        return mask
    inlier2 = inlier_m * inlier_m
    norm = inlier_m * inlier_m * (m + 1)
    err2 = np.empty(m)
    best_score = -np.inf
    best_a = -1
    best_theta = best_tx = best_ty = 0.0
    for a in range(m):
        for b in range(a + 1, m):
            dsx, dsy = src[b, 0] - src[a, 0], src[b, 1] - src[a, 1]
            ddx, ddy = dst[b, 0] - dst[a, 0], dst[b, 1] - dst[a, 1]
            len_s, len_d = _norm(dsx, dsy), _norm(ddx, ddy)
            # Pairs whose two chords differ in length cannot be the same rigid pair.
            if not (abs(len_s - len_d) < 2.0 * inlier_m and len_s > 2.0 * inlier_m):
                continue
            theta = math.atan2(dsx * ddy - dsy * ddx, dsx * ddx + dsy * ddy)
            cos, sin = math.cos(theta), math.sin(theta)
            msx, msy = 0.5 * (src[a, 0] + src[b, 0]), 0.5 * (src[a, 1] + src[b, 1])
            mdx, mdy = 0.5 * (dst[a, 0] + dst[b, 0]), 0.5 * (dst[a, 1] + dst[b, 1])
            tx = mdx - (cos * msx - sin * msy)
            ty = mdy - (sin * msx + cos * msy)
            count = 0
            total = 0.0
            for q in range(m):
                ex = cos * src[q, 0] - sin * src[q, 1] + tx - dst[q, 0]
                ey = sin * src[q, 0] + cos * src[q, 1] + ty - dst[q, 1]
                err2[q] = ex * ex + ey * ey
                if err2[q] < inlier2:
                    count += 1
                    total += err2[q]
            score = count - total / norm
            if score > best_score:
                best_score, best_a = score, a
                best_theta, best_tx, best_ty = theta, tx, ty
    if best_a < 0:
        return mask
    cos, sin = math.cos(best_theta), math.sin(best_theta)
    for q in range(m):
        ex = cos * src[q, 0] - sin * src[q, 1] + best_tx - dst[q, 0]
        ey = sin * src[q, 0] + cos * src[q, 1] + best_ty - dst[q, 1]
        mask[q] = ex * ex + ey * ey < inlier2
    return mask


@_jit
def rotation_vote(
    cur_alpha_rad: FloatArray,
    cur_length_m: FloatArray,
    ref_alpha_rad: FloatArray,
    ref_length_m: FloatArray,
    theta_pred_rad: float,
    window_rad: float,
    sigma_rad: float,
    length_cap_m: float,
) -> float:
    """See `numpy_kernels.rotation_vote`."""
    nc, nr = cur_alpha_rad.shape[0], ref_alpha_rad.shape[0]
    if nc == 0 or nr == 0:
        return theta_pred_rad
    step = 0.5 * sigma_rad
    n_half = int(np.rint(window_rad / step))
    pad = math.ceil(3.0 * sigma_rad / step)
    size = 2 * (n_half + pad) + 2
    low = np.zeros(size)  # each vote's share at its lower grid node ...
    high = np.zeros(size)  # ... and at its upper one
    reach = window_rad + 3.0 * sigma_rad
    inv_step = 1.0 / step
    votes = 0
    for i in range(nc):
        wc = min(cur_length_m[i], length_cap_m)
        for j in range(nr):
            d = ref_alpha_rad[j] - cur_alpha_rad[i] - theta_pred_rad
            # The offset from the prediction, wrapped to (−π/2, π/2].
            d = _pymod(d + 0.5 * np.pi, np.pi) - 0.5 * np.pi
            if not abs(d) < reach:
                continue
            w = wc * min(ref_length_m[j], length_cap_m)
            at = d * inv_step + (n_half + pad)
            i0 = int(at)
            frac = at - i0
            low[i0] += w * (1.0 - frac)
            high[i0 + 1] += w * frac
            votes += 1
    if votes == 0:
        return theta_pred_rad
    hist = low + high
    kernel = np.empty(2 * pad + 1)
    scale = step / sigma_rad
    for q in range(2 * pad + 1):
        u = (q - pad) * scale
        kernel[q] = math.exp(-0.5 * (u * u))
    # np.convolve(hist, kernel, "same")[pad : pad + 2 n_half + 1], the kernel symmetric.
    n_score = 2 * n_half + 1
    score = np.zeros(n_score)
    for q in range(n_score):
        centre = q + pad
        total = 0.0
        for t in range(2 * pad + 1):
            h = centre + t - pad
            if 0 <= h < size:
                total += hist[h] * kernel[t]
        score[q] = total
    k = int(np.argmax(score))
    offset = (k - n_half) * step
    # Parabolic refinement of the peak between its neighbours.
    if 0 < k < n_score - 1:
        s0, s1, s2 = score[k - 1], score[k], score[k + 1]
        den = s0 - 2.0 * s1 + s2
        off = 0.5 * (s0 - s2) / den if den < 0.0 else 0.0
        return theta_pred_rad + offset + off * step
    return theta_pred_rad + offset


__all__ = [
    "COL_J",
    "COL_NX",
    "COL_NY",
    "COL_R",
    "COL_RHO",
    "COL_RHO2",
    "COL_W",
    "COL_W2",
    "NAME",
    "break_before",
    "build_index",
    "consistent_pairs",
    "corner_sums",
    "extract",
    "find_corners",
    "fit_lines",
    "is_ring",
    "local_normals",
    "lookup",
    "match_corners",
    "register",
    "rotation_vote",
    "seam_shift",
    "split",
    "valid_points",
]


# --- a scan's points and features, whole ----------------------------------------------------------


@_jit
def valid_points(
    ranges_m: FloatArray, angles_rad: FloatArray, valid: BoolArray, max_range_m: float
) -> tuple[BoolArray, FloatArray, FloatArray, float]:
    """See `numpy_kernels.valid_points`."""
    n = ranges_m.shape[0]
    ok = np.zeros(n, np.bool_)
    m = 0
    for i in range(n):
        r, a = ranges_m[i], angles_rad[i]
        if valid[i] and math.isfinite(r) and math.isfinite(a) and r > 0.0 and r < max_range_m:
            ok[i] = True
            m += 1
    xy = np.empty((m, 2))
    angles = np.empty(m)
    q = 0
    for i in range(n):
        if ok[i]:
            r, a = ranges_m[i], angles_rad[i]
            xy[q, 0], xy[q, 1] = r * math.cos(a), r * math.sin(a)
            angles[q] = a
            q += 1
    total = 0.0
    for q in range(m - 1):
        x = angles[q + 1] - angles[q] + math.pi
        total += abs((x if 0.0 <= x < _TAU else _pymod(x, _TAU)) - math.pi)
    return ok, xy, angles, total / (m - 1) if m > 1 else 0.0


@_jit
def seam_shift(xy: FloatArray, breaks: BoolArray) -> int:
    """See `numpy_kernels.seam_shift`."""
    n = xy.shape[0]
    for i in range(n):
        if breaks[i]:
            return i
    best, best_d2 = 0, -1.0
    for i in range(n):
        dx, dy = xy[i, 0] - xy[0, 0], xy[i, 1] - xy[0, 1]
        d2 = dx * dx + dy * dy
        if d2 > best_d2:
            best, best_d2 = i, d2
    return best


@_jit
def extract(
    xy: FloatArray,
    angles_rad: FloatArray,
    lambda_rad: float,
    sigma_m: float,
    split_tol_m: float,
    split_tol_per_m: float,
    segment_min_points: int,
    segment_min_length_m: float,
    max_points_between: int,
    corner_min_angle_rad: float,
    corner_max_gap_m: float,
    corner_sigma_floor_m: float,
) -> tuple[
    FloatArray,
    int,
    tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    IntArray,
    IntArray,
    IntArray,
    IntArray,
    tuple[FloatArray, FloatArray, FloatArray, FloatArray],
]:
    """See `numpy_kernels.extract`."""
    n = xy.shape[0]
    ring = is_ring(angles_rad)
    breaks = break_before(xy, angles_rad, lambda_rad, sigma_m, ring)
    closed = False
    shift = 0
    if ring:
        shift = seam_shift(xy, breaks)
        if shift:
            rolled = np.empty_like(xy)
            rolled_breaks = np.empty_like(breaks)
            for i in range(n):
                j = (i + shift) % n
                rolled[i, 0], rolled[i, 1] = xy[j, 0], xy[j, 1]
                rolled_breaks[i] = breaks[j]
            xy, breaks = rolled, rolled_breaks
        closed = not breaks[0]
        breaks[0] = True
    cluster_start = np.flatnonzero(breaks)
    cluster_stop = np.empty_like(cluster_start)
    if n:
        cluster_stop[:-1] = cluster_start[1:]
        cluster_stop[-1] = n
    start, stop = split(
        xy, cluster_start, cluster_stop, split_tol_m, split_tol_per_m, segment_min_points
    )
    alpha, rho, cov, sigma, first_xy, last_xy = fit_lines(xy, start, stop, sigma_m)
    keep = np.zeros(start.shape[0], np.bool_)
    for j in range(start.shape[0]):
        length = math.hypot(last_xy[j, 0] - first_xy[j, 0], last_xy[j, 1] - first_xy[j, 1])
        keep[j] = length >= segment_min_length_m and sigma[j] <= split_tol_m
    alpha, rho, cov, sigma = alpha[keep], rho[keep], cov[keep], sigma[keep]
    first_xy, last_xy = first_xy[keep], last_xy[keep]
    start, stop = start[keep], stop[keep]
    k = start.shape[0]
    # Corner candidates: consecutive lines of one cluster, at most a few points apart.
    cluster_id = np.cumsum(breaks) - 1
    first = np.empty(k + 1, np.intp)
    second = np.empty(k + 1, np.intp)
    count = 0
    for j in range(k - 1):
        if (
            cluster_id[start[j + 1]] == cluster_id[stop[j] - 1]
            and start[j + 1] - stop[j] <= max_points_between
        ):
            first[count], second[count] = j, j + 1
            count += 1
    if closed and k > 2 and start[0] + n - stop[k - 1] <= max_points_between:
        first[count], second[count] = k - 1, 0
        count += 1
    first, second = first[:count].copy(), second[:count].copy()
    corners = find_corners(
        alpha,
        rho,
        cov,
        first_xy,
        last_xy,
        first,
        second,
        corner_min_angle_rad,
        corner_max_gap_m,
        corner_sigma_floor_m,
    )
    return (
        xy,
        shift,
        (alpha, rho, cov, sigma, first_xy, last_xy),
        start,
        stop,
        first,
        second,
        corners,
    )


# --- the information's eigen decomposition ------------------------------------------------------


@_jit
def eigh3(m: FloatArray) -> tuple[FloatArray, FloatArray]:
    """`numpy_kernels.eigh3` by cyclic Jacobi rotations: LAPACK's routine, called from numpy
    on a 3×3, costs tens of µs per scan in its wrappers; a handful of rotations cost less than
    one µs, and Jacobi is as accurate (every eigenvalue to a few ulps of the largest)."""
    a = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            a[i, j] = 0.5 * (m[i, j] + m[j, i])
    vec = np.eye(3)
    if not np.isfinite(a).all():
        return np.full(3, np.nan), vec
    for _sweep in range(32):  # converges quadratically: 3×3 needs about five sweeps
        off = a[0, 1] * a[0, 1] + a[0, 2] * a[0, 2] + a[1, 2] * a[1, 2]
        if off == 0.0 or off <= 1e-36 * (a[0, 0] * a[0, 0] + a[1, 1] * a[1, 1] + a[2, 2] * a[2, 2]):
            break
        for p in range(2):
            for q in range(p + 1, 3):
                apq = a[p, q]
                if apq == 0.0:
                    continue
                # The rotation that zeroes a[p, q] (Numerical Recipes §11.1, the smaller angle).
                theta = (a[q, q] - a[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                a[p, p] -= t * apq
                a[q, q] += t * apq
                a[p, q] = a[q, p] = 0.0
                r = 3 - p - q  # the third index
                arp, arq = a[r, p], a[r, q]
                a[r, p] = a[p, r] = c * arp - s * arq
                a[r, q] = a[q, r] = s * arp + c * arq
                for k in range(3):
                    vkp, vkq = vec[k, p], vec[k, q]
                    vec[k, p] = c * vkp - s * vkq
                    vec[k, q] = s * vkp + c * vkq
    lam = np.array([a[0, 0], a[1, 1], a[2, 2]])
    order = np.argsort(lam)
    lam_sorted = lam[order]
    out = np.empty((3, 3))
    for j in range(3):
        col = order[j]
        largest = vec[0, col]
        for k in range(1, 3):
            if abs(vec[k, col]) > abs(largest):
                largest = vec[k, col]
        sign = -1.0 if largest < 0.0 else 1.0
        for k in range(3):
            out[k, j] = sign * vec[k, col]
    return lam_sorted, out


@_jit
def covariance_from_eigen(
    lam: FloatArray,
    vec: FloatArray,
    lever_outer: FloatArray,
    noise_scale: float,
    degenerate_ratio: float,
    degenerate_sigma_m: float,
) -> tuple[FloatArray, bool]:
    """`numpy_kernels.covariance_from_eigen`: V diag(var) Vᵀ written out."""
    strongest = max(lam[2], 1e-12)
    var = np.empty(3)
    weak = False
    for k in range(3):
        if lam[k] <= strongest * degenerate_ratio:
            var[k] = degenerate_sigma_m**2
            weak = True
        else:
            var[k] = noise_scale**2 / max(lam[k], 1e-300)
    cov = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            total = 0.0
            for k in range(3):
                total += vec[i, k] * var[k] * vec[j, k]
            cov[i, j] = total / lever_outer[i, j]
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = 0.5 * (cov[i, j] + cov[j, i])
    return out, weak
