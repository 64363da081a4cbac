"""Why the back end is a Cauchy kernel followed by χ² rounds: on a graph of laps round a loop
with many right closures and injected wrong ones, it keeps the accuracy of the clean graph and
rejects every wrong closure, where plain least squares is ruined and a χ² test started from a
Gaussian solve rejects the right closures instead. Run with `-s` to see the figures
(docs/maps.md has them for 2000 poses, with GNC)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("gtsam", reason="the map extra (lidarloc[map]) is not installed")

from estimator.mapping.graph import Edge, between, compose, optimise

SIGMA = np.array([0.01, 0.01, math.radians(0.3)])
INFO = np.diag(SIGMA**-2)
STEP_M = 0.3
LAP_M = 32.0


def _lap_pose(u: float) -> tuple[float, float, float]:
    """A 10 × 6 m rectangle, driven anticlockwise, at distance u along it."""
    if u < 10:
        return (u, 0.0, 0.0)
    if u < 16:
        return (10.0, u - 10, math.pi / 2)
    if u < 26:
        return (10 - (u - 16), 6.0, math.pi)
    return (0.0, 6 - (u - 26), -math.pi / 2)


def laps_graph(
    n: int, n_wrong: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, list[Edge], int]:
    """Truth, the chain's drifted start, the edges (chain, right closures, then wrong ones) and
    the number of right closures."""
    rng = np.random.default_rng(seed)
    truth = np.array([_lap_pose(float(np.remainder(k * STEP_M, LAP_M))) for k in range(n)])
    truth = between(np.repeat(truth[:1], n, axis=0), truth)

    def measured(a: int, b: int) -> np.ndarray:
        return between(truth[a : a + 1], truth[b : b + 1])[0] + rng.normal(0.0, SIGMA)

    edges = [Edge(k, k + 1, measured(k, k + 1), INFO) for k in range(n - 1)]
    lap = int(LAP_M / STEP_M)
    right = [(k, k + lap * j) for k in range(0, n, 7) for j in (1, 2) if k + lap * j < n]
    edges += [Edge(a, b, measured(a, b), INFO, closure=True) for a, b in right]
    for _ in range(n_wrong):
        a = int(rng.integers(0, n - 200))
        b = int(rng.integers(a + 100, n))
        x = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-math.pi, math.pi)])
        edges.append(Edge(a, b, x, INFO, closure=True))
    start = [truth[0]]
    for e in edges[: n - 1]:
        start.append(compose(np.array([start[-1]]), e.x[None])[0])
    return truth, np.array(start), edges, len(right)


def test_cauchy_then_chi2_rejects_wrong_closures_and_keeps_the_right() -> None:
    truth, start, edges, n_right = laps_graph(1000, 25)
    figures = {}
    for robust in ("none", "cauchy", "chi2"):
        sol = optimise(start, edges, robust)  # type: ignore[arg-type]
        e = between(truth, sol.poses)
        figures[robust] = (float(np.hypot(e[:, 0], e[:, 1]).mean()), sol)
        print(
            f"{robust:7s} mean {figures[robust][0]:.4f} m, {sol.seconds:.2f} s, kept right "
            f"{int(sol.kept[:n_right].sum())}/{n_right}, wrong {int(sol.kept[n_right:].sum())}/25"
        )
    clean_truth, clean_start, clean, _ = laps_graph(1000, 0)
    e = between(clean_truth, optimise(clean_start, clean, "cauchy").poses)
    clean_mean = float(np.hypot(e[:, 0], e[:, 1]).mean())
    chosen = figures["chi2"][1]
    assert not chosen.kept[n_right:].any()  # every wrong closure rejected
    assert chosen.kept[:n_right].mean() >= 0.98  # nearly every right one kept
    assert figures["chi2"][0] <= 1.1 * clean_mean + 0.002  # as accurate as without them
    assert figures["none"][0] > 10 * figures["chi2"][0]  # plain least squares is ruined
