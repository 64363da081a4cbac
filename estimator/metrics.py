"""The relations metric of Kümmerle et al. (2009) for 2D trajectories.

For each relation (t1, t2, δ*), with δ* the pose at t2 in the frame at t1, the estimate gives
δ = inv(P̂(t1)) ∘ P̂(t2); the error is the translation ‖t_δ − t_δ*‖ (m) and the rotation
|wrap(θ_δ − θ_δ*)| (deg), as in `shared/notes/evaluation.md` §4.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator.scan import FloatArray
from estimator.segments import IntArray

LOCAL_MAX_DT_S = 5.0  # "local" relations: |t2 − t1| ≤ 5 s, what frame-to-frame odometry controls
STAMP_TOLERANCE_S = 1e-4  # relation stamps equal scan stamps; some logs print only 5 decimals


@dataclass(frozen=True, slots=True)
class Stat:
    mean: float
    std: float  # sample standard deviation (N − 1), as Cartographer reports
    max: float

    @classmethod
    def of(cls, values: FloatArray) -> Stat:
        if values.size == 0:
            return cls(0.0, 0.0, 0.0)
        std = float(np.std(values, ddof=1)) if values.size > 1 else 0.0
        return cls(float(np.mean(values)), std, float(np.max(values)))


@dataclass(frozen=True, slots=True)
class RelationScore:
    """Errors over a set of relations: absolute and squared, translation (m) and rotation (deg)."""

    n: int
    trans_m: Stat
    rot_deg: Stat
    trans_sq_m2: Stat
    rot_sq_deg2: Stat

    @classmethod
    def of(cls, trans_m: FloatArray, rot_deg: FloatArray) -> RelationScore:
        return cls(
            int(trans_m.size),
            Stat.of(trans_m),
            Stat.of(rot_deg),
            Stat.of(trans_m**2),
            Stat.of(rot_deg**2),
        )


def lookup_indices(stamps_s: FloatArray, query_s: FloatArray) -> IntArray:
    """Index of the stamp equal (within tolerance) to each query, or −1 (stamps may be unsorted)."""
    order = np.argsort(stamps_s, kind="stable")
    sorted_stamps = stamps_s[order]
    pos = np.clip(np.searchsorted(sorted_stamps, query_s), 1, max(len(order) - 1, 1))
    if len(order) == 0:
        return np.full(query_s.shape, -1, dtype=np.int64)
    left, right = sorted_stamps[pos - 1], sorted_stamps[np.minimum(pos, len(order) - 1)]
    use_left = np.abs(query_s - left) <= np.abs(query_s - right)
    best = np.where(use_left, pos - 1, np.minimum(pos, len(order) - 1))
    found = np.abs(sorted_stamps[best] - query_s) <= STAMP_TOLERANCE_S
    return np.where(found, order[best], -1)


def signed_relation_errors(
    stamps_s: FloatArray, poses: FloatArray, relations: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Per-relation signed errors of a trajectory, in each relation's first frame.

    Args:
        stamps_s: (n,) the stamp of each estimated pose.
        poses: (n, 3) estimated (x, y, theta) at those stamps.
        relations: (m, 5) rows (t1, t2, x, y, yaw) of reference relations.

    Returns:
        ((k, 3) errors (x m, y m, θ rad wrapped), (k,) |t2 − t1| s) for the k relations whose
        two stamps both have a pose.
    """
    i1 = lookup_indices(stamps_s, relations[:, 0])
    i2 = lookup_indices(stamps_s, relations[:, 1])
    ok = (i1 >= 0) & (i2 >= 0)
    a, b, rel = poses[i1[ok]], poses[i2[ok]], relations[ok]
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    ex = c * dx + s * dy - rel[:, 2]
    ey = -s * dx + c * dy - rel[:, 3]
    dth = b[:, 2] - a[:, 2] - rel[:, 4]
    eth = np.arctan2(np.sin(dth), np.cos(dth))
    return np.column_stack((ex, ey, eth)), np.abs(rel[:, 1] - rel[:, 0])


def relation_errors(
    stamps_s: FloatArray, poses: FloatArray, relations: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per-relation errors of a trajectory (`signed_relation_errors`, as magnitudes).

    Returns:
        (trans_m, rot_deg, dt_s) for the relations whose two stamps both have a pose.
    """
    err, dt = signed_relation_errors(stamps_s, poses, relations)
    return np.hypot(err[:, 0], err[:, 1]), np.abs(np.degrees(err[:, 2])), dt


def score(
    stamps_s: FloatArray, poses: FloatArray, relations: FloatArray
) -> tuple[RelationScore, RelationScore, int]:
    """(local, all, missing): scores on local (|Δt| ≤ 5 s) and on all relations, and how many
    relations had no pose at one of their stamps (a complete run has none)."""
    trans, rot, dt = relation_errors(stamps_s, poses, relations)
    local = dt <= LOCAL_MAX_DT_S
    missing = int(relations.shape[0] - trans.size)
    return RelationScore.of(trans[local], rot[local]), RelationScore.of(trans, rot), missing
