"""Scan-to-keyframe registration: Gauss-Newton on point-to-line, corners and the prediction.

The unknown is x = (tx, ty, θ), the current scan's laser frame in the keyframe's. Each
iteration moves the scan's points with x, re-associates them to the keyframe's TLS lines
(projective lookup), and solves the normal equations of three kinds of terms:
  * point-to-line residuals, Cauchy-weighted, within a gate that shrinks over iterations;
  * matched corners (point-to-point, with their propagated covariances);
  * the constant-velocity prediction, weak, so that directions the geometry leaves open
    (a corridor's axis) take the prediction instead of drifting.
The iterations run as one kernel (`estimator.kernels.*.register`: compiled, one pass over the
points per iteration, or the numpy reference).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from estimator import kernels
from estimator.line_index import LineIndex
from estimator.params import RegistrationParams
from estimator.scan import FloatArray
from estimator.types import Pose2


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

    @property
    def pose(self) -> Pose2:
        """`x` as a pose."""
        return Pose2(float(self.x[0]), float(self.x[1]), float(self.x[2]))


def thinned(xy: FloatArray, params: RegistrationParams) -> FloatArray:
    """The query side of a registration: a dense scan's points thinned evenly to about
    `params.max_query_points` (the reference side keeps every point)."""
    return xy[:: -(-xy.shape[0] // params.max_query_points)] if xy.shape[0] else xy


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
    params: RegistrationParams,
    range_sigma_m: float,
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
        range_sigma_m: the range noise (the kernel's scale is relative to it).
    """
    n_iter = params.iterations
    sigma2 = range_sigma_m**2
    gate2, kscale = _kernel_schedule(params.gate_m, params.kernel_m, n_iter, sigma2)
    steps = np.array(iterations if iterations is not None else range(n_iter), dtype=np.intp)
    query = np.ascontiguousarray(query_xy, dtype=np.float64).reshape(-1, 2)
    n = query.shape[0]
    x, info, sum_wr2, wsum, matched, ok = kernels.active().register(
        query,
        ref.xy,
        ref.table,
        ref.candidates,
        ref.nearest,
        ref.bin_width_rad,
        np.ascontiguousarray(x0, dtype=np.float64),
        np.ascontiguousarray(x_prior, dtype=np.float64),
        np.ascontiguousarray(prior_info, dtype=np.float64),
        corners.sums,
        gate2,
        kscale,
        steps,
        n_iter - params.fine_iterations,
        sigma2,
        CONVERGED_M,
        CONVERGED_RAD,
    )
    if not ok:
        return Registration(np.array(x0, dtype=np.float64), np.zeros((3, 3)), 0.0, 0, 0.0, n)
    # Σw r² counts the points' residuals only, as the reported RMS always has.
    residual = math.sqrt(sum_wr2 / wsum) if wsum > 0 else 0.0
    return Registration(
        np.asarray(x), np.asarray(info), residual, int(matched), float(wsum) * sigma2, n
    )


@functools.lru_cache(maxsize=8)
def _kernel_schedule(
    gate_m: tuple[float, float], kernel_m: tuple[float, float], n: int, sigma2: float
) -> tuple[FloatArray, FloatArray]:
    """Per iteration the squared gate and σ²/k² of the Cauchy kernel (read-only, cached)."""
    gates, kernels_m = _schedule(gate_m, kernel_m, n)
    gate2 = np.array([g**2 for g in gates])
    kscale = np.array([sigma2 / k**2 for k in kernels_m])
    gate2.flags.writeable = kscale.flags.writeable = False
    return gate2, kscale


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

    __slots__ = ("_sums", "count", "sums")

    def __init__(self, src: FloatArray, dst: FloatArray, info: FloatArray) -> None:
        self.count = int(src.shape[0])
        # Σ I (row 0, row 1), E = Σ I e, F = Σ I f, Q = Σ I q, then Σ fᵀ I f, Σ fᵀ I e,
        # Σ eᵀ I e, Σ fᵀ I q, Σ eᵀ I q: 15 numbers (none without pairs), as the kernels take
        # them.
        self.sums: FloatArray = np.asarray(
            kernels.active().corner_sums(
                np.ascontiguousarray(src, dtype=np.float64).reshape(-1, 2),
                np.ascontiguousarray(dst, dtype=np.float64).reshape(-1, 2),
                np.ascontiguousarray(info, dtype=np.float64).reshape(-1, 2, 2),
            )
        )
        self._sums: tuple[float, ...] = tuple(self.sums.tolist())

    def system(self, x_m: float, y_m: float, theta_rad: float) -> tuple[float, ...]:
        """Upper triangle of H (h00, h01, h02, h11, h12, h22) and g (g0, g1, g2) of the
        corner residuals at (x_m, y_m, theta_rad)."""
        return kernels.numpy_kernels.corner_system(self._sums, x_m, y_m, theta_rad)


def _schedule(
    gate_m: tuple[float, float], kernel_m: tuple[float, float], n: int
) -> tuple[list[float], list[float]]:
    """Gate and kernel per iteration, shrinking geometrically from the first to the last."""
    steps = [k / (n - 1) for k in range(n)] if n > 1 else [0.0]
    return (
        [gate_m[0] * (gate_m[1] / gate_m[0]) ** f for f in steps],
        [kernel_m[0] * (kernel_m[1] / kernel_m[0]) ** f for f in steps],
    )
