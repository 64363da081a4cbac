"""The pose graph: keyframe poses linked by measured relative poses, solved by GTSAM.

Nodes are keyframes; an edge is one measured pose of keyframe b in keyframe a's frame with its
3×3 information (x, y, θ). Sequence edges (the tracker's chain) are trusted as Gaussian. Loop
closures may be wrong however well they registered (two aisles of the same racks look alike),
so the back end is robust: closures first enter through a Cauchy kernel, which bounds the pull
of any one of them; a χ² test on each closure's residual at that solution then drops the ones
the rest of the graph contradicts, and the graph is solved again with the survivors as plain
Gaussians (a Cauchy kernel left in place would also shave the good closures' pull).
Figures for this choice against GNC, the kernel alone and a plain solve are in `docs/maps.md`.

GTSAM is an optional dependency (`lidarloc[map]`): it is imported only when a graph is solved,
so loading and using a map never needs it. The first node is held fixed: the map frame is the
first keyframe's (the first pose of the run).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from estimator.scan import FloatArray

Robust = Literal["chi2", "cauchy", "gnc", "none"]

# χ² with 3 degrees of freedom at 99.9 %: a right closure fails it once in a thousand.
CHI2_3DOF_999 = 16.27
# The Cauchy kernel's scale in whitened units (σ): residuals past ~3σ lose most of their weight.
CAUCHY_SCALE = 3.0
# Rounds of χ² test and re-solve at most.
MAX_ROUNDS = 4
# Holding the first node: effectively fixed, without a singular prior.
ANCHOR_SIGMA = 1e-6


class OptimiserMissing(RuntimeError):
    """GTSAM is not installed: building a map needs the `lidarloc[map]` extra."""


@dataclass(frozen=True, slots=True, eq=False)
class Edge:
    """One measured relative pose.

    Attributes:
        a, b: node indices.
        x: (3,) the pose of b in a's frame (x_m, y_m, theta_rad).
        info: (3, 3) its information matrix.
        closure: a loop closure (robust, may be rejected) rather than a sequence edge.
    """

    a: int
    b: int
    x: FloatArray
    info: FloatArray
    closure: bool = False


@dataclass(frozen=True, slots=True, eq=False)
class Solution:
    """The optimised graph.

    Attributes:
        poses: (n, 3) node poses in the first node's frame.
        kept: (number of closures,) which closures the robust back end kept, in edge order.
        seconds: wall time of the solve(s).
        solves: how many nonlinear solves ran.
    """

    poses: FloatArray
    kept: np.ndarray
    seconds: float
    solves: int
    rejected_edges: tuple[int, ...] = field(default=())


def import_gtsam() -> Any:
    """The gtsam module, or `OptimiserMissing` with the extra to install."""
    try:
        import gtsam  # type: ignore[import-not-found,unused-ignore]
    except ImportError:
        raise OptimiserMissing("building a map needs GTSAM: pip install 'lidarloc[map]'") from None
    return gtsam


def between(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise a⁻¹ ∘ b of (n, 3) poses (angles wrapped)."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    dth = np.remainder(b[:, 2] - a[:, 2] + math.pi, math.tau) - math.pi
    return np.column_stack((c * dx + s * dy, -s * dx + c * dy, dth))


def compose(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise a ∘ b of (n, 3) poses (angles wrapped)."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    th = np.remainder(a[:, 2] + b[:, 2] + math.pi, math.tau) - math.pi
    return np.column_stack(
        (a[:, 0] + c * b[:, 0] - s * b[:, 1], a[:, 1] + s * b[:, 0] + c * b[:, 1], th)
    )


def residuals_chi2(poses: FloatArray, edges: Sequence[Edge]) -> FloatArray:
    """Each edge's squared Mahalanobis residual eᵀ I e at `poses` (e = measured⁻¹ ∘ estimated)."""
    if not edges:
        return np.zeros(0)
    a = np.array([e.a for e in edges])
    b = np.array([e.b for e in edges])
    meas = np.array([e.x for e in edges])
    info = np.array([e.info for e in edges])
    err = between(meas, between(poses[a], poses[b]))
    return np.asarray(np.einsum("ni,nij,nj->n", err, info, err))


def optimise(poses0: FloatArray, edges: Sequence[Edge], robust: Robust = "chi2") -> Solution:
    """Solve the graph from the initial `poses0` (n, 3).

    Args:
        poses0: initial node poses; node 0 is held where it is.
        edges: sequence edges and closures.
        robust: "chi2" (a Cauchy kernel on the closures, then rounds of a χ² test on each
            closure at the solution and a Gaussian re-solve with those that pass: the
            default), "cauchy" (the kernel alone), "gnc" (GTSAM's graduated non-convexity over
            the closures, then the χ² rounds) or "none" (every closure a plain Gaussian).

    Raises:
        OptimiserMissing: GTSAM is not installed.
    """
    gtsam = import_gtsam()
    started = time.perf_counter()
    closures = [k for k, e in enumerate(edges) if e.closure]
    poses = _solve(gtsam, poses0, edges, kernel=robust in ("cauchy", "chi2"), gnc=robust == "gnc")
    solves = 1
    kept = np.ones(len(closures), dtype=bool)
    if robust in ("chi2", "gnc") and closures:
        # A wrong closure bends the solution and can push a right one over the test too; a
        # closure dropped in one round comes back when the next solution fits it again.
        for _ in range(MAX_ROUNDS):
            chi2 = residuals_chi2(poses, [edges[k] for k in closures])
            now = chi2 <= CHI2_3DOF_999
            if solves > 1 and np.array_equal(now, kept):
                break
            kept = now
            drop = {closures[i] for i in np.flatnonzero(~kept)}
            poses = _solve(
                gtsam,
                poses,
                [e for k, e in enumerate(edges) if k not in drop],
                kernel=False,
                gnc=False,
            )
            solves += 1
    rejected = tuple(closures[i] for i in np.flatnonzero(~kept))
    return Solution(poses, kept, time.perf_counter() - started, solves, rejected)


def _solve(
    gtsam: Any, poses0: FloatArray, edges: Sequence[Edge], *, kernel: bool, gnc: bool
) -> FloatArray:
    """One Levenberg-Marquardt (or GNC) solve of the graph."""
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for k, (x, y, th) in enumerate(poses0.tolist()):
        values.insert(k, gtsam.Pose2(x, y, th))
    x0, y0, th0 = poses0[0].tolist()
    graph.add(
        gtsam.PriorFactorPose2(
            0, gtsam.Pose2(x0, y0, th0), gtsam.noiseModel.Diagonal.Sigmas(np.full(3, ANCHOR_SIGMA))
        )
    )
    cauchy = gtsam.noiseModel.mEstimator.Cauchy.Create(CAUCHY_SCALE)
    known: list[int] = []  # GNC: the factors it must not question (the prior, the sequence)
    known.append(0)
    for e in edges:
        info = 0.5 * (e.info + e.info.T)
        model = gtsam.noiseModel.Gaussian.Information(info)
        if e.closure and kernel:
            model = gtsam.noiseModel.Robust.Create(cauchy, model)
        if not e.closure:
            known.append(graph.size())
        x, y, th = e.x.tolist()
        graph.add(gtsam.BetweenFactorPose2(e.a, e.b, gtsam.Pose2(x, y, th), model))
    if gnc:
        params = gtsam.GncLMParams()
        params.setKnownInliers(known)
        result = gtsam.GncLMOptimizer(graph, values, params).optimize()
    else:
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(100)
        params.setRelativeErrorTol(1e-6)
        result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    out = np.empty_like(poses0)
    for k in range(poses0.shape[0]):
        p = result.atPose2(k)
        out[k] = (p.x(), p.y(), p.theta())
    return out
