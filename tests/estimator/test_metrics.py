"""The relations metric: exact on constructed trajectories, robust to unsorted stamps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimator.metrics import lookup_indices, relation_errors, score
from estimator.types import Pose2


def relations_of(
    stamps: np.ndarray, poses: list[Pose2], pairs: list[tuple[int, int]]
) -> np.ndarray:
    """Relations δ* = inv(P(t1)) ∘ P(t2) taken from a trajectory itself."""
    rows = []
    for i, j in pairs:
        d = poses[i].between(poses[j])
        rows.append((stamps[i], stamps[j], d.x_m, d.y_m, d.theta_rad))
    return np.array(rows)


class TestRelationErrors:
    def test_perfect_trajectory_scores_zero(self) -> None:
        """A trajectory scored against relations taken from itself has zero error."""
        rng = np.random.default_rng(1)
        poses = [Pose2(*rng.normal(size=2) * 5, rng.uniform(-math.pi, math.pi)) for _ in range(20)]
        stamps = np.arange(20) * 0.2 + 1000.0
        rel = relations_of(stamps, poses, [(i, i + 1) for i in range(19)] + [(15, 2)])
        arr = np.array([(p.x_m, p.y_m, p.theta_rad) for p in poses])
        trans, rot, _ = relation_errors(stamps, arr, rel)
        assert trans.max() < 1e-9 and rot.max() < 1e-7

    def test_known_error_in_the_first_frame(self) -> None:
        """A 0.1 m error along the first pose's x axis and 2° of yaw are measured as such."""
        stamps = np.array([0.0, 1.0])
        est = np.array([[1.0, 2.0, math.pi / 2], [1.0, 3.1, math.pi / 2 + math.radians(2)]])
        rel = np.array([[0.0, 1.0, 1.0, 0.0, 0.0]])  # truth: 1 m straight ahead, no turn
        trans, rot, dt = relation_errors(stamps, est, rel)
        assert trans[0] == pytest.approx(0.1)
        assert rot[0] == pytest.approx(2.0)
        assert dt[0] == 1.0

    def test_reversed_relation(self) -> None:
        """t2 < t1 (as in Intel) is the inverse relation, not an error."""
        stamps = np.array([0.0, 1.0])
        est = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.5]])
        inv = Pose2(1.0, 0.0, 0.5).inverse()
        rel = np.array([[1.0, 0.0, inv.x_m, inv.y_m, inv.theta_rad]])
        trans, rot, _ = relation_errors(stamps, est, rel)
        assert trans[0] < 1e-12 and rot[0] < 1e-9


class TestLookup:
    def test_unsorted_stamps_are_found_by_value(self) -> None:
        """Stamps that step back (Intel) are looked up by value, not by order."""
        stamps = np.array([5.0, 3.0, 4.0, 10.0])
        assert lookup_indices(stamps, np.array([3.0, 10.0, 4.00005, 7.0])).tolist() == [1, 3, 2, -1]

    def test_missing_relations_are_counted(self) -> None:
        """Relations whose stamps have no pose are not scored but counted as missing."""
        stamps = np.array([0.0, 1.0])
        est = np.zeros((2, 3))
        rel = np.array([[0.0, 1.0, 0.0, 0.0, 0.0], [0.0, 9.0, 1.0, 0.0, 0.0]])
        local, every, missing = score(stamps, est, rel)
        assert (local.n, every.n, missing) == (1, 1, 1)

    def test_local_and_all_split_at_five_seconds(self) -> None:
        """Local relations are those with |t2 − t1| ≤ 5 s; all includes the rest."""
        stamps = np.array([0.0, 5.0, 60.0])
        est = np.zeros((3, 3))
        rel = np.array([[0.0, 5.0, 0.1, 0.0, 0.0], [0.0, 60.0, 0.3, 0.0, 0.0]])
        local, every, _ = score(stamps, est, rel)
        assert local.n == 1 and local.trans_m.mean == pytest.approx(0.1)
        assert every.n == 2 and every.trans_m.mean == pytest.approx(0.2)
        assert every.trans_m.std == pytest.approx(np.std([0.1, 0.3], ddof=1))
