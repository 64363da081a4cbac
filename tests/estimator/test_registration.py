"""The registration's fast paths against slow, obvious references: corner terms, the
projective lookup, the rotation vote and the corner covariance."""

from __future__ import annotations

import math

import numpy as np
from synthetic_scenes import cast, room

from estimator.association import COL_W, LineIndex, rotation_from_lines
from estimator.corners import find_corners, intersect
from estimator.features import extract
from estimator.lines import Lines, fit_lines
from estimator.params import RobustParams
from estimator.registration import CornerTerms
from estimator.types import Pose2


def test_corner_terms_match_the_per_pair_normal_equations() -> None:
    """The precomputed corner sums give the same H and g as summing JᵀIJ and JᵀIr pair by pair."""
    rng = np.random.default_rng(3)
    m = 6
    src, dst = rng.normal(0, 4, (m, 2)), rng.normal(0, 4, (m, 2))
    a = rng.normal(size=(m, 2, 2))
    info = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(2)
    terms = CornerTerms(src, dst, info)
    for x_m, y_m, theta in [(0.0, 0.0, 0.0), (0.3, -0.2, 0.4), (-1.0, 2.0, -2.5)]:
        c, s = math.cos(theta), math.sin(theta)
        h, g = np.zeros((3, 3)), np.zeros(3)
        for e, q, inf in zip(src, dst, info, strict=True):
            u, v = c * e[0] - s * e[1], s * e[0] + c * e[1]
            jac = np.array([[1.0, 0.0, -v], [0.0, 1.0, u]])
            r = np.array([u + x_m - q[0], v + y_m - q[1]])
            h += jac.T @ inf @ jac
            g += jac.T @ inf @ r
        h00, h01, h02, h11, h12, h22, g0, g1, g2 = terms.system(x_m, y_m, theta)
        got_h = np.array([[h00, h01, h02], [h01, h11, h12], [h02, h12, h22]])
        np.testing.assert_allclose(got_h, h, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose([g0, g1, g2], g, rtol=1e-10, atol=1e-9)
    assert CornerTerms(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2))).count == 0


def _room_index() -> tuple[np.ndarray, LineIndex]:
    prm = RobustParams()
    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    ranges = cast(room(), Pose2(0.3, -0.4, 0.2), angles, 30.0)
    ok = np.isfinite(ranges)
    xy = np.column_stack((ranges * np.cos(angles), ranges * np.sin(angles)))[ok]
    feats = extract(xy, angles[ok], float(angles[1] - angles[0]), prm)
    return feats.xy, feats.index(prm)


def test_fine_lookup_takes_the_spatially_nearest_of_three_bearing_neighbours() -> None:
    """Each query point gets the constraint of whichever of the three reference points around
    its bearing is nearest in space (checked by a loop over the points)."""
    xy, index = _room_index()
    rng = np.random.default_rng(5)
    query = xy + rng.normal(0, 0.02, xy.shape)
    z = query[:, 0] + 1j * query[:, 1]
    got = index.lookup(z, nearest_of_three=True)
    m = len(index)
    width = index.bin_width_rad
    for i, p in enumerate(z):
        b = int((math.atan2(p.imag, p.real) + math.pi) / width)
        middle = int(index.nearest[b])
        if middle == m:  # no reference near this bearing
            assert got[COL_W, i] == 0.0
            continue
        cands = [(middle - 1) % m, middle, (middle + 1) % m]
        best = min(cands, key=lambda k: abs(index.xy[k] - p))
        np.testing.assert_array_equal(got[:, i], index.table[:, best])


def test_lookup_of_the_reference_points_themselves_returns_their_own_constraints() -> None:
    """A reference point queried at its own position gets its own table column back."""
    xy, index = _room_index()
    order = np.argsort(np.arctan2(xy[:, 1], xy[:, 0]))
    z = xy[order, 0] + 1j * xy[order, 1]  # the table's order: by bearing
    got = index.lookup(z, nearest_of_three=True)
    own = np.all(got == index.table[:, : len(index)], axis=0)
    assert own.mean() > 0.99
    assert np.all(got[COL_W] == index.table[COL_W, : len(index)])


def _kde_vote(cur: Lines, ref: Lines, theta: float, window: float, sigma: float) -> float:
    """The rotation vote by its definition: an explicit Gaussian kernel density on a grid."""
    best, best_score = theta, -1.0
    for off in np.arange(-window, window + 1e-12, sigma / 20.0):
        score = 0.0
        for a_c, l_c in zip(cur.alpha_rad, cur.length_m, strict=True):
            for a_r, l_r in zip(ref.alpha_rad, ref.length_m, strict=True):
                d = math.remainder(a_r - a_c - theta, math.pi)
                score += min(l_c, 3.0) * min(l_r, 3.0) * math.exp(-0.5 * ((off - d) / sigma) ** 2)
        if score > best_score:
            best, best_score = theta + off, score
    return best


def test_rotation_vote_finds_the_kernel_density_peak() -> None:
    """The histogram-and-convolution vote lands within a small fraction of the kernel width of
    the peak of the explicit kernel density, for noisy line sets seen turned."""
    rng = np.random.default_rng(11)
    window, sigma = math.radians(20.0), math.radians(1.0)
    for _ in range(10):
        k = 8
        alpha = rng.uniform(-math.pi, math.pi, k)
        rho = rng.uniform(0.5, 10.0, k)
        turn = rng.uniform(-0.25, 0.25)
        xy: list[np.ndarray] = []
        starts: list[int] = []
        for a_, r_ in zip(alpha, rho, strict=True):
            n = np.array([math.cos(a_), math.sin(a_)])
            t = np.linspace(-1.0, 1.0, 20)[:, None] * rng.uniform(0.5, 2.0)
            starts.append(len(xy) * 20)
            xy.append(r_ * n + t * np.array([-n[1], n[0]]) + rng.normal(0, 0.01, (20, 2)))
        pts = np.vstack(xy)
        start = np.array(starts)
        stop = start + 20
        ref = fit_lines(pts, start, stop, 0.01)
        c, s = math.cos(turn), math.sin(turn)
        cur = fit_lines(pts @ np.array([[c, s], [-s, c]]), start, stop, 0.01)
        pred = -turn + rng.uniform(-0.1, 0.1)  # the points turned by +turn: θ = −turn
        got = rotation_from_lines(cur, ref, pred, window, sigma)
        want = _kde_vote(cur, ref, pred, window, sigma)
        assert abs(got - want) < 0.2 * sigma
        assert abs(got + turn) < 0.5 * sigma


def test_corner_covariance_matches_numeric_propagation() -> None:
    """A corner's covariance is J C Jᵀ of the intersection's numeric Jacobian with respect to
    both lines' (α, ρ), plus the floor."""
    rng = np.random.default_rng(2)
    walls = [(0.0, 4.0, 0.0, 0.5), (0.0, 0.5, 3.0, 0.2), (3.0, 0.2, 3.5, 3.0)]
    chunks = []
    for x1, y1, x2, y2 in walls:
        t = np.linspace(0.0, 1.0, 40)[:, None]
        chunks.append(np.array([x1, y1]) * (1 - t) + np.array([x2, y2]) * t)
    pts = np.vstack(chunks) + rng.normal(0, 0.005, (120, 2))
    start, stop = np.array([0, 40, 80]), np.array([40, 80, 120])
    lines = fit_lines(pts, start, stop, 0.01)
    floor = 0.02
    got = find_corners(lines, np.array([0, 1]), np.array([1, 2]), 0.5, 0.5, floor)
    assert len(got) == 2
    for j, (i1, i2) in enumerate([(0, 1), (1, 2)]):
        p0 = np.array([lines.alpha_rad[i1], lines.rho_m[i1], lines.alpha_rad[i2], lines.rho_m[i2]])

        def corner(p: np.ndarray) -> np.ndarray:
            return np.asarray(intersect(p[0:1], p[1:2], p[2:3], p[3:4])[0])

        jac = np.zeros((2, 4))
        for k in range(4):
            dp = np.zeros(4)
            dp[k] = 1e-7
            jac[:, k] = (corner(p0 + dp) - corner(p0 - dp)) / 2e-7
        cov_lines = np.zeros((4, 4))
        cov_lines[:2, :2] = lines.cov[i1]
        cov_lines[2:, 2:] = lines.cov[i2]
        want = jac @ cov_lines @ jac.T + floor**2 * np.eye(2)
        np.testing.assert_allclose(got.cov[j], want, rtol=1e-4, atol=1e-12)
        np.testing.assert_allclose(got.xy[j], corner(p0), atol=1e-9)
