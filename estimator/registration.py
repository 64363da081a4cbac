"""Scan-to-keyframe registration: Gauss-Newton on point-to-line, corners and the prediction.

The unknown is x = (tx, ty, θ), the current scan's laser frame in the keyframe's. Each
iteration moves the scan's points with x, re-associates them to the keyframe's TLS lines
(projective lookup), and solves the normal equations of three kinds of terms:
  * point-to-line residuals, Cauchy-weighted, within a gate that shrinks over iterations;
  * matched corners (point-to-point, with their propagated covariances);
  * the constant-velocity prediction, weak, so that directions the geometry leaves open
    (a corridor's axis) take the prediction instead of drifting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimator.association import (
    COL_NX,
    COL_NY,
    COL_RHO,
    COL_RHO2,
    COL_W,
    COL_W2,
    LineIndex,
)
from estimator.params import RobustParams
from estimator.scan import FloatArray
from estimator.solve import apply, point_to_point_system, solve3


@dataclass(frozen=True, slots=True, eq=False)
class Registration:
    """The outcome of one registration.

    Attributes:
        x: (tx, ty, θ) current laser frame in the keyframe frame.
        info_geometry: (3, 3) information from points and corners only (no prediction).
        residual_m: Cauchy-weighted RMS point-to-line residual at the solution.
        matched: points associated at the last iteration.
        support: Σ of the points' Cauchy weights at the last iteration (a soft inlier count):
            the score by which registrations from different starts are compared.
        queried: the number of query points.
    """

    x: FloatArray
    info_geometry: FloatArray
    residual_m: float
    matched: int
    support: float
    queried: int


# A Gauss-Newton step this small (1 mm, 0.006°) has converged: well under the sensor noise.
CONVERGED_M = 1e-3
CONVERGED_RAD = 1e-4


def register(
    query_xy: FloatArray,
    ref: LineIndex,
    x0: FloatArray,
    x_prior: FloatArray,
    prior_info: FloatArray,
    corner_src: FloatArray,
    corner_dst: FloatArray,
    corner_info: FloatArray,
    params: RobustParams,
    iterations: range | None = None,
) -> Registration:
    """Refine x from `x0` by Gauss-Newton with a shrinking gate.

    `iterations` picks steps of the gate schedule (default: all of them), so that several
    starts can run the wide first steps and only the best continues to the narrow ones.

    Args:
        query_xy: (n, 2) the current scan's points, laser frame.
        ref: the keyframe's line index.
        x0: initial guess.
        x_prior: the prediction, and `prior_info` its (3, 3) information.
        corner_src, corner_dst: (m, 2) matched corners, current and keyframe frames, with
            `corner_info` (m, 2, 2) the information of each pair's difference.
        params: gates, kernel, iterations.
    """
    x = x0.astype(np.float64).copy()
    n_iter = params.icp_iterations
    inv_sigma2 = params.range_sigma_m**-2
    h_geo = np.zeros((3, 3))
    residual = 0.0
    matched = 0
    wsum = 0.0
    gates, kernels = _schedule(params)
    jac = np.empty((3, query_xy.shape[0]))
    steps = list(iterations if iterations is not None else range(n_iter))
    k = 0
    while k < len(steps):
        it = steps[k]
        c, s = math.cos(float(x[2])), math.sin(float(x[2]))
        rq = query_xy @ np.array([[c, s], [-s, c]])  # R q, row-wise
        px, py = rq[:, 0] + x[0], rq[:, 1] + x[1]
        row = ref.lookup(px, py, nearest_of_three=it >= n_iter - params.icp_fine_iterations)
        nx, ny, w2 = row[COL_NX], row[COL_NY], row[COL_W2]
        # Along the (first) normal; for a point on no line also along y (second residual).
        r = nx * px + ny * py - row[COL_RHO]
        r2 = w2 * (py - row[COL_RHO2])
        d2 = r * r + r2 * r2
        # Cauchy IRLS weight in units of the nominal point noise, zero beyond the gate.
        weight = (row[COL_W] * (d2 < gates[it] ** 2)) * (
            inv_sigma2 / (1.0 + d2 * kernels[it] ** -2)
        )
        rqx = rq[:, 0]
        jac[0], jac[1] = nx, ny
        np.subtract(ny * rqx, nx * rq[:, 1], out=jac[2])
        wj = jac * weight
        h = wj @ jac.T
        g = wj @ r
        # The second residual's Jacobian is (0, 1, (Rq)_x).
        weight2 = weight * w2
        wx = weight2 * rqx
        s0, s1, s2 = float(weight2.sum()), float(wx.sum()), float(wx @ rqx)
        h[1, 1] += s0
        h[1, 2] += s1
        h[2, 1] += s1
        h[2, 2] += s2
        g[1] += float(weight2 @ r2)
        g[2] += float(wx @ r2)
        if corner_src.shape[0]:
            cp = apply(x, corner_src)
            h_c, g_c = point_to_point_system(cp, cp - x[:2], corner_dst, corner_info)
            h += h_c
            g += g_c
        h_geo = h
        dx_prior = x - x_prior
        dx_prior[2] = math.remainder(float(dx_prior[2]), math.tau)
        step = solve3(h + prior_info, -(g + prior_info @ dx_prior))
        if step is None:
            return Registration(x0.copy(), np.zeros((3, 3)), 0.0, 0, 0.0, query_xy.shape[0])
        x = x + step
        wsum = float(weight.sum())
        residual = math.sqrt(float(weight @ (r * r)) / wsum) if wsum > 0 else 0.0
        matched = int(np.count_nonzero(weight))
        # Converged before the gate is narrow: go straight to the narrowest step.
        still = abs(step[0]) + abs(step[1]) < CONVERGED_M and abs(step[2]) < CONVERGED_RAD
        k = len(steps) - 1 if still and k < len(steps) - 2 else k + 1
    x[2] = math.remainder(float(x[2]), math.tau)
    return Registration(x, h_geo, residual, matched, wsum / inv_sigma2, query_xy.shape[0])


_SCHEDULES: dict[RobustParams, tuple[list[float], list[float]]] = {}


def _schedule(params: RobustParams) -> tuple[list[float], list[float]]:
    """Gate and kernel per iteration, shrinking geometrically (cached per parameter set)."""
    if params not in _SCHEDULES:
        n = params.icp_iterations
        gates = np.geomspace(params.icp_gate_m[0], params.icp_gate_m[1], n).tolist()
        kernels = np.geomspace(params.icp_kernel_m[0], params.icp_kernel_m[1], n).tolist()
        _SCHEDULES[params] = (gates, kernels)
    return _SCHEDULES[params]
