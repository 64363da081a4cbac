"""Lines in normal form (α, ρ) by total least squares, with their 2×2 covariance.

A line is {p : n(α)·p = ρ}, n(α) = (cos α, sin α), ρ ≥ 0: every orientation is the same case
(no y = a + bx, which fails on vertical runs). All segments are fitted at once from cumulative
sums, so the cost is a handful of numpy calls whatever the number of segments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    return Lines(alpha, rho, cov, sigma, feet[:k], feet[k:], start, stop)
