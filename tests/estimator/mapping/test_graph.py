"""The pose graph: a consistent graph is recovered from a bad start; a wrong loop closure is
rejected and does not bend the solution; the choice of back end, measured."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("gtsam", reason="the map extra (lidarloc[map]) is not installed")

from estimator.mapping.graph import Edge, between, compose, optimise

INFO = np.diag([1e4, 1e4, 1e5])  # 1 cm, 0.18°


def _loop(seed: int, n: int) -> np.ndarray:
    """n poses around a loop ~ 8 m across, with some wobble."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    r = 4.0 + rng.uniform(-0.3, 0.3, n)
    th = t + math.pi / 2 + rng.uniform(-0.2, 0.2, n)
    return np.column_stack(
        (r * np.cos(t), r * np.sin(t), np.remainder(th + math.pi, math.tau) - math.pi)
    )


def _edges(truth: np.ndarray, closures: list[tuple[int, int]]) -> list[Edge]:
    n = truth.shape[0]
    out = [
        Edge(k, k + 1, between(truth[k : k + 1], truth[k + 1 : k + 2])[0], INFO)
        for k in range(n - 1)
    ]
    out += [
        Edge(a, b, between(truth[a : a + 1], truth[b : b + 1])[0], INFO, closure=True)
        for a, b in closures
    ]
    return out


def _relative_to_first(p: np.ndarray) -> np.ndarray:
    return between(np.repeat(p[:1], len(p), axis=0), p)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(12, 40))
def test_consistent_graph_is_recovered(seed: int, n: int) -> None:
    """Exact edges, a start drifted by a growing heading error: the solve returns the truth."""
    truth = _loop(seed, n)
    truth = _relative_to_first(truth)
    closures = [(0, n - 1), (1, n - 2), (2, n // 2)]
    drift = np.column_stack((np.zeros(n), np.zeros(n), np.linspace(0, 0.3, n)))
    start = compose(truth, drift)
    sol = optimise(start, _edges(truth, closures))
    assert sol.kept.all()
    assert np.allclose(sol.poses[:, :2], truth[:, :2], atol=1e-4)
    assert np.allclose(
        np.remainder(sol.poses[:, 2] - truth[:, 2] + math.pi, math.tau) - math.pi, 0, atol=1e-5
    )


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    wrong=st.tuples(st.floats(1.0, 5.0), st.floats(-5.0, 5.0), st.floats(-math.pi, math.pi)),
)
def test_a_wrong_closure_is_rejected(seed: int, wrong: tuple[float, float, float]) -> None:
    """Among right closures, one wrong by ≥ 1 m is rejected and the poses stay within 1 cm."""
    n = 30
    truth = _relative_to_first(_loop(seed, n))
    edges = _edges(truth, [(0, n - 1), (1, n - 2), (3, 17), (5, 20)])
    edges.append(Edge(8, 24, np.array(wrong), INFO, closure=True))
    sol = optimise(truth.copy(), edges)
    assert sol.kept.tolist() == [True, True, True, True, False]
    assert sol.rejected_edges == (len(edges) - 1,)
    assert np.abs(sol.poses[:, :2] - truth[:, :2]).max() < 0.01


def test_plain_least_squares_is_bent_by_the_same_closure() -> None:
    """Why a robust back end: the same wrong closure as plain Gaussian bends the graph by
    decimetres (the measurement that `robust="none"` is worse)."""
    n = 30
    truth = _relative_to_first(_loop(3, n))
    edges = _edges(truth, [(0, n - 1), (1, n - 2)])
    edges.append(Edge(8, 24, np.array([2.0, 1.0, 0.5]), INFO, closure=True))
    plain = optimise(truth.copy(), edges, robust="none")
    robust = optimise(truth.copy(), edges)
    err_plain = np.abs(plain.poses[:, :2] - truth[:, :2]).max()
    err_robust = np.abs(robust.poses[:, :2] - truth[:, :2]).max()
    assert err_plain > 0.1 > 0.01 > err_robust
