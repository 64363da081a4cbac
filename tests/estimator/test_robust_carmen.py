"""The robust estimator on excerpts of the real CARMEN logs, scored with their relations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drivers.carmen import iter_log, read_relations
from estimator.metrics import score
from estimator.robust import RobustEstimator

# (log, scans, bound on mean local translation m, on mean local rotation deg): about 1.5× what
# the excerpt scores, and well under wheel odometry's rotation on the same relations.
EXCERPTS = [
    ("intel", 600, 0.025, 0.35),
    ("fr079", 600, 0.035, 0.45),
    ("aces", 600, 0.055, 0.6),
]


@pytest.mark.data
@pytest.mark.parametrize(("name", "n_scans", "max_trans_m", "max_rot_deg"), EXCERPTS)
def test_local_relations_on_a_log_excerpt(
    carmen_dir: Path, name: str, n_scans: int, max_trans_m: float, max_rot_deg: float
) -> None:
    """The first scans of each log, in file order, meet local-relation error bounds, every
    scan is used, and every pose is finite."""
    est = RobustEstimator()
    stamps, poses, updated = [], [], 0
    for item in iter_log(carmen_dir / name / f"{name}.clf.gz"):
        e = est.update(item.scan)
        stamps.append(item.stamp_s)
        poses.append((e.pose.x_m, e.pose.y_m, e.pose.theta_rad))
        updated += e.updated
        if len(stamps) >= n_scans:
            break
    poses_a = np.array(poses)
    assert np.all(np.isfinite(poses_a))
    assert updated >= 0.99 * n_scans
    local, _, _ = score(
        np.array(stamps), poses_a, read_relations(carmen_dir / name / f"{name}.relations")
    )
    assert local.n >= 30
    assert local.trans_m.mean < max_trans_m
    assert local.rot_deg.mean < max_rot_deg
