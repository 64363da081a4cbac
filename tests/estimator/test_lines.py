"""TLS line fits in normal form: every orientation, a slow reference, invariance, covariance."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from estimator.corners import intersect
from estimator.lines import fit_lines


def slow_fit(points: np.ndarray) -> tuple[float, float, float]:
    """Obvious TLS: the scatter matrix's minor eigenvector, one segment at a time."""
    c = points.mean(axis=0)
    scatter = (points - c).T @ (points - c)
    vals, vecs = np.linalg.eigh(scatter)
    n = vecs[:, 0]
    rho = float(n @ c)
    if rho < 0:
        n, rho = -n, -rho
    return math.atan2(n[1], n[0]), rho, math.sqrt(vals[0] / max(len(points) - 2, 1))


def points_on_line(alpha: float, rho: float, t0: float, t1: float, n: int) -> np.ndarray:
    normal = np.array([math.cos(alpha), math.sin(alpha)])
    direction = np.array([-normal[1], normal[0]])
    t = np.linspace(t0, t1, n)
    return rho * normal + t[:, None] * direction


def angle_diff(a: float, b: float) -> float:
    return abs(math.remainder(a - b, math.tau))


def test_vectorised_fit_matches_the_loop_reference() -> None:
    """Fitting many segments at once gives what fitting each alone by eigenvectors gives."""
    rng = np.random.default_rng(1)
    chunks, starts = [], []
    for _ in range(30):
        alpha, rho = rng.uniform(-math.pi, math.pi), rng.uniform(0.2, 20.0)
        t0, t1, n = rng.uniform(-5, 0), rng.uniform(0.5, 5), rng.integers(3, 40)
        pts = points_on_line(alpha, rho, t0, t1, n)
        pts += rng.normal(0, 0.01, pts.shape)
        starts.append(sum(len(c) for c in chunks))
        chunks.append(pts)
    xy = np.vstack(chunks)
    start = np.array(starts)
    stop = np.append(start[1:], len(xy))
    lines = fit_lines(xy, start, stop, noise_floor_m=0.0)
    for k, pts in enumerate(chunks):
        a, r, s = slow_fit(pts)
        assert angle_diff(lines.alpha_rad[k], a) < 1e-6
        assert abs(lines.rho_m[k] - r) < 1e-6
        assert abs(lines.sigma_m[k] - s) < 1e-6


@settings(max_examples=150, deadline=None)
@given(
    alpha=st.one_of(
        st.sampled_from([0.0, math.pi / 2, math.pi, -math.pi / 2]),  # vertical and horizontal
        st.floats(-math.pi, math.pi),
    ),
    rho=st.floats(0.3, 30.0),
    t0=st.floats(-10.0, 0.0),
    length=st.floats(0.3, 10.0),
    n=st.integers(3, 200),
)
def test_noise_free_lines_of_every_orientation_are_recovered(
    alpha: float, rho: float, t0: float, length: float, n: int
) -> None:
    """Points on any line, vertical and horizontal included, give back its (α, ρ)."""
    pts = points_on_line(alpha, rho, t0, t0 + length, n)
    lines = fit_lines(pts, np.array([0]), np.array([n]), noise_floor_m=0.01)
    assert angle_diff(lines.alpha_rad[0], alpha) < 1e-7
    assert abs(lines.rho_m[0] - rho) < 1e-6
    assert lines.rho_m[0] >= 0.0
    assert np.all(np.isfinite(lines.cov))


@settings(max_examples=80, deadline=None)
@given(
    theta=st.floats(-math.pi, math.pi),
    tx=st.floats(-5.0, 5.0),
    ty=st.floats(-5.0, 5.0),
    seed=st.integers(0, 10_000),
)
def test_fit_is_invariant_under_rigid_motion(theta: float, tx: float, ty: float, seed: int) -> None:
    """Moving the points rigidly moves the fitted line the same way (same noise, same fit)."""
    rng = np.random.default_rng(seed)
    pts = points_on_line(0.7, 3.0, -1.0, 2.0, 30) + rng.normal(0, 0.02, (30, 2))
    c, s = math.cos(theta), math.sin(theta)
    moved = pts @ np.array([[c, s], [-s, c]]) + [tx, ty]
    a = fit_lines(pts, np.array([0]), np.array([30]), 0.01)
    b = fit_lines(moved, np.array([0]), np.array([30]), 0.01)
    # The moved line's normal is the old one turned by θ; its ρ follows from the moved centroid.
    normal_b = np.array([math.cos(b.alpha_rad[0]), math.sin(b.alpha_rad[0])])
    turned = np.array([math.cos(a.alpha_rad[0] + theta), math.sin(a.alpha_rad[0] + theta)])
    assert abs(abs(float(normal_b @ turned)) - 1.0) < 1e-9
    assert np.allclose(b.sigma_m, a.sigma_m, atol=1e-9)
    foot = a.rho_m[0] * np.array([math.cos(a.alpha_rad[0]), math.sin(a.alpha_rad[0])])
    moved_foot = np.array([c * foot[0] - s * foot[1] + tx, s * foot[0] + c * foot[1] + ty])
    assert abs(float(normal_b @ moved_foot) - b.rho_m[0]) < 1e-9


def test_covariance_matches_the_spread_of_repeated_fits() -> None:
    """The propagated (α, ρ) covariance predicts the scatter of fits over noise draws."""
    rng = np.random.default_rng(7)
    clean = points_on_line(0.4, 4.0, 1.0, 3.0, 40)
    fits, covs = [], []
    for _ in range(400):
        pts = clean + rng.normal(0, 0.02, clean.shape)
        lines = fit_lines(pts, np.array([0]), np.array([40]), noise_floor_m=0.0)
        fits.append((lines.alpha_rad[0], lines.rho_m[0]))
        covs.append(lines.cov[0])
    empirical = np.cov(np.array(fits).T)
    predicted = np.mean(covs, axis=0)
    # Isotropic 2-D noise of σ per axis: the orthogonal component is σ, as the model assumes.
    assert np.allclose(np.diag(predicted), np.diag(empirical), rtol=0.25)
    corr_e = empirical[0, 1] / math.sqrt(empirical[0, 0] * empirical[1, 1])
    corr_p = predicted[0, 1] / math.sqrt(predicted[0, 0] * predicted[1, 1])
    assert abs(corr_e - corr_p) < 0.1


def test_intersection_matches_solving_the_two_line_equations() -> None:
    """The vectorised crossing equals a 2×2 solve, line pair by line pair."""
    rng = np.random.default_rng(3)
    a1, a2 = rng.uniform(-math.pi, math.pi, 50), rng.uniform(-math.pi, math.pi, 50)
    r1, r2 = rng.uniform(0, 10, 50), rng.uniform(0, 10, 50)
    got = intersect(a1, r1, a2, r2)
    for k in range(50):
        m = np.array([[math.cos(a1[k]), math.sin(a1[k])], [math.cos(a2[k]), math.sin(a2[k])]])
        if abs(np.linalg.det(m)) < 1e-3:
            continue
        assert np.allclose(got[k], np.linalg.solve(m, [r1[k], r2[k]]), atol=1e-6)
