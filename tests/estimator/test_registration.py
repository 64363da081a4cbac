"""The registration's fast paths against slow, obvious references: corner terms, the
projective lookup, the rotation vote and the corner covariance."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from synthetic_scenes import cast, room

from estimator.corners import find_corners, intersect
from estimator.features import extract
from estimator.line_index import (
    COL_NX,
    COL_NY,
    COL_RHO,
    COL_W,
    COL_W2,
    LineIndex,
    local_normals,
)
from estimator.lines import Lines, fit_lines
from estimator.matching import rotation_from_lines
from estimator.params import MatchParams, RobustParams, SegmentParams
from estimator.registration import CornerTerms
from estimator.types import Pose2

# The bearing window of the estimator's local normals.
WINDOW_RAD = SegmentParams().normal_window_rad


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
    spacing = float(angles[1] - angles[0])
    feats = extract(xy, angles[ok], spacing, prm.segments, prm.corners, prm.range_sigma_m)
    return feats.xy, feats.index(prm.segments)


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


def test_index_constrains_split_points_in_both_axes_and_straight_clutter_along_its_normal() -> None:
    """A corner's split point keeps two axis-aligned residuals; a short straight piece too small
    to be a line gets one along its own normal; a scattered point keeps two."""
    t = np.linspace(0.0, 1.0, 30)
    wall_a = np.column_stack((3.0 + 0.0 * t, -1.5 + 1.5 * t))  # ends at the corner (3, 0)
    # From the corner on, bent by only 20°: the split point's neighbourhood looks straight.
    bend = np.exp(1j * math.radians(110.0)) * 1.5 * t[1:] + 3.0
    wall_b = np.column_stack((bend.real, bend.imag))
    piece = np.column_stack((1.0 + 0.03 * np.arange(4), -1.0 - 0.03 * np.arange(4)))  # 45°
    xy = np.vstack((wall_a, wall_b, piece, [[-2.0, 2.0]]))
    lines = fit_lines(xy, np.array([0, 30]), np.array([29, 59]), 0.01)
    index = LineIndex.build(xy, lines, math.radians(0.5), SegmentParams(clutter_max_gap_m=1.0))
    # Table columns are sorted by bearing: find each point's column by its position.
    col = {complex(round(z.real, 9), round(z.imag, 9)): i for i, z in enumerate(index.xy[:-1])}

    def column(k: int) -> np.ndarray:
        return index.table[:, col[complex(round(xy[k, 0], 9), round(xy[k, 1], 9))]]

    split = column(29)
    assert split[COL_W2] == 1.0 and (split[COL_NX], split[COL_NY]) == (1.0, 0.0)
    for k in range(59, 63):
        c = column(k)
        assert c[COL_W2] == 0.0
        # The piece runs along (1, −1): its normal is ±(1, 1)/√2.
        assert abs(abs(c[COL_NX] + c[COL_NY]) - math.sqrt(2.0)) < 1e-9
        assert abs(c[COL_RHO] - (c[COL_NX] * xy[k, 0] + c[COL_NY] * xy[k, 1])) < 1e-9
    assert column(63)[COL_W2] == 1.0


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
        vote = MatchParams(rotation_window_rad=window, rotation_sigma_rad=sigma)
        got = rotation_from_lines(cur, ref, pred, vote)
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


def _normals_by_loop(
    xy: np.ndarray, half: int, radius_m: float, planarity: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per point: the neighbours within the window and radius, their covariance's eigenvectors."""
    n = xy.shape[0]
    normal, rho, straight = np.zeros((n, 2)), np.zeros(n), np.zeros(n, bool)
    for i in range(n):
        pts = [xy[j] for j in range(max(0, i - half), min(n, i + half + 1))]
        pts = [p for p in pts if math.dist(p, xy[i]) < radius_m]
        centre = np.mean(pts, axis=0)
        evals, evecs = np.linalg.eigh(np.cov(np.array(pts).T, bias=True))
        normal[i] = evecs[:, 0]  # the smaller eigenvalue's vector
        rho[i] = float(normal[i] @ centre)
        straight[i] = len(pts) >= 3 and evals[0] < planarity * evals[1]
    return normal, rho, straight


def test_local_normals_match_an_eigen_decomposition_per_point() -> None:
    """The vectorised normals of points on no line equal a per-point eigen decomposition of
    their neighbourhood, on a scene with walls, a corner, a circle and scattered clutter."""
    rng = np.random.default_rng(11)
    t = np.linspace(0.0, 1.0, 40)
    wall = np.column_stack((2.0 + 0.01 * rng.normal(size=40), -1.0 + 2.0 * t))
    corner = np.column_stack((1.0 - t[:20], 1.0 + 0.0 * t[:20]))
    circle = 0.3 * np.column_stack((np.cos(6 * t), np.sin(6 * t))) + [1.0, -1.5]
    clutter = rng.uniform(-3, 3, (30, 2))
    xy = np.vstack((wall, corner, circle, clutter))
    spacing = math.radians(0.5)
    normal, rho, straight = local_normals(xy, spacing, 0.2, 0.1, WINDOW_RAD)
    ref_normal, ref_rho, ref_straight = _normals_by_loop(xy, 3, 0.2, 0.1)
    np.testing.assert_array_equal(straight, ref_straight)
    # Same line up to the normal's sign.
    sign = np.sign(normal.real * ref_normal[:, 0] + normal.imag * ref_normal[:, 1])
    sel = straight
    np.testing.assert_allclose((sign * normal.real)[sel], ref_normal[sel, 0], atol=1e-7)
    np.testing.assert_allclose((sign * normal.imag)[sel], ref_normal[sel, 1], atol=1e-7)
    np.testing.assert_allclose((sign * rho)[sel], ref_rho[sel], atol=1e-7)
    assert straight[:40].all() and not straight[-30:].any()


@settings(max_examples=60, deadline=None)
@given(
    alpha=st.floats(-math.pi, math.pi),
    rho_m=st.floats(0.3, 20.0),
    spacing_deg=st.sampled_from([0.25, 0.5, 1.0]),
)
def test_local_normals_of_a_straight_run_are_its_line(
    alpha: float, rho_m: float, spacing_deg: float
) -> None:
    """Points on one line, of any orientation, get that line's normal and distance."""
    normal_true = complex(math.cos(alpha), math.sin(alpha))
    along = normal_true * 1j
    z = rho_m * normal_true + along * np.linspace(-0.15, 0.15, 13)
    xy = np.column_stack((z.real, z.imag))
    normal, rho, straight = local_normals(xy, math.radians(spacing_deg), 0.2, 0.1, WINDOW_RAD)
    assert straight.all()
    # The same line, whatever the normal's sign: n·n_true = ±1 and ρ matches with that sign.
    dot = (normal * normal_true.conjugate()).real
    np.testing.assert_allclose(np.abs(dot), 1.0, atol=1e-9)
    np.testing.assert_allclose(rho * np.sign(dot), rho_m, atol=1e-9)
    assert local_normals(np.zeros((0, 2)), 0.01, 0.2, 0.1, WINDOW_RAD)[2].shape == (0,)
