"""Localisation in a map on the simulator, scored against exact truth.

The map is the default warehouse's static geometry (no people); the drives are other routes
through it with people walking: `warehouse-turns` (spins, aisles, U-turns) and `people`
(the staging area with three people crossing ahead). Targets (issue 10): in the hall, mean
≤ 2 cm, p99 ≤ 8 cm, rotation mean ≤ 0.15°, with an initial pose and without one (global
localisation, judged after its first 3 s).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from daemon.benchmarks.localise_bench import (
    JUDGE_AFTER_S,
    accuracy,
    errors,
    localise,
    scenario_run,
    warehouse_map,
)
from drivers.sim.scenarios import make_scenario
from drivers.sim.trajectory import ConstantTwist
from drivers.sim.world import default_warehouse
from estimator.mapping.localiser import (
    ACCEPTED,
    LOCALIZED,
    LOST,
    REFUSED,
    RELOCALIZING,
    Localiser,
    MapReference,
)
from estimator.mapping.map_index import COL_NX, COL_NY, COL_RHO, COL_W, MapIndex
from estimator.mapping.model import Map, OccupancyGrid
from estimator.mapping.segments_map import from_segments, grid_only
from estimator.scan import Scan
from estimator.types import Pose2, PoseEstimate


@pytest.fixture(scope="module")
def vector() -> MapReference:
    return MapReference(warehouse_map(0))


@pytest.fixture(scope="module")
def grid() -> MapReference:
    return MapReference(grid_only(warehouse_map(0)))


def test_the_index_gives_each_point_its_line() -> None:
    """A point near a map line looks up that line (zero residual on it); a point far from
    everything looks up nothing."""
    index = MapIndex.build(from_segments([[0.0, 0.0, 4.0, 0.0], [4.0, 0.0, 4.0, 3.0]]))
    pts = np.array([[1.0, 0.02], [2.5, -0.1], [3.95, 1.5], [2.0, 2.0]])
    row = index.lookup(pts)
    r = row[COL_NX] * pts[:, 0] + row[COL_NY] * pts[:, 1] - row[COL_RHO]
    assert np.abs(r[:3]) == pytest.approx([0.02, 0.1, 0.05], abs=1e-9)
    assert row[COL_W, :3].tolist() == [1.0, 1.0, 1.0]
    assert row[COL_W, 3] == 0.0


@pytest.mark.parametrize("initial", [True, False], ids=["initial-pose", "global"])
def test_turns_and_aisles_within_the_targets(vector: MapReference, initial: bool) -> None:
    """The 360° spin, aisle 1 at 1.5 m/s and the first U-turn: with the true first pose as
    the hint, and with none (judged after 3 s)."""
    run = scenario_run(make_scenario("warehouse-turns"), vector, initial=initial, duration_s=25.0)
    figures = accuracy(run, 0.0 if initial else JUDGE_AFTER_S)
    print(figures)
    assert figures["trans_mean_m"] <= 0.02
    assert figures["trans_p99_m"] <= 0.08
    assert figures["rot_mean_deg"] <= 0.15
    assert figures["localized_share"] >= 0.95
    assert figures["wrong_locks"] == 0


def test_global_localisation_among_people(vector: MapReference) -> None:
    """Another route (the staging area) with people crossing: found without a pose within
    a second, then within the targets."""
    run = scenario_run(make_scenario("people"), vector, initial=False, duration_s=15.0)
    first = next(k for k, s in enumerate(run.states) if s == LOCALIZED)
    assert run.stamps_s[first] <= 1.0
    figures = accuracy(run, JUDGE_AFTER_S)
    print(figures)
    assert figures["trans_mean_m"] <= 0.02 and figures["trans_p99_m"] <= 0.08
    assert figures["rot_mean_deg"] <= 0.15
    assert figures["wrong_locks"] == 0


def test_a_grid_only_map_localises_too(grid: MapReference) -> None:
    """A map_server map (occupancy only, 5 cm cells): global localisation and tracking
    against the occupied cells' normals, within a few centimetres (the raster's own)."""
    run = scenario_run(make_scenario("warehouse-turns"), grid, initial=False, duration_s=15.0)
    figures = accuracy(run, JUDGE_AFTER_S)
    print(figures)
    assert figures["localized_share"] >= 0.95
    assert figures["trans_mean_m"] <= 0.03 and figures["trans_p99_m"] <= 0.08
    assert figures["rot_mean_deg"] <= 0.15
    assert figures["wrong_locks"] == 0


def test_a_wrong_hint_is_refused(vector: MapReference) -> None:
    """Localized in aisle 1, then told the robot is 10 m away: the hint is checked against
    the scans, refused, and tracking goes on where the robot really is."""
    scenario = make_scenario("warehouse-turns")
    wrong = Pose2(20.0, 3.0, 0.0)  # the staging area, free space, far from the robot
    run = localise(
        scenario.world,
        scenario.motion,
        vector,
        4.0,
        initial=None,
        wheels=scenario.motion,
        hint_at=(2.0, wrong),
    )
    assert REFUSED in run.hints and ACCEPTED not in run.hints
    trans, _ = errors(run)
    late = run.stamps_s >= 1.0
    assert all(s == LOCALIZED for s in np.array(run.states)[late])
    assert trans[late].max() <= 0.05


def test_a_wrong_initial_pose_is_not_believed(vector: MapReference) -> None:
    """Started with a wrong pose: never `localized` there; found where it really is."""
    world = default_warehouse(0)
    motion = ConstantTwist(Pose2(18.0, 9.1, 0.0), vx_mps=0.5)  # along aisle 1
    run = localise(world, motion, vector, 3.0, initial=Pose2(18.0, 2.5, 0.0))
    trans, _ = errors(run)
    localized = np.array([s == LOCALIZED for s in run.states])
    assert not np.any(localized & (trans > 0.5))
    assert localized[-10:].all() and trans[-10:].max() <= 0.05


def test_bad_scans_give_no_nan_and_no_lock(vector: MapReference) -> None:
    """Scans with no valid point, NaN ranges, NaN odometry: no exception, no NaN, and never
    `localized` on nothing."""
    loc = Localiser(vector, initial=Pose2(5.5, 9.1, 0.0))
    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    bad = [
        Scan.from_ranges(0, angles, np.full(360, np.nan)),
        Scan(1, angles, np.full(360, np.inf), np.ones(360, bool)),
        Scan.from_ranges(2, angles, np.zeros(360)),
    ]
    for k, scan in enumerate(bad):
        out = loc.update(scan, PoseEstimate(k, Pose2(math.nan, 0.0, 0.0)))
        values = (out.pose.x_m, out.pose.y_m, out.pose.theta_rad, out.confidence)
        assert all(math.isfinite(v) for v in values)
        assert out.state in (RELOCALIZING, LOST)


def test_an_empty_map_is_lost_not_broken() -> None:
    """A map with no occupied cell: every scan leaves the localiser lost."""
    empty = Map(grid=OccupancyGrid(np.zeros((20, 20), np.int8), 0.05))
    loc = Localiser(empty)
    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    out = loc.update(Scan.from_ranges(0, angles, np.full(360, 3.0)), PoseEstimate(0, Pose2()))
    assert out.state == LOST and math.isfinite(out.pose.x_m)
