"""Scan-to-map registration: Gauss-Newton on point-to-line against the map's primitives.

The unknown is x = (tx, ty, θ), the laser frame in the map. As the keyframe registration
(`estimator.registration`) does, each iteration moves the scan's points with x, looks up each
one's map primitive (`MapIndex.lookup`), and solves the normal equations of Cauchy-weighted
point-to-line residuals within a gate that shrinks over the iterations, plus a weak prior: the
prediction, which fills the directions the geometry leaves open (a corridor's axis).

The fit's `inlier_share` (points within `inlier_m` of the map at the solution, among all the
scan's points) is what tracking and relocalisation judge a pose by.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimator.mapping.map_index import COL_NX, COL_NY, COL_RHO, COL_RHO2, COL_W, COL_W2, MapIndex
from estimator.scan import FloatArray
from estimator.solve import prior_step

CONVERGED_M = 1e-4
CONVERGED_RAD = 1e-5


@dataclass(frozen=True, slots=True)
class FitParams:
    """Gates and kernels of a scan-to-map registration.

    Attributes:
        iterations: Gauss-Newton iterations.
        gate_m: first and last association gate (shrinking geometrically in between).
        kernel_m: Cauchy kernel scale, first and last iteration.
        range_sigma_m: the nominal point noise (weights).
        inlier_m: a point this close to the map at the solution is an inlier.
    """

    iterations: int = 8
    gate_m: tuple[float, float] = (0.5, 0.1)
    kernel_m: tuple[float, float] = (0.15, 0.03)
    range_sigma_m: float = 0.01
    inlier_m: float = 0.05


@dataclass(frozen=True, slots=True, eq=False)
class MapFit:
    """The outcome of one scan-to-map registration.

    Attributes:
        x: (tx, ty, θ) laser frame in the map.
        info: (3, 3) information of the points (no prior).
        inlier_share: share of the scan's points within `inlier_m` of the map.
        residual_m: RMS residual of the inliers.
        ok: the solve stayed well posed (else `x` is the start).
    """

    x: FloatArray
    info: FloatArray
    inlier_share: float
    residual_m: float
    ok: bool


def fit_to_map(
    query_xy: FloatArray,
    index: MapIndex,
    x0: FloatArray,
    prior_info: FloatArray,
    params: FitParams,
    *,
    iterations: int | None = None,
    first_gate: int = 0,
) -> MapFit:
    """Refine x from `x0` (also the prior's centre) against the map.

    Args:
        query_xy: (n, 2) the scan's points, laser frame (deskewed).
        index: the map's primitives.
        x0: the start and the prediction, (3,).
        prior_info: (3, 3) the prediction's information.
        params: gates and kernels.
        iterations: fewer iterations than `params.iterations` (a quick check).
        first_gate: start this many steps into the gate schedule (a pose already close).
    """
    n_iter = params.iterations
    fracs = [k / (n_iter - 1) for k in range(n_iter)] if n_iter > 1 else [1.0]
    g0, g1 = params.gate_m
    k0, k1 = params.kernel_m
    gates = [g0 * (g1 / g0) ** f for f in fracs]
    kernels = [k0 * (k1 / k0) ** f for f in fracs]
    steps = list(range(min(first_gate, n_iter - 1), n_iter))
    if iterations is not None:
        steps = steps[-iterations:] if iterations < len(steps) else steps
    sigma2 = params.range_sigma_m**2
    (p00, p01, p02), (_, p11, p12), (_, _, p22) = prior_info.tolist()
    px0, py0, pth0 = x0.tolist()
    x_m, y_m, theta = px0, py0, pth0
    n = int(query_xy.shape[0])
    qx = np.ascontiguousarray(query_xy[:, 0])
    qy = np.ascontiguousarray(query_xy[:, 1])
    h = (0.0,) * 6
    ok = True
    k = 0
    while k < len(steps):
        it = steps[k]
        c, s = math.cos(theta), math.sin(theta)
        rqx, rqy = c * qx - s * qy, s * qx + c * qy
        px, py = rqx + x_m, rqy + y_m
        row = _lookup(index, px, py)
        nx, ny, w2 = row[COL_NX], row[COL_NY], row[COL_W2]
        r = nx * px + ny * py - row[COL_RHO]
        jt = ny * rqx - nx * rqy
        r2 = w2 * (py - row[COL_RHO2])
        d2 = r * r + r2 * r2
        w = row[COL_W] * (d2 < gates[it] ** 2) / (d2 * (sigma2 / kernels[it] ** 2) + sigma2)
        ww2 = w * w2
        # H and g of the first residual (along n) and the second (along y, w₂ points only).
        h00 = float(np.dot(w, nx * nx))
        h01 = float(np.dot(w, nx * ny))
        h02 = float(np.dot(w, nx * jt))
        h11 = float(np.dot(w, ny * ny)) + float(ww2.sum())
        h12 = float(np.dot(w, ny * jt)) + float(np.dot(ww2, rqx))
        h22 = float(np.dot(w, jt * jt)) + float(np.dot(ww2, rqx * rqx))
        g0 = float(np.dot(w, nx * r))
        g1 = float(np.dot(w, ny * r)) + float(np.dot(ww2, r2))
        g2 = float(np.dot(w, jt * r)) + float(np.dot(ww2, rqx * r2))
        h = (h00, h01, h02, h11, h12, h22)
        e0, e1 = x_m - px0, y_m - py0
        e2 = math.remainder(theta - pth0, math.tau)
        step = prior_step(
            (h00, h01, h02, h11, h12, h22),
            (g0, g1, g2),
            (p00, p01, p02, p11, p12, p22),
            (e0, e1, e2),
        )
        if step is None:
            ok = False
            x_m, y_m, theta = px0, py0, pth0
            break
        dx, dy, dth = step
        x_m, y_m, theta = x_m + dx, y_m + dy, theta + dth
        still = abs(dx) + abs(dy) < CONVERGED_M and abs(dth) < CONVERGED_RAD
        k = len(steps) - 1 if still and k < len(steps) - 2 else k + 1
    x = np.array([x_m, y_m, math.remainder(theta, math.tau)])
    share, rms = _inliers(index, qx, qy, x, params.inlier_m)
    h00, h01, h02, h11, h12, h22 = h
    info = np.array([[h00, h01, h02], [h01, h11, h12], [h02, h12, h22]])
    return MapFit(x, info, share if n else 0.0, rms, ok and bool(np.all(np.isfinite(x))))


def inlier_share(query_xy: FloatArray, index: MapIndex, x: FloatArray, inlier_m: float) -> float:
    """Share of the points within `inlier_m` of the map at pose `x` (no refinement)."""
    return _inliers(
        index,
        np.ascontiguousarray(query_xy[:, 0]),
        np.ascontiguousarray(query_xy[:, 1]),
        x,
        inlier_m,
    )[0]


def _lookup(index: MapIndex, px: FloatArray, py: FloatArray) -> FloatArray:
    return index.lookup(np.column_stack((px, py)))


def _inliers(
    index: MapIndex, qx: FloatArray, qy: FloatArray, x: FloatArray, inlier_m: float
) -> tuple[float, float]:
    n = qx.shape[0]
    if n == 0:
        return 0.0, 0.0
    c, s = math.cos(float(x[2])), math.sin(float(x[2]))
    px, py = c * qx - s * qy + float(x[0]), s * qx + c * qy + float(x[1])
    row = _lookup(index, px, py)
    r = row[COL_NX] * px + row[COL_NY] * py - row[COL_RHO]
    r2 = row[COL_W2] * (py - row[COL_RHO2])
    d2 = r * r + r2 * r2
    inl = (row[COL_W] > 0) & (d2 < inlier_m * inlier_m)
    count = int(inl.sum())
    rms = math.sqrt(float(d2[inl].mean())) if count else 0.0
    return count / n, rms


def consistent_share(
    query_xy: FloatArray,
    index: MapIndex,
    occupied: np.ndarray,
    grid_origin_xy: tuple[float, float],
    grid_res_m: float,
    x: FloatArray,
    inlier_m: float,
    clear_m: float = 0.15,
) -> float:
    """Share of the points that lie on the map at pose `x` AND whose beam reached them
    through the map's free space (no occupied cell on the way, but for the last `clear_m`).

    The beams are the evidence an aliased pose (a rack one bay along) cannot fake: where the
    map has a pallet and the world an empty slot, the beam passes through the map's pallet to
    something behind it that the map may well explain.
    """
    n = int(query_xy.shape[0])
    if n == 0:
        return 0.0
    c, s = math.cos(float(x[2])), math.sin(float(x[2]))
    qx, qy = query_xy[:, 0], query_xy[:, 1]
    px, py = c * qx - s * qy + float(x[0]), s * qx + c * qy + float(x[1])
    row = _lookup(index, px, py)
    r = row[COL_NX] * px + row[COL_NY] * py - row[COL_RHO]
    r2 = row[COL_W2] * (py - row[COL_RHO2])
    on_map = (row[COL_W] > 0) & (r * r + r2 * r2 < inlier_m * inlier_m)
    rng_m = np.hypot(qx, qy)
    steps = np.arange(grid_res_m, float(rng_m.max(initial=0.0)), grid_res_m)
    if steps.size == 0:
        return int(on_map.sum()) / n
    ux, uy = (
        (px - float(x[0])) / np.maximum(rng_m, 1e-9),
        (py - float(x[1])) / np.maximum(rng_m, 1e-9),
    )
    sx = float(x[0]) + ux[:, None] * steps[None, :]
    sy = float(x[1]) + uy[:, None] * steps[None, :]
    rows, cols = occupied.shape
    ci = np.floor((sx - grid_origin_xy[0]) / grid_res_m).astype(np.intp)
    ri = np.floor((sy - grid_origin_xy[1]) / grid_res_m).astype(np.intp)
    inside = (
        (ci >= 0)
        & (ci < cols)
        & (ri >= 0)
        & (ri < rows)
        & (steps[None, :] < rng_m[:, None] - clear_m)
    )
    hit = np.zeros(ci.shape, dtype=bool)
    hit[inside] = occupied[ri[inside], ci[inside]]
    through = hit.any(axis=1)
    return int(np.count_nonzero(on_map & ~through)) / n
