"""The reference kernels: whole-array numpy, the arithmetic the estimator has always run.

Each function here has a compiled twin of the same name and signature in `numba_kernels`; the
two agree to 1e-9 (tests/estimator/test_kernels.py). Inputs are C-contiguous float64 (points
(n, 2), angles (n,)) and intp index arrays: the callers in `estimator/` make them so.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import numpy.typing as npt

from estimator.solve import prior_step, solve3_floats

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]
ComplexArray = npt.NDArray[np.complex128]

NAME = "numpy"

_NO_INDEX = np.iinfo(np.intp).max

# Rows of a line index's table (see `estimator.line_index`, which re-exports them).
COL_NX, COL_NY, COL_J, COL_R, COL_RHO, COL_RHO2, COL_W2, COL_W = range(8)
N_COLS = 8
# Position of the sentinel (no reference at a bearing): farther than any gate.
FAR_M = 1e9


# --- segmentation -------------------------------------------------------------------------------


def wrapped_steps(a_rad: FloatArray, b_rad: FloatArray) -> FloatArray:
    """|b − a| wrapped to [0, π]."""
    return np.asarray(np.abs(np.remainder(b_rad - a_rad + np.pi, 2.0 * np.pi) - np.pi))


def break_before(
    xy: FloatArray, angles_rad: FloatArray, lambda_rad: float, sigma_m: float, ring: bool
) -> BoolArray:
    """See `estimator.segments.break_before`."""
    n = xy.shape[0]
    out = np.ones(n, dtype=bool)
    if n < 2:
        return out
    # Pair i is (i−1, i); pair 0 is (n−1, 0), the seam, used only for a ring.
    prev = np.concatenate((xy[-1:], xy[:-1]))
    d = xy - prev
    gap_m = np.hypot(d[:, 0], d[:, 1])
    dphi = wrapped_steps(np.concatenate((angles_rad[-1:], angles_rad[:-1])), angles_rad)
    r_prev = np.hypot(prev[:, 0], prev[:, 1])
    # Beams λ or more apart can never be one surface (the formula's denominator ends there).
    room = np.maximum(np.sin(lambda_rad - np.minimum(dphi, lambda_rad)), 1e-9)
    out = (gap_m > r_prev * np.sin(dphi) / room + 3.0 * sigma_m) | (dphi >= lambda_rad)
    if not ring:
        out[0] = True
    return np.asarray(out)


def is_ring(angles_rad: FloatArray) -> bool:
    """See `estimator.segments.is_ring`."""
    if angles_rad.shape[0] < 3:
        return False
    steps = wrapped_steps(angles_rad[:-1], angles_rad[1:])
    moving = steps[steps > 1e-9]
    if moving.size == 0:
        return False
    return bool(2.0 * math.pi - float(steps.sum()) <= 1.5 * float(moving.min()))


def split(
    xy: FloatArray,
    starts: IntArray,
    stops: IntArray,
    tol_m: float,
    tol_per_m: float,
    min_points: int,
) -> tuple[IntArray, IntArray]:
    """See `estimator.segments.split` (all segments of one level at once)."""
    done_s: list[IntArray] = []
    done_e: list[IntArray] = []
    s, e = starts.astype(np.intp), stops.astype(np.intp)
    keep = e - s >= min_points
    s, e = s[keep], e[keep]
    x, y = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
    r = np.hypot(x, y)
    while s.size:
        length = e - s
        offsets = np.cumsum(length) - length
        seg = np.repeat(np.arange(s.size), length)
        idx = np.arange(offsets[-1] + length[-1]) - (offsets - s).take(seg)
        ax, ay = x.take(s), y.take(s)
        cx, cy = x.take(e - 1) - ax, y.take(e - 1) - ay
        # c × (p − a) is the distance to the chord c times its length |c|. In real arithmetic,
        # not as Im(conj(c)·(p − a)): numpy's complex product fuses multiply and add where the
        # CPU can, and the farthest of two points equally far (a clean scene's symmetry) would
        # then depend on the CPU.
        dist = np.abs(
            cx.take(seg) * (y.take(idx) - ay.take(seg))
            - cy.take(seg) * (x.take(idx) - ax.take(seg))
        )
        dmax = np.maximum.reduceat(dist, offsets)
        tol = (tol_m + tol_per_m * 0.5 * (r.take(s) + r.take(e - 1))) * np.hypot(cx, cy)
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


# --- lines and corners --------------------------------------------------------------------------


def fit_lines(
    xy: FloatArray, start: IntArray, stop: IntArray, noise_floor_m: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """See `estimator.lines.fit_lines`: (alpha, rho, cov, sigma, first_xy, last_xy)."""
    n_pts = xy.shape[0]
    # Prefix sums of x, y, x², y², xy: every segment's moments from two gathers. Rows, not
    # columns: a cumulative sum along contiguous rows is the cheaper one.
    moments = np.empty((5, n_pts))
    moments[:2] = xy.T
    np.multiply(moments[:2], moments[:2], out=moments[2:4])
    np.multiply(moments[0], moments[1], out=moments[4])
    prefix = np.zeros((5, n_pts + 1))
    np.cumsum(moments, axis=1, out=prefix[:, 1:])
    sums = prefix.take(stop, axis=1) - prefix.take(start, axis=1)
    n = (stop - start).astype(np.float64)
    mx, my = sums[0] / n, sums[1] / n
    sxx = np.maximum(sums[2] - n * mx * mx, 0.0)
    syy = np.maximum(sums[3] - n * my * my, 0.0)
    sxy = sums[4] - n * mx * my
    # Minor-eigenvector angle of [[sxx, sxy], [sxy, syy]], turned to point away from the
    # origin (ρ ≥ 0).
    alpha = 0.5 * np.arctan2(-2.0 * sxy, syy - sxx)
    c, s = np.cos(alpha), np.sin(alpha)
    sign = np.where(c * mx + s * my < 0.0, -1.0, 1.0)
    c *= sign
    s *= sign
    alpha = np.arctan2(s, c)
    rho = c * mx + s * my
    half_trace = 0.5 * (sxx + syy)
    root = np.sqrt(0.25 * (sxx - syy) ** 2 + sxy * sxy)
    lam_min = np.maximum(half_trace - root, 0.0)
    lam_max = np.maximum(half_trace + root, 1e-12)
    sigma = np.sqrt(lam_min / np.maximum(n - 2.0, 1.0))
    var_pt = np.maximum(sigma, noise_floor_m) ** 2
    d_dot_c = c * my - s * mx
    var_a = var_pt / lam_max
    cross = d_dot_c * var_a
    cov = np.stack((var_a, cross, cross, var_pt / n + d_dot_c * cross), axis=1).reshape(-1, 2, 2)
    # Both end points projected on their lines in one pass.
    k = n.shape[0]
    ends = xy.take(np.concatenate((start, stop - 1)), axis=0)
    cc, ss, rr = np.concatenate((c, c)), np.concatenate((s, s)), np.concatenate((rho, rho))
    dist = ends[:, 0] * cc + ends[:, 1] * ss - rr
    feet = ends - dist[:, None] * np.column_stack((cc, ss))
    return alpha, rho, cov, sigma, feet[:k], feet[k:]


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
    """See `estimator.corners.find_corners`: (xy (m, 2), cov (m, 2, 2), angle (m,),
    alpha (m, 2)) of the corners found among the candidate pairs."""
    empty = (np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0), np.zeros((0, 2)))
    if first.size == 0:
        return empty
    a1, a2 = alpha_rad[first], alpha_rad[second]
    c1, s1, c2, s2 = np.cos(a1), np.sin(a1), np.cos(a2), np.sin(a2)
    # |sin| of the angle between the normals is the determinant of the 2×2 system.
    det = c1 * s2 - s1 * c2
    angle = np.arcsin(np.minimum(np.abs(det), 1.0))
    ok = angle >= min_angle_rad
    if not ok.any():
        return empty
    r1, r2 = rho_m[first], rho_m[second]
    inv_det = 1.0 / np.where(ok, det, 1.0)  # near-parallel pairs are already rejected
    x, y = crossing(c1, s1, r1, c2, s2, r2, inv_det)
    last, nxt = last_xy[first], first_xy[second]
    ok &= np.hypot(x - last[:, 0], y - last[:, 1]) <= max_gap_m
    ok &= np.hypot(x - nxt[:, 0], y - nxt[:, 1]) <= max_gap_m
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return empty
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
        lc = line_cov[line_idx]
        var = d_dot_p * d_dot_p * lc[:, 0, 0] - 2.0 * d_dot_p * lc[:, 0, 1] + lc[:, 1, 1]
        cov[:, 0, 0] += var * col_x * col_x
        cov[:, 0, 1] += var * col_x * col_y
        cov[:, 1, 1] += var * col_y * col_y
    cov[:, 1, 0] = cov[:, 0, 1]
    cov[:, 0, 0] += sigma_floor_m**2
    cov[:, 1, 1] += sigma_floor_m**2
    return xy, cov, angle[idx], a


def crossing(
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


# --- the keyframe's line index ------------------------------------------------------------------

# Not tunable, so constants rather than `SegmentParams` fields:
# a beam spacing below this (0.006°, finer than any 2-D lidar) is taken as this, so that a
# degenerate scan (all beams at one angle) cannot make the bins or the normals' window infinite;
MIN_SPACING_RAD = 1e-4
# the neighbourhood fitted for a local normal spans at least this many beams either side (the
# fewest whose fit says more than their noise), whatever `SegmentParams.normal_window_rad` gives;
NORMAL_MIN_BEAMS = 3
# a bearing bin whose nearest reference point is more than this many beam spacings away is a
# gap in the reference (no constraint there), not a neighbour one or two dropped beams away.
GAP_SPACINGS = 2.0


def local_normals(
    xy: FloatArray,
    spacing_rad: float,
    radius_m: float,
    planarity: float,
    window_rad: float,
    at: IntArray,
) -> tuple[ComplexArray, FloatArray, BoolArray]:
    """See `estimator.line_index.local_normals` (`at`: the points wanted)."""
    centre_i = at
    if centre_i.size == 0:
        return np.zeros(0, complex), np.zeros(0), np.zeros(0, bool)
    half = max(NORMAL_MIN_BEAMS, round(window_rad / max(spacing_rad, MIN_SPACING_RAD)))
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
    """See `estimator.line_index.LineIndex.build`: (bin width, candidates, nearest, complex
    positions, table) of the points `xy` with their lines (start, stop, α, ρ)."""
    n = xy.shape[0]
    x, y = xy[:, 0], xy[:, 1]
    table = np.zeros((N_COLS, n + 1))
    gap = np.hypot(np.diff(x), np.diff(y))
    near = np.minimum(np.append(gap, np.inf), np.insert(gap, 0, np.inf))
    table[COL_W, :n] = near < max_gap_m + gap_spacings * spacing_rad * np.hypot(x, y)
    # The points of each line (idx), and each one's line.
    length = stop - start
    line = np.repeat(np.arange(start.shape[0]), length)
    offsets = np.cumsum(length) - length
    idx = np.arange(int(length.sum())) - np.repeat(offsets - start, length)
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
    if start.shape[0] > 1:
        # A split point between two lines is their corner, well defined in both axes.
        off_line[stop[:-1][start[1:] - stop[:-1] == 1]] = False
    at = np.flatnonzero(off_line)
    normal, rho, straight = local_normals(
        xy, spacing_rad, normal_radius_m, planarity, window_rad, at
    )
    at = at[straight]
    table[COL_NX, at] = normal[straight].real
    table[COL_NY, at] = normal[straight].imag
    table[COL_RHO, at] = rho[straight]
    table[COL_W2, at] = 0.0
    if start.shape[0]:
        table[COL_NX, idx] = np.cos(alpha_rad)[line]
        table[COL_NY, idx] = np.sin(alpha_rad)[line]
        table[COL_RHO, idx] = rho_m[line]
        table[COL_RHO2, idx] = 0.0
        table[COL_W2, idx] = 0.0
        table[COL_W, idx] = 1.0
    bearing = np.arctan2(y, x)
    # Stable, so that points at one bearing (rare) keep their beam order in both kernels.
    order = np.argsort(bearing, kind="stable")
    bearing = bearing[order]
    table[:, :n] = table[:, order]
    pos = np.full(n + 1, FAR_M, dtype=np.complex128)
    pos[:n] = x[order] + 1j * y[order]
    if n < 2:
        none = np.full(9, n, np.intp)
        return 1.0, np.full((9, 3), n, np.intp), none, pos, table
    spacing = max(spacing_rad, MIN_SPACING_RAD)
    width = 0.5 * spacing
    n_bins = int(np.ceil(2.0 * np.pi / width))
    centres = -np.pi + (np.arange(n_bins + 1) % n_bins + 0.5) * width
    # Bearings padded by one turn either side so that the ±π cut needs no special case.
    padded = np.concatenate((bearing - 2.0 * np.pi, bearing, bearing + 2.0 * np.pi))
    k = np.searchsorted(padded, centres)
    d_lo, d_hi = centres - padded[k - 1], padded[k] - centres
    nearest = np.where(d_lo <= d_hi, k - 1, k) % n
    candidates = np.stack(((nearest - 1) % n, nearest, (nearest + 1) % n), axis=1)
    candidates[np.minimum(d_lo, d_hi) > GAP_SPACINGS * spacing] = n
    return width, candidates, np.ascontiguousarray(candidates[:, 1]), pos, table


def lookup(
    pos: ComplexArray,
    table: FloatArray,
    candidates: IntArray,
    nearest: IntArray,
    bin_width_rad: float,
    xy: ComplexArray,
    nearest_of_three: bool,
) -> FloatArray:
    """See `estimator.line_index.LineIndex.lookup`: (N_COLS, n) gathered constraints."""
    # Bins from 0 to n_bins inclusive (+π lands in the extra bin): no modulo needed.
    # `take` rather than fancy indexing: several times faster on arrays of this size.
    bins = ((np.angle(xy) + np.pi) * (1.0 / bin_width_rad)).astype(np.intp)
    if nearest_of_three:
        cand = candidates.take(bins, axis=0)
        # |complex| is one vectorised call here, cheaper than the squared norm's three.
        dist = np.abs(pos.take(cand) - xy[:, None])
        best = cand.ravel().take(dist.argmin(axis=1) + np.arange(0, 3 * xy.shape[0], 3))
    else:
        best = nearest.take(bins)
    return np.asarray(table.take(best, axis=1))


# --- registration -------------------------------------------------------------------------------


def corner_sums(src: FloatArray, dst: FloatArray, info: FloatArray) -> FloatArray:
    """The 15 sums of `estimator.registration.CornerTerms` (empty for no pairs)."""
    if src.shape[0] == 0:
        return np.zeros(0)
    e = src
    f = np.column_stack((-src[:, 1], src[:, 0]))
    ie = np.einsum("mij,mj->mi", info, e)  # I e
    if_ = np.einsum("mij,mj->mi", info, f)  # I f
    iq = np.einsum("mij,mj->mi", info, dst)  # I q
    s_i = info.sum(axis=0)
    return np.array(
        (
            *s_i[0].tolist(),  # Σ I (row 0, row 1)
            *s_i[1].tolist(),
            *ie.sum(axis=0).tolist(),  # E = Σ I e
            *if_.sum(axis=0).tolist(),  # F = Σ I f
            *iq.sum(axis=0).tolist(),  # Q = Σ I q
            float(np.sum(f * if_)),  # Σ fᵀ I f
            float(np.sum(f * ie)),  # Σ fᵀ I e
            float(np.sum(e * ie)),  # Σ eᵀ I e
            float(np.sum(f * iq)),  # Σ fᵀ I q
            float(np.sum(e * iq)),  # Σ eᵀ I q
        )
    )


def corner_system(
    sums: tuple[float, ...], x_m: float, y_m: float, theta_rad: float
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """Upper triangle of H (h00, h01, h02, h11, h12, h22) and g (g0, g1, g2) of the corner
    residuals at (x_m, y_m, theta_rad), from `corner_sums`."""
    (s00, s01, _, s11, ex, ey, fx, fy, qx, qy, fif, fie, eie, fiq, eiq) = sums
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    # I·∂r/∂θ summed: c F − s E.
    w0, w1 = c * fx - s * ex, c * fy - s * ey
    h22 = c * c * fif - 2.0 * c * s * fie + s * s * eie
    # Σ I r = c E + s F + (Σ I) t − Q.
    g0 = c * ex + s * fx + s00 * x_m + s01 * y_m - qx
    g1 = c * ey + s * fy + s01 * x_m + s11 * y_m - qy
    g2 = (c * c - s * s) * fie + c * s * (fif - eie) + w0 * x_m + w1 * y_m - (c * fiq - s * eiq)
    return s00, s01, w0, s11, w1, h22, g0, g1, g2


# The Cholesky solve in plain floats is the one the estimator always used.
solve3 = solve3_floats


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
    """Gauss-Newton point-to-line registration (see `estimator.registration.register`).

    Args:
        query_xy: (n, 2) the current scan's points.
        pos, table, candidates, nearest, bin_width_rad: the keyframe's line index.
        x0, x_prior, prior_info: the start, the prediction and its (3, 3) information.
        sums: the corner terms' `corner_sums` (empty: no corners).
        gate2, kscale: per schedule step, the squared gate and σ²/k² of the Cauchy kernel.
        steps: the schedule steps to run; from step `fine_from` on, the nearest of three.
        sigma2: the nominal point variance.
        converged_m, converged_rad: a step this small goes straight to the last one.

    Returns:
        x (3,), the geometry's information (3, 3) at the last iteration, Σ w r², Σ w, the
        points associated at the last iteration, and False if a solve failed (x is then x0).
    """
    n = query_xy.shape[0]
    # The points as complex numbers x + iy (a free view): rotating and moving them is then
    # one multiply and one add, the bearing one `angle`.
    query = query_xy.view(np.complex128)[:, 0]
    # The clutter points' second residual (along y): Jacobian (0, 1, (Rq)_x), residual r₂.
    second = np.zeros((4, n))
    second[1] = 1.0
    x_m, y_m, theta = x0.tolist()
    # The 3×3 algebra of an iteration runs in plain floats: numpy's per-call cost would be
    # most of it.
    (p00, p01, p02), (_, p11, p12), (_, _, p22) = prior_info.tolist()
    px0, py0, pth0 = x_prior.tolist()
    corner = tuple(sums.tolist())
    h_geo = (0.0,) * 9
    weight = np.zeros(n)
    sum_wr2 = 0.0
    k = 0
    n_steps = steps.shape[0]
    while k < n_steps:
        it = int(steps[k])
        rq = query * complex(math.cos(theta), math.sin(theta))
        p = rq + complex(x_m, y_m)
        # Gathered afresh; its rows 0-3 become (nx, ny, ∂r/∂θ, r) of the point-to-line terms.
        row = lookup(pos, table, candidates, nearest, bin_width_rad, p, it >= fine_from)
        nx, ny, w2 = row[COL_NX], row[COL_NY], row[COL_W2]
        px, py, rqx = p.real, p.imag, rq.real
        # Along the (first) normal; for a point on no line also along y (second residual).
        r = np.subtract(nx * px + ny * py, row[COL_RHO], out=row[COL_R])
        np.subtract(ny * rqx, nx * rq.imag, out=row[COL_J])
        r2 = np.multiply(w2, py - row[COL_RHO2], out=second[3])
        second[2] = rqx
        d2 = r * r + r2 * r2
        # Cauchy IRLS weight in units of the nominal point noise, zero beyond the gate:
        # 1 / (σ² (1 + d²/k²)).
        weight = (row[COL_W] * (d2 < gate2[it])) / (d2 * kscale[it] + sigma2)
        lhs = row[:4]
        hg = ((lhs * weight) @ lhs.T + (second * (weight * w2)) @ second.T).tolist()
        (h00, h01, h02, g0), (_, h11, h12, g1), (_, _, h22, g2), (_, _, _, sum_wr2) = hg
        if corner:
            c00, c01, c02, c11, c12, c22, cg0, cg1, cg2 = corner_system(corner, x_m, y_m, theta)
            h00, h01, h02, g0 = h00 + c00, h01 + c01, h02 + c02, g0 + cg0
            h11, h12, g1 = h11 + c11, h12 + c12, g1 + cg1
            h22, g2 = h22 + c22, g2 + cg2
        h_geo = (h00, h01, h02, h01, h11, h12, h02, h12, h22)
        # Pull towards the prediction: + P (x − x_prior) in the gradient, + P in H.
        e0, e1 = x_m - px0, y_m - py0
        e2 = math.remainder(theta - pth0, math.tau)
        step = prior_step(
            (h00, h01, h02, h11, h12, h22),
            (g0, g1, g2),
            (p00, p01, p02, p11, p12, p22),
            (e0, e1, e2),
        )
        if step is None:
            return x0.copy(), np.zeros((3, 3)), 0.0, 0.0, 0, False
        dx, dy, dth = step
        x_m, y_m, theta = x_m + dx, y_m + dy, theta + dth
        # Converged before the gate is narrow: go straight to the narrowest step.
        still = abs(dx) + abs(dy) < converged_m and abs(dth) < converged_rad
        k = n_steps - 1 if still and k < n_steps - 2 else k + 1
    wsum = float(weight.sum())
    matched = int(np.count_nonzero(weight))
    x = np.array([x_m, y_m, math.remainder(theta, math.tau)])
    return x, np.array(h_geo).reshape(3, 3), sum_wr2, wsum, matched, True


# --- corner matching and the rotation vote ------------------------------------------------------


@functools.lru_cache(maxsize=64)
def _pairs_of(m: int) -> tuple[IntArray, IntArray]:
    """Every pair (a, b), a < b, of m items: cached, as `np.triu_indices` costs more than the
    whole consistency check of a few matches. Read-only (shared between calls)."""
    ia, ib = np.triu_indices(m, k=1)
    ia.flags.writeable = ib.flags.writeable = False
    return ia, ib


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
    """See `estimator.matching.match_corners`: indices of the matched pairs."""
    empty = np.zeros(0, np.intp)
    if cur_xy.shape[0] == 0 or ref_xy.shape[0] == 0:
        return empty, empty
    c, s = math.cos(float(x_pred[2])), math.sin(float(x_pred[2]))
    p = np.column_stack(
        (
            c * cur_xy[:, 0] - s * cur_xy[:, 1] + x_pred[0],
            s * cur_xy[:, 0] + c * cur_xy[:, 1] + x_pred[1],
        )
    )
    d2 = np.sum((p[:, None, :] - ref_xy[None, :, :]) ** 2, axis=2)
    # Line directions are compared modulo π (a normal may flip with the side of the origin).
    da = cur_alpha_rad[:, None, :] + x_pred[2] - ref_alpha_rad[None, :, :]
    dir_ok = np.all(np.abs(np.sin(da)) < np.sin(angle_gate_rad), axis=2)
    shape_ok = np.abs(cur_angle_rad[:, None] - ref_angle_rad[None, :]) < angle_gate_rad
    d2 = np.where(dir_ok & shape_ok, d2, np.inf)
    best_ref = np.argmin(d2, axis=1)
    best_cur = np.argmin(d2, axis=0)
    i = np.arange(cur_xy.shape[0])
    ok = (best_cur[best_ref] == i) & (d2[i, best_ref] < gate_m * gate_m)
    return i[ok], best_ref[ok]


def consistent_pairs(src: FloatArray, dst: FloatArray, inlier_m: float) -> BoolArray:
    """See `estimator.matching.consistent_pairs`: the inlier mask of the best rigid set."""
    m = src.shape[0]
    mask = np.zeros(m, dtype=bool)
    if m < 2:
        return mask
    ia, ib = _pairs_of(m)
    # Pairs whose two chords differ in length cannot be the same rigid pair.
    len_s = np.hypot(*(src[ib] - src[ia]).T)
    len_d = np.hypot(*(dst[ib] - dst[ia]).T)
    good = (np.abs(len_s - len_d) < 2.0 * inlier_m) & (len_s > 2.0 * inlier_m)
    ia, ib = ia[good], ib[good]
    if ia.size == 0:
        return mask
    src_a, src_b, dst_a, dst_b = src[ia], src[ib], dst[ia], dst[ib]
    # The rigid transform of each two pairs (see `estimator.solve.rigid_from_two_pairs`).
    ds, dd = src_b - src_a, dst_b - dst_a
    theta = np.arctan2(ds[:, 0] * dd[:, 1] - ds[:, 1] * dd[:, 0], np.sum(ds * dd, axis=1))
    cos, sin = np.cos(theta), np.sin(theta)
    ms, md = 0.5 * (src_a + src_b), 0.5 * (dst_a + dst_b)
    t = md - np.column_stack((cos * ms[:, 0] - sin * ms[:, 1], sin * ms[:, 0] + cos * ms[:, 1]))
    c, s = cos[:, None], sin[:, None]
    px = c * src[None, :, 0] - s * src[None, :, 1] + t[:, 0:1]
    py = s * src[None, :, 0] + c * src[None, :, 1] + t[:, 1:2]
    err2 = (px - dst[None, :, 0]) ** 2 + (py - dst[None, :, 1]) ** 2
    inl = err2 < inlier_m * inlier_m
    count = inl.sum(axis=1)
    score = count - np.sum(np.where(inl, err2, 0.0), axis=1) / (inlier_m * inlier_m * (m + 1))
    return np.asarray(inl[int(np.argmax(score))])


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
    """See `estimator.matching.rotation_from_lines`."""
    if cur_alpha_rad.shape[0] == 0 or ref_alpha_rad.shape[0] == 0:
        return theta_pred_rad
    cap = length_cap_m
    w = np.minimum(cur_length_m, cap)[:, None] * np.minimum(ref_length_m, cap)[None, :]
    d = ref_alpha_rad[None, :] - cur_alpha_rad[:, None] - theta_pred_rad
    # Offsets from the prediction, wrapped to (−π/2, π/2].
    d = (np.remainder(d + 0.5 * np.pi, np.pi) - 0.5 * np.pi).ravel()
    near = np.abs(d) < window_rad + 3.0 * sigma_rad
    d, w = d[near], w.ravel()[near]
    if d.size == 0:
        return theta_pred_rad
    # The kernel density on a grid of σ/2 steps, as a histogram (votes split linearly between
    # their two grid nodes, which keeps their mean) convolved with the sampled Gaussian: a few
    # small-array calls instead of an exp per (grid node, vote).
    step = 0.5 * sigma_rad
    n_half = round(window_rad / step)
    pad = math.ceil(3.0 * sigma_rad / step)
    pos = d * (1.0 / step) + (n_half + pad)
    i0 = pos.astype(np.intp)  # pos > 0 by the window test above
    frac = pos - i0
    size = 2 * (n_half + pad) + 2
    hist = np.bincount(i0, w * (1.0 - frac), size) + np.bincount(i0 + 1, w * frac, size)
    kernel = np.exp(-0.5 * (np.arange(-pad, pad + 1) * (step / sigma_rad)) ** 2)
    score = np.convolve(hist, kernel, "same")[pad : pad + 2 * n_half + 1]
    k = int(np.argmax(score))
    offset = (k - n_half) * step
    # Parabolic refinement of the peak between its neighbours.
    if 0 < k < score.size - 1:
        s0, s1, s2 = float(score[k - 1]), float(score[k]), float(score[k + 1])
        den = s0 - 2.0 * s1 + s2
        off = 0.5 * (s0 - s2) / den if den < 0.0 else 0.0
        return theta_pred_rad + offset + off * step
    return theta_pred_rad + offset


# --- a scan's points and features, whole ----------------------------------------------------------


def valid_points(
    ranges_m: FloatArray, angles_rad: FloatArray, valid: BoolArray, max_range_m: float
) -> tuple[BoolArray, FloatArray, FloatArray, float]:
    """The usable beams: (mask, (m, 2) points, (m,) their angles, the mean beam step).

    Usable: `valid`, finite, and 0 < range < `max_range_m`. The mean step between consecutive
    usable beams is wrapped, so that a scan crossing ±π is no special case (0 for one beam).
    """
    with np.errstate(invalid="ignore"):
        ok = (
            valid
            & np.isfinite(ranges_m)
            & np.isfinite(angles_rad)
            & (ranges_m > 0.0)
            & (ranges_m < max_range_m)
        )
    r, a = ranges_m[ok], angles_rad[ok]
    xy = np.column_stack((r * np.cos(a), r * np.sin(a)))
    steps = np.diff(a)
    spacing = (
        float(np.abs(np.remainder(steps + math.pi, math.tau) - math.pi).mean())
        if steps.size
        else 0.0
    )
    return ok, xy, a, spacing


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
    """Segment, fit and intersect one scan's points (see `estimator.features.extract`).

    Returns:
        The points (rolled by the shift for a full turn), the shift, the kept lines' fit
        (`fit_lines`' six arrays), their start and stop, the corner candidates (first,
        second) and the corners (`find_corners`' four arrays).
    """
    ring = is_ring(angles_rad)
    breaks = break_before(xy, angles_rad, lambda_rad, sigma_m, ring)
    closed = False  # a ring with no break at its (rolled) start: last and first lines meet
    shift = 0
    if ring:
        shift = seam_shift(xy, breaks)
        if shift:
            xy = np.roll(xy, -shift, axis=0)
            breaks = np.roll(breaks, -shift)
        closed = not breaks[0]
        breaks[0] = True
    cluster_start = np.flatnonzero(breaks)
    cluster_stop = np.append(cluster_start[1:], xy.shape[0])
    start, stop = split(
        xy, cluster_start, cluster_stop, split_tol_m, split_tol_per_m, segment_min_points
    )
    alpha, rho, cov, sigma, first_xy, last_xy = fit_lines(xy, start, stop, sigma_m)
    d = last_xy - first_xy
    keep = (np.hypot(d[:, 0], d[:, 1]) >= segment_min_length_m) & (sigma <= split_tol_m)
    fit = (alpha[keep], rho[keep], cov[keep], sigma[keep], first_xy[keep], last_xy[keep])
    start, stop = start[keep], stop[keep]
    # Corner candidates: consecutive lines of one cluster, at most a few points apart.
    k = start.shape[0]
    cluster_id = np.cumsum(breaks) - 1
    first, second = np.arange(k - 1), np.arange(1, k)
    same_cluster = cluster_id[start[1:]] == cluster_id[stop[:-1] - 1]
    same_cluster &= start[1:] - stop[:-1] <= max_points_between
    first, second = first[same_cluster], second[same_cluster]
    n = xy.shape[0]
    if closed and k > 2 and start[0] + n - stop[-1] <= max_points_between:
        first, second = np.append(first, k - 1), np.append(second, 0)
    corners = find_corners(
        fit[0],
        fit[1],
        fit[2],
        fit[4],
        fit[5],
        first,
        second,
        corner_min_angle_rad,
        corner_max_gap_m,
        corner_sigma_floor_m,
    )
    return xy, shift, fit, start, stop, first, second, corners


# --- the information's eigen decomposition ------------------------------------------------------


def eigh3(m: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Eigenvalues (ascending) and eigenvectors (columns) of the symmetric part of a 3×3 `m`
    (an information or a covariance), each vector signed so that its largest component is
    positive (a decomposition has either sign; the compiled one must give the same). A matrix
    that is not finite has NaN eigenvalues (and the identity's vectors), not an exception."""
    if not np.isfinite(m).all():
        return np.full(3, np.nan), np.eye(3)
    lam, vec = np.linalg.eigh(0.5 * (m + m.T))
    largest = vec[np.abs(vec).argmax(axis=0), np.arange(3)]
    return lam, vec * np.where(largest < 0.0, -1.0, 1.0)


def covariance_from_eigen(
    lam: FloatArray,
    vec: FloatArray,
    lever_outer: FloatArray,
    noise_scale: float,
    degenerate_ratio: float,
    degenerate_sigma_m: float,
) -> tuple[FloatArray, bool]:
    """`estimator.covariance.covariance_from_eigen` (which says what it is) of the lever-scaled
    decomposition `lam`, `vec`, with `lever_outer` the scaling's outer product."""
    weak = lam <= max(float(lam[-1]), 1e-12) * degenerate_ratio
    var = np.where(weak, degenerate_sigma_m**2, noise_scale**2 / np.maximum(lam, 1e-300))
    cov = ((vec * var[None, :]) @ vec.T) / lever_outer
    return 0.5 * (cov + cov.T), bool(weak.any())
