"""Closed-form solvers and association checks: Kabsch, two-point transforms, RANSAC, 3×3 solve,
the covariance's degeneracy test, and the line-direction rotation vote."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from estimator.covariance import covariance_from_information
from estimator.lines import fit_lines
from estimator.matching import consistent_pairs, rotation_from_lines
from estimator.params import MatchParams
from estimator.solve import apply, rigid_from_two_pairs, solve3, weighted_kabsch

transforms = st.tuples(
    st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), st.floats(-math.pi + 1e-6, math.pi)
)


@settings(max_examples=100, deadline=None)
@given(x=transforms, seed=st.integers(0, 10_000))
def test_weighted_kabsch_recovers_any_rigid_transform(
    x: tuple[float, float, float], seed: int
) -> None:
    """Exact correspondences under any transform give that transform back."""
    rng = np.random.default_rng(seed)
    src = rng.uniform(-10, 10, (8, 2))
    truth = np.array(x)
    got = weighted_kabsch(src, apply(truth, src), rng.uniform(0.1, 2.0, 8))
    assert np.allclose(got[:2], truth[:2], atol=1e-9)
    assert abs(math.remainder(got[2] - truth[2], math.tau)) < 1e-9


@settings(max_examples=100, deadline=None)
@given(x=transforms, seed=st.integers(0, 10_000))
def test_two_pairs_give_the_transform(x: tuple[float, float, float], seed: int) -> None:
    """The paper's case: two corners seen twice fix the motion."""
    rng = np.random.default_rng(seed)
    src = rng.uniform(-10, 10, (2, 2))
    if np.hypot(*(src[1] - src[0])) < 0.1:
        return
    dst = apply(np.array(x), src)
    theta, t = rigid_from_two_pairs(src[:1], src[1:], dst[:1], dst[1:])
    assert abs(math.remainder(theta[0] - x[2], math.tau)) < 1e-9
    assert np.allclose(t[0], x[:2], atol=1e-9)


def test_one_wrong_match_does_not_spoil_the_consistent_set() -> None:
    """Among six corner matches, the two swapped ones are rejected and the four right kept."""
    rng = np.random.default_rng(5)
    src = rng.uniform(-6, 6, (6, 2))
    dst = apply(np.array([0.3, -0.2, 0.1]), src) + rng.normal(0, 0.01, (6, 2))
    dst[[1, 4]] = dst[[4, 1]]
    inliers = consistent_pairs(src, dst, inlier_m=0.1)
    assert inliers.tolist() == [True, False, True, True, False, True]


def test_solve3_agrees_with_numpy_and_refuses_indefinite_matrices() -> None:
    """The plain-float Cholesky solve matches numpy on SPD matrices and returns None otherwise."""
    rng = np.random.default_rng(2)
    for _ in range(50):
        m = rng.normal(size=(3, 3))
        a = m @ m.T + 0.1 * np.eye(3)
        b = rng.normal(size=3)
        got = solve3(a, b)
        assert got is not None
        assert np.allclose(got, np.linalg.solve(a, b))
    assert solve3(np.diag([1.0, -1.0, 1.0]), np.ones(3)) is None
    assert solve3(np.zeros((3, 3)), np.ones(3)) is None


def test_covariance_flags_and_inflates_an_unconstrained_direction() -> None:
    """Information along x missing (a corridor): degenerate, and σx set to the stated value;
    a well-posed room is not degenerate and its covariance is the inverse information."""
    corridor_info = np.diag([1e-3, 1e6, 1e5])
    cov, degenerate = covariance_from_information(corridor_info, 1.0, 1e-3, 0.5)
    assert degenerate
    assert math.isclose(cov[0, 0], 0.25)
    assert math.isclose(cov[1, 1], 1e-6)
    room_info = np.array([[1e6, 2e4, 0.0], [2e4, 8e5, 1e3], [0.0, 1e3, 1e5]])
    cov, degenerate = covariance_from_information(room_info, 2.0, 1e-3, 0.5)
    assert not degenerate
    assert np.allclose(cov, 4.0 * np.linalg.inv(room_info))


def test_rotation_vote_finds_the_turn_between_wall_sets() -> None:
    """Walls turned by 7° vote for 7°, from a prediction of 0 (not the prediction itself)."""
    rng = np.random.default_rng(4)
    chunks, starts = [], []
    for alpha, rho in [(0.0, 3.0), (1.3, 2.0), (2.5, 4.0), (-1.2, 2.5)]:
        normal = np.array([math.cos(alpha), math.sin(alpha)])
        t = np.linspace(-1.0, 1.0, 30)
        pts = rho * normal + t[:, None] * np.array([-normal[1], normal[0]])
        starts.append(sum(len(c) for c in chunks))
        chunks.append(pts + rng.normal(0, 0.005, pts.shape))
    xy = np.vstack(chunks)
    start = np.array(starts)
    stop = np.append(start[1:], len(xy))
    ref = fit_lines(xy, start, stop, 0.01)
    turn = math.radians(7.0)
    c, s = math.cos(-turn), math.sin(-turn)
    cur = fit_lines(xy @ np.array([[c, s], [-s, c]]), start, stop, 0.01)  # seen turned by +7°
    got = rotation_from_lines(cur, ref, 0.0, MatchParams())
    assert abs(got - turn) < math.radians(0.2)
