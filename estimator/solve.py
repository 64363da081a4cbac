"""Pose solvers: closed-form rigid fits from point pairs, and the Gauss-Newton normal equations.

A transform is (x, y, θ) mapping source coordinates p to R(θ)p + t (the current scan in the
reference frame). Everything is vectorised; nothing here loops over points.
"""

from __future__ import annotations

import math

import numpy as np

from estimator.scan import FloatArray


def rigid_from_two_pairs(
    src_a: FloatArray, src_b: FloatArray, dst_a: FloatArray, dst_b: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Rigid transforms mapping each source pair onto its destination pair (the paper's case).

    The rotation turns the source chord a→b onto the destination chord; the translation then
    maps the pair's midpoint. Rows are independent hypotheses.

    Returns:
        theta_rad (k,), t_m (k, 2).
    """
    ds, dd = src_b - src_a, dst_b - dst_a
    theta = np.arctan2(ds[:, 0] * dd[:, 1] - ds[:, 1] * dd[:, 0], np.sum(ds * dd, axis=1))
    c, s = np.cos(theta), np.sin(theta)
    ms, md = 0.5 * (src_a + src_b), 0.5 * (dst_a + dst_b)
    t = md - np.column_stack((c * ms[:, 0] - s * ms[:, 1], s * ms[:, 0] + c * ms[:, 1]))
    return theta, t


def weighted_kabsch(src: FloatArray, dst: FloatArray, weight: FloatArray) -> FloatArray:
    """The weighted least-squares rigid transform (2D Kabsch/Umeyama without scale).

    Minimises Σ w_i ‖R src_i + t − dst_i‖² in closed form.

    Returns:
        (x, y, θ).
    """
    w = weight / max(float(weight.sum()), 1e-300)
    cs, cd = w @ src, w @ dst
    a, b = src - cs, dst - cd
    cross = float(np.sum(w * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])))
    dot = float(np.sum(w * (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])))
    theta = math.atan2(cross, dot)
    c, s = math.cos(theta), math.sin(theta)
    return np.array([cd[0] - (c * cs[0] - s * cs[1]), cd[1] - (s * cs[0] + c * cs[1]), theta])


def apply(x: FloatArray, pts: FloatArray) -> FloatArray:
    """R(θ)·p + t for every row p."""
    c, s = math.cos(float(x[2])), math.sin(float(x[2]))
    return np.column_stack(
        (c * pts[:, 0] - s * pts[:, 1] + x[0], s * pts[:, 0] + c * pts[:, 1] + x[1])
    )


Upper = tuple[float, float, float, float, float, float]  # a00, a01, a02, a11, a12, a22
Vec3 = tuple[float, float, float]


def prior_step(h: Upper, g: Vec3, p: Upper, e: Vec3) -> Vec3 | None:
    """The Gauss-Newton step of a solve pulled towards a prior: (H + P) δ = −(g + P e), where
    `e` is the current estimate's offset from the prior and P its information (upper
    triangles). None when H + P is not positive definite."""
    h00, h01, h02, h11, h12, h22 = h
    p00, p01, p02, p11, p12, p22 = p
    e0, e1, e2 = e
    return solve3_floats(
        h00 + p00,
        h01 + p01,
        h02 + p02,
        h11 + p11,
        h12 + p12,
        h22 + p22,
        -(g[0] + p00 * e0 + p01 * e1 + p02 * e2),
        -(g[1] + p01 * e0 + p11 * e1 + p12 * e2),
        -(g[2] + p02 * e0 + p12 * e1 + p22 * e2),
    )


def solve3(a: FloatArray, b: FloatArray) -> FloatArray | None:
    """x with a x = b for a symmetric positive definite 3×3 `a` (see `solve3_floats`).

    Returns None when `a` is not positive definite or anything is not finite.
    """
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = a.tolist()
    out = solve3_floats(a00, a01, a02, a11, a12, a22, *b.tolist())
    return None if out is None else np.array(out)


def solve3_floats(
    a00: float,
    a01: float,
    a02: float,
    a11: float,
    a12: float,
    a22: float,
    b0: float,
    b1: float,
    b2: float,
) -> tuple[float, float, float] | None:
    """x with a x = b for a symmetric positive definite 3×3 `a` given by its upper triangle.

    Cholesky in plain floats: numpy's general solver costs more than the whole Gauss-Newton
    iteration around it at this size. Returns None when `a` is not positive definite or
    anything is not finite.
    """
    if not a00 > 0.0:
        return None
    l00 = math.sqrt(a00)
    l10, l20 = a01 / l00, a02 / l00
    d1 = a11 - l10 * l10
    if not d1 > 0.0:
        return None
    l11 = math.sqrt(d1)
    l21 = (a12 - l20 * l10) / l11
    d2 = a22 - l20 * l20 - l21 * l21
    if not d2 > 0.0:
        return None
    l22 = math.sqrt(d2)
    y0 = b0 / l00
    y1 = (b1 - l10 * y0) / l11
    y2 = (b2 - l20 * y0 - l21 * y1) / l22
    x2 = y2 / l22
    x1 = (y1 - l21 * x2) / l11
    x0 = (y0 - l10 * x1 - l20 * x2) / l00
    if not (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2)):
        return None
    return x0, x1, x2
