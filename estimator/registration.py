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

from estimator.line_index import (
    COL_J,
    COL_NX,
    COL_NY,
    COL_R,
    COL_RHO,
    COL_RHO2,
    COL_W,
    COL_W2,
    LineIndex,
)
from estimator.params import RobustParams
from estimator.scan import FloatArray
from estimator.solve import solve3_floats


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
# Not looser: in a long corridor the axis creeps a few mm per step and must be let finish.
CONVERGED_M = 1e-3
CONVERGED_RAD = 1e-4


def register(
    query_xy: FloatArray,
    ref: LineIndex,
    x0: FloatArray,
    x_prior: FloatArray,
    prior_info: FloatArray,
    corners: CornerTerms,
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
        corners: the matched corners' terms.
        params: gates, kernel, iterations.
    """
    n_iter = params.icp_iterations
    sigma2 = params.range_sigma_m**2
    gates, kernels = _schedule(params.icp_gate_m, params.icp_kernel_m, n_iter)
    steps = list(iterations if iterations is not None else range(n_iter))
    n = query_xy.shape[0]
    # The points as complex numbers x + iy (a free view): rotating and moving them is then
    # one multiply and one add, the bearing one `angle`.
    query = np.ascontiguousarray(query_xy, dtype=np.float64).view(np.complex128)[:, 0]
    # The clutter points' second residual (along y): Jacobian (0, 1, (Rq)_x), residual r₂.
    second = np.zeros((4, n))
    second[1] = 1.0
    x_m, y_m, theta = x0.tolist()
    # The 3×3 algebra of an iteration runs in plain floats: numpy's per-call cost would be
    # most of it.
    (p00, p01, p02), (_, p11, p12), (_, _, p22) = prior_info.tolist()
    px0, py0, pth0 = x_prior.tolist()
    h_geo = (0.0,) * 9
    weight = np.zeros(n)
    sum_wr2 = 0.0
    k = 0
    while k < len(steps):
        it = steps[k]
        rq = query * complex(math.cos(theta), math.sin(theta))
        p = rq + complex(x_m, y_m)
        # Gathered afresh; its rows 0-3 become (nx, ny, ∂r/∂θ, r) of the point-to-line terms.
        row = ref.lookup(p, nearest_of_three=it >= n_iter - params.icp_fine_iterations)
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
        weight = (row[COL_W] * (d2 < gates[it] ** 2)) / (d2 * (sigma2 / kernels[it] ** 2) + sigma2)
        lhs = row[:4]
        hg = ((lhs * weight) @ lhs.T + (second * (weight * w2)) @ second.T).tolist()
        (h00, h01, h02, g0), (_, h11, h12, g1), (_, _, h22, g2), (_, _, _, sum_wr2) = hg
        if corners.count:
            c00, c01, c02, c11, c12, c22, cg0, cg1, cg2 = corners.system(x_m, y_m, theta)
            h00, h01, h02, g0 = h00 + c00, h01 + c01, h02 + c02, g0 + cg0
            h11, h12, g1 = h11 + c11, h12 + c12, g1 + cg1
            h22, g2 = h22 + c22, g2 + cg2
        h_geo = (h00, h01, h02, h01, h11, h12, h02, h12, h22)
        # Pull towards the prediction: + P (x − x_prior) in the gradient, + P in H.
        e0, e1 = x_m - px0, y_m - py0
        e2 = math.remainder(theta - pth0, math.tau)
        step = solve3_floats(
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
        if step is None:
            return Registration(x0.copy(), np.zeros((3, 3)), 0.0, 0, 0.0, n)
        dx, dy, dth = step
        x_m, y_m, theta = x_m + dx, y_m + dy, theta + dth
        # Converged before the gate is narrow: go straight to the narrowest step.
        still = abs(dx) + abs(dy) < CONVERGED_M and abs(dth) < CONVERGED_RAD
        k = len(steps) - 1 if still and k < len(steps) - 2 else k + 1
    # Σw r² above counts the line residuals only, as the reported RMS always has.
    wsum = float(weight.sum())
    residual = math.sqrt(sum_wr2 / wsum) if wsum > 0 else 0.0
    matched = int(np.count_nonzero(weight))
    x = np.array([x_m, y_m, math.remainder(theta, math.tau)])
    info = np.array(h_geo).reshape(3, 3)
    return Registration(x, info, residual, matched, wsum * sigma2, n)


class CornerTerms:
    """Matched corners as point-to-point terms of the registration.

    Each pair contributes the residual R(θ) e + t − q with information I (e the corner in the
    current scan, q its match in the keyframe). With f = (−e_y, e_x), R e = c e + s f and
    ∂(R e)/∂θ = c f − s e (c, s = cos θ, sin θ), so every sum over the pairs in the normal
    equations is a fixed combination of c, s, t and a few sums computed here once: an
    iteration then costs a few dozen float operations, whatever the number of corners.

    Args:
        src: (m, 2) corner positions e in the current scan.
        dst: (m, 2) their matches q in the keyframe.
        info: (m, 2, 2) information I of each pair's difference (symmetric).
    """

    __slots__ = ("_sums", "count")

    def __init__(self, src: FloatArray, dst: FloatArray, info: FloatArray) -> None:
        self.count = int(src.shape[0])
        if self.count == 0:
            self._sums: tuple[float, ...] = ()
            return
        e = src
        f = np.column_stack((-src[:, 1], src[:, 0]))
        ie = np.einsum("mij,mj->mi", info, e)  # I e
        if_ = np.einsum("mij,mj->mi", info, f)  # I f
        iq = np.einsum("mij,mj->mi", info, dst)  # I q
        s_i = info.sum(axis=0)
        self._sums = (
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

    def system(self, x_m: float, y_m: float, theta_rad: float) -> tuple[float, ...]:
        """Upper triangle of H (h00, h01, h02, h11, h12, h22) and g (g0, g1, g2) of the
        corner residuals at (x_m, y_m, theta_rad)."""
        (s00, s01, _, s11, ex, ey, fx, fy, qx, qy, fif, fie, eie, fiq, eiq) = self._sums
        c, s = math.cos(theta_rad), math.sin(theta_rad)
        # I·∂r/∂θ summed: c F − s E.
        w0, w1 = c * fx - s * ex, c * fy - s * ey
        h22 = c * c * fif - 2.0 * c * s * fie + s * s * eie
        # Σ I r = c E + s F + (Σ I) t − Q.
        g0 = c * ex + s * fx + s00 * x_m + s01 * y_m - qx
        g1 = c * ey + s * fy + s01 * x_m + s11 * y_m - qy
        g2 = (c * c - s * s) * fie + c * s * (fif - eie) + w0 * x_m + w1 * y_m - (c * fiq - s * eiq)
        return s00, s01, w0, s11, w1, h22, g0, g1, g2


def _schedule(
    gate_m: tuple[float, float], kernel_m: tuple[float, float], n: int
) -> tuple[list[float], list[float]]:
    """Gate and kernel per iteration, shrinking geometrically from the first to the last."""
    steps = [k / (n - 1) for k in range(n)] if n > 1 else [0.0]
    return (
        [gate_m[0] * (gate_m[1] / gate_m[0]) ** f for f in steps],
        [kernel_m[0] * (kernel_m[1] / kernel_m[0]) ** f for f in steps],
    )
