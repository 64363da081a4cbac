"""Map building on the simulator, against exact truth: a drive down a rack aisle and back
(loop closures on the way back), its keyframe poses, and the map it makes."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

pytest.importorskip("gtsam", reason="the map extra (lidarloc[map]) is not installed")

from drivers.sim.scenarios import make_scenario
from drivers.sim.sensor import SENSORS
from drivers.sim.simulator import Simulator
from estimator.mapping.builder import Recorder, optimise_run
from estimator.mapping.graph import between
from estimator.mapping.model import OCCUPIED
from estimator.mapping.products import make_map
from estimator.mapping.raster import to_map_frame
from estimator.robust import RobustEstimator


@dataclass
class Drive:
    """A recorded simulated run: the recorder, the world, and the laser's true pose at every
    scan (world frame), at the first scan, and at every keyframe relative to the first scan
    (the map frame)."""

    recorder: Recorder
    world: object
    truth_world: np.ndarray
    first_world: np.ndarray
    keyframe_truth: np.ndarray


def drive(name: str, seconds: float, model: str = "rplidar", seed: int = 0) -> Drive:
    """Run the tracker over a named scenario with exact truth, recording it for map building."""
    scenario = make_scenario(name, seed=seed)
    sensor = SENSORS[model]
    sim = Simulator(scenario.world, scenario.motion, sensor, seed=seed)
    n = int(min(seconds, scenario.duration_s) * sensor.rate_hz)
    est = RobustEstimator()
    rec = Recorder(est)
    truth = []
    for i in range(n):
        s = sim.scan(i)
        rec.observe(est.update(s.to_scan()))
        est.finish()
        truth.append((s.truth.x_m, s.truth.y_m, s.truth.theta_rad))
    truth_a = np.array(truth)
    by_stamp = {ns: k for k, ns in enumerate(rec.stamps_ns)}
    kf_idx = [by_stamp[kf.stamp_ns] for kf in rec.keyframes]
    kf_truth = between(np.repeat(truth_a[:1], len(kf_idx), axis=0), truth_a[kf_idx])
    return Drive(rec, scenario.world, truth_a, truth_a[0], kf_truth)


@pytest.fixture(scope="module")
def racks() -> Drive:
    return drive("racks", 60.0)


def _errors(d: Drive, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e = between(d.keyframe_truth, poses)
    return np.hypot(e[:, 0], e[:, 1]), np.degrees(np.abs(e[:, 2]))


def test_keyframe_poses_match_truth(racks: Drive) -> None:
    """Out along the aisle, a half turn, and back: the optimised keyframes are within 5.5 cm of
    truth on average, 15 cm at worst and 0.5° in rotation, and better than the tracker's chain.

    (The chain is 0.09 m off on average since the deskew carries the sweep's velocity to its
    middle, 0.14 m before; the graph gives 0.047 m, 0.048 m before: the relative bound went from
    half the chain's error to 0.6 of it as the chain improved, and the absolute one from 6 cm
    to 5.5 cm.)"""
    slam = optimise_run(racks.recorder)
    assert slam.closures > 0 and slam.candidates["near_ok"] > 0
    assert np.allclose(slam.keyframe_poses[0], 0.0, atol=1e-9)  # the map frame: the first pose
    trans, rot = _errors(racks, slam.keyframe_poses)
    chain = np.array([[k.pose.x_m, k.pose.y_m, k.pose.theta_rad] for k in racks.recorder.keyframes])
    chain_trans, _ = _errors(racks, chain)
    print(
        f"keyframes {len(trans)}: mean {trans.mean():.4f} m, max {trans.max():.4f} m, "
        f"rot max {rot.max():.3f}°; tracker mean {chain_trans.mean():.4f} m"
    )
    assert trans.mean() <= 0.055
    assert trans.max() <= 0.15
    assert rot.max() <= 0.5
    assert trans.mean() < 0.6 * chain_trans.mean()
    # Every scan's pose is its keyframe's ∘ the tracker's relative pose: finite, one per scan.
    assert slam.scan_poses.shape == (len(racks.truth_world), 3)
    assert np.all(np.isfinite(slam.scan_poses))


def test_the_map_lies_on_the_world(racks: Drive) -> None:
    """The grid's occupied cells and the merged lines' end points lie on the world's surfaces
    (90 % within 10 cm), in the map frame moved to the world by the first true pose."""
    slam = optimise_run(racks.recorder)
    m = make_map(slam, racks.recorder)
    world = racks.world
    occ = to_map_frame(racks.first_world, m.grid.occupied_xy())
    assert occ.shape[0] > 200
    near = world.clearance(occ) <= 0.10  # type: ignore[attr-defined]
    assert near.mean() >= 0.9
    ends = to_map_frame(racks.first_world, m.lines.reshape(-1, 2))
    # The aisle is rack uprights: few straight walls. Which of the uprights' 1 m sides are
    # merged into map lines is a matter of sampling (seeds 0, 1, 2: 3, 0 and 1 lines with the
    # lagging deskew, 2, 0 and 1 now), so only that there are some, all on the world.
    assert len(m.lines) >= 1
    assert (world.clearance(ends) <= 0.10).mean() >= 0.9  # type: ignore[attr-defined]
    assert int((m.grid.cells == OCCUPIED).sum()) == occ.shape[0]
    assert len(m.keyframes) == len(slam.keyframes) == len(m.keyframe_points)
    assert np.all(np.linalg.eigvalsh(m.line_cov) > 0)
    assert math.isfinite(float(m.corners.sum()))
