"""Lines in normal form (α, ρ) by total least squares, with their 2×2 covariance.

A line is {p : n(α)·p = ρ}, n(α) = (cos α, sin α), ρ ≥ 0: every orientation is the same case
(no y = a + bx, which fails on vertical runs). All segments are fitted at once from cumulative
sums (`estimator.kernels`: compiled, or a handful of numpy calls whatever the number of
segments).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator import kernels
from estimator.scan import FloatArray
from estimator.segments import IntArray


@dataclass(frozen=True, slots=True, eq=False)
class Lines:
    """Fitted segments of one scan, in its laser frame.

    Attributes:
        alpha_rad: (k,) normal angle of each line.
        rho_m: (k,) distance of each line from the origin, ≥ 0.
        cov: (k, 2, 2) covariance of (α, ρ).
        sigma_m: (k,) RMS orthogonal residual of the points.
        first_xy, last_xy: (k, 2) the first and last points projected on the line.
        start, stop: (k,) the point range [start, stop) of each segment.
    """

    alpha_rad: FloatArray
    rho_m: FloatArray
    cov: FloatArray
    sigma_m: FloatArray
    first_xy: FloatArray
    last_xy: FloatArray
    start: IntArray
    stop: IntArray

    def __len__(self) -> int:
        return int(self.alpha_rad.shape[0])

    @property
    def normal(self) -> FloatArray:
        """(k, 2) unit normals."""
        return np.column_stack((np.cos(self.alpha_rad), np.sin(self.alpha_rad)))

    @property
    def length_m(self) -> FloatArray:
        d = self.last_xy - self.first_xy
        return np.asarray(np.hypot(d[:, 0], d[:, 1]))

    def select(self, keep: IntArray | np.ndarray) -> Lines:
        """The subset `keep` (indices or a boolean mask)."""
        return Lines(
            self.alpha_rad[keep],
            self.rho_m[keep],
            self.cov[keep],
            self.sigma_m[keep],
            self.first_xy[keep],
            self.last_xy[keep],
            self.start[keep],
            self.stop[keep],
        )


def fit_lines(xy: FloatArray, start: IntArray, stop: IntArray, noise_floor_m: float) -> Lines:
    """Total-least-squares fit of every segment [start, stop) of `xy`.

    The normal is the scatter matrix's minor eigenvector. With orthogonal point noise σ
    (estimated from the residual, floored at `noise_floor_m`), centroid c and direction d:
    var α = σ²/Σ((p−c)·d)², var ρ = σ²/n + (d·c)² var α, cov(α, ρ) = (d·c) var α.

    Args:
        xy: (n, 2) points.
        start, stop: (k,) index ranges, each with at least 2 points.
        noise_floor_m: the smallest point noise believed (the sensor's range noise).

    Returns:
        The k fitted lines.
    """
    start = np.ascontiguousarray(start, dtype=np.intp)
    stop = np.ascontiguousarray(stop, dtype=np.intp)
    alpha, rho, cov, sigma, first_xy, last_xy = kernels.active().fit_lines(
        np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2),
        start,
        stop,
        float(noise_floor_m),
    )
    return Lines(alpha, rho, cov, sigma, first_xy, last_xy, start, stop)
