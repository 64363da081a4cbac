"""An honest pose covariance: from the information matrix, inflated where it is degenerate."""

from __future__ import annotations

import math

import numpy as np

from estimator import kernels
from estimator.scan import FloatArray

# Rotation is compared with translation at this lever arm (a metre of wall per radian).
LEVER_M = 1.0


# (x, y, θ) → the lever-scaled coordinates (x, y, θ·LEVER_M) in which directions are compared.
LEVER_SCALE = np.array([1.0, 1.0, LEVER_M])
# An information of (x, y, θ) in those coordinates is it divided by this, element-wise, and a
# covariance of them divided by it is one of (x, y, θ) again.
_LEVER_OUTER = np.outer(LEVER_SCALE, LEVER_SCALE)


def eigen(info: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Eigenvalues (ascending) and eigenvectors (columns) of a 3×3 information matrix of
    (x, y, θ), in the lever-scaled coordinates: one decomposition serves every question below."""
    lam, vec = kernels.active().eigh3(info / _LEVER_OUTER)
    return lam, vec


def covariance_from_information(
    info: FloatArray, noise_scale: float, degenerate_ratio: float, degenerate_sigma_m: float
) -> tuple[FloatArray, bool]:
    """Covariance (x, y, θ) from a 3×3 information matrix.

    Directions whose information is below `degenerate_ratio` of the strongest (rotation scaled
    by `LEVER_M`) are unconstrained by the geometry: a corridor's axis, a single wall. They get
    the variance `degenerate_sigma_m²` instead of the meaningless inverse, and the result is
    flagged degenerate.

    Args:
        info: information matrix of (x, y, θ), assuming the nominal point noise.
        noise_scale: measured / nominal residual standard deviation (≥ 1 inflates).
        degenerate_ratio: eigenvalue ratio below which a direction is degenerate.
        degenerate_sigma_m: standard deviation given to degenerate directions.

    Returns:
        The 3×3 covariance and whether any direction was degenerate.
    """
    return covariance_from_eigen(*eigen(info), noise_scale, degenerate_ratio, degenerate_sigma_m)


def covariance_from_eigen(
    lam: FloatArray,
    vec: FloatArray,
    noise_scale: float,
    degenerate_ratio: float,
    degenerate_sigma_m: float,
) -> tuple[FloatArray, bool]:
    """`covariance_from_information` from the information's `eigen` decomposition (a kernel:
    its dozen small array operations were a tenth of a scan's time)."""
    cov, weak = kernels.active().covariance_from_eigen(
        lam, vec, _LEVER_OUTER, noise_scale, degenerate_ratio, degenerate_sigma_m
    )
    return cov, bool(weak)


def weak_directions(
    lam: FloatArray, vec: FloatArray, ratio: float
) -> tuple[FloatArray, FloatArray]:
    """The directions with information below `ratio` of the strongest's, as orthonormal columns
    (3, k) in the lever-scaled coordinates, k = 0 for a well-posed scan, and their information
    relative to the strongest direction's, (k,)."""
    strongest = max(float(lam[-1]), 1e-12)
    weak = lam <= strongest * ratio
    return np.asarray(vec[:, weak]), np.asarray(lam[weak] / strongest)


def rotate_covariance(cov: FloatArray, theta_rad: float) -> FloatArray:
    """The covariance of (x, y, θ) expressed in axes rotated by `theta_rad`."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(rot @ cov @ rot.T)
