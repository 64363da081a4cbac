"""Global localisation and kidnap recovery on the simulator: candidates from corner pairs and
from the correlative search, verified over several scans; no wrong lock, ever."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.benchmarks.localise_bench import (
    RECOVER_WITHIN_S,
    kidnap_trial,
    localise,
    warehouse_map,
)
from drivers.sim.sensor import SENSORS
from drivers.sim.simulator import Simulator
from drivers.sim.trajectory import ConstantTwist
from drivers.sim.world import corridor_world, default_warehouse, rack_aisle_world
from estimator.features import extract
from estimator.mapping.localiser import LOCALIZED, MapReference
from estimator.mapping.map_index import MapIndex
from estimator.mapping.relocalise import (
    CornerHash,
    OrientedCorners,
    RelocaliseParams,
)
from estimator.mapping.relocalise_search import FieldSearch
from estimator.mapping.segments_map import from_segments
from estimator.params import RobustParams
from estimator.types import Pose2


@pytest.fixture(scope="module")
def warehouse() -> MapReference:
    return MapReference(warehouse_map(0))


@pytest.mark.slow
def test_kidnapped_robots_are_found_again(warehouse: MapReference) -> None:
    """Carried 10 m to a random free place and heading while running: found again within
    2 s, never `localized` more than 0.5 m off (before, during or after). The benchmark runs
    100 of these; 5 here."""
    rng = np.random.default_rng(7)
    world = default_warehouse(0)
    results = [kidnap_trial(warehouse, world, rng, seed=k) for k in range(5)]
    print(results)
    assert all(r.wrong_locks == 0 for r in results)
    recovered = [r.recovered_s for r in results if r.recovered_s is not None]
    assert sum(1 for r in recovered if r <= RECOVER_WITHIN_S) >= 4


def test_a_bare_corridor_never_locks() -> None:
    """The middle of a 25 m corridor looks the same all along (and both ways): no
    hypothesis may win, whatever the scans."""
    world = corridor_world()
    reference = MapReference(from_segments(world.segments))
    motion = ConstantTwist(Pose2(12.5, 0.0, 0.3), omega_radps=0.2)
    run = localise(world, motion, reference, 3.0)
    assert LOCALIZED not in run.states


def test_identical_bays_without_pallets_never_lock() -> None:
    """Bare uprights every 2.7 m, no pallets: every bay is every other; standing deep in the
    aisle, no wrong lock (and no right one: there is none to be had)."""
    world = rack_aisle_world(n_bays=16, pallets=False)
    reference = MapReference(from_segments(world.segments))
    motion = ConstantTwist(Pose2(21.6, 0.0, 0.0), vx_mps=0.0)
    run = localise(world, motion, reference, 2.0)
    assert LOCALIZED not in run.states


def test_the_search_ranks_the_true_pose_first(warehouse: MapReference) -> None:
    """One scan in aisle 2, no prior: among the correlative search's candidates (registered
    to the map) the best-explaining one is the truth."""
    from estimator.mapping.localiser_fit import FitParams, fit_to_map

    world = default_warehouse(0)
    sim = Simulator(world, ConstantTwist(Pose2(15.0, 14.5, 2.0)), SENSORS["rplidar"])
    s = sim.scan(0)
    scan = s.to_scan()
    xy = scan.points_xy()
    prm = RobustParams()
    angles = scan.angles_rad[scan.valid]
    feats = extract(xy, angles, math.radians(1.0), prm.segments, prm.corners, prm.range_sigma_m)
    poses, _ = warehouse.search.candidates(xy, feats.lines.alpha_rad, feats.lines.length_m)
    fits = [fit_to_map(xy, warehouse.index, p, np.eye(3), FitParams()) for p in poses]
    best = max(fits, key=lambda f: f.inlier_share)
    assert math.hypot(best.x[0] - 15.0, best.x[1] - 14.5) < 0.05
    assert abs(math.remainder(best.x[2] - 2.0, math.tau)) < 0.01


def _constellation() -> OrientedCorners:
    rng = np.random.default_rng(3)
    xy = rng.uniform(0.0, 20.0, size=(40, 2))
    return OrientedCorners(xy, rng.uniform(-math.pi, math.pi, 40), rng.uniform(0.8, 2.4, 40))


def _hash_of(corners: OrientedCorners, prm: RelocaliseParams) -> CornerHash:
    h = CornerHash.build(from_segments([[0.0, 0.0, 1.0, 0.0]]), prm)  # structure only
    i, j = np.nonzero(~np.eye(len(corners), dtype=bool))
    d = corners.xy[j] - corners.xy[i]
    chord = np.hypot(d[:, 0], d[:, 1])
    keep = (chord >= prm.pair_min_m) & (chord <= prm.pair_max_m)
    i, j, d, chord = i[keep], j[keep], d[keep], chord[keep]
    phi = np.arctan2(d[:, 1], d[:, 0])
    order = np.argsort(chord)
    i, j, chord, phi = i[order], j[order], chord[order], phi[order]
    b = corners.bisector_rad

    def wrap(a: np.ndarray) -> np.ndarray:
        return np.remainder(a + math.pi, math.tau) - math.pi

    del h
    return CornerHash(corners, chord, i, j, wrap(b[i] - phi), wrap(b[j] - phi), phi)


@settings(max_examples=25, deadline=None)
@given(
    x=st.floats(-30.0, 30.0),
    y=st.floats(-30.0, 30.0),
    theta=st.floats(-math.pi, math.pi),
    seen=st.integers(3, 8),
)
def test_corner_pairs_vote_for_the_pose_that_moved_them(
    x: float, y: float, theta: float, seen: int
) -> None:
    """The descriptor is pose-invariant: a handful of the map's corners seen from any pose
    (moved into that laser frame, a few mm of noise) vote that pose into first place."""
    prm = RelocaliseParams()
    corners = _constellation()
    table = _hash_of(corners, prm)
    rng = np.random.default_rng(seen)
    pick = rng.choice(len(corners), size=seen, replace=False)
    c, s = math.cos(theta), math.sin(theta)
    rel = corners.xy[pick] - (x, y)
    local = np.column_stack((c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]))
    local += rng.normal(0.0, 0.003, local.shape)
    scan = OrientedCorners(local, corners.bisector_rad[pick] - theta, corners.opening_rad[pick])
    # Only pairs within the hashed chord lengths count: need two corners that close.
    i, j = np.triu_indices(seen, 1)
    chord = np.hypot(*(local[j] - local[i]).T)
    if not np.any((chord >= prm.pair_min_m) & (chord <= prm.pair_max_m)):
        return
    poses, _votes = table.candidates(scan, prm)
    assert len(poses) >= 1
    assert math.hypot(poses[0, 0] - x, poses[0, 1] - y) < 0.15
    assert abs(math.remainder(poses[0, 2] - theta, math.tau)) < 0.02


def test_map_corners_are_found_in_the_grid() -> None:
    """A room with an inner box: its virtual scans find the box's four convex corners and
    the room's concave ones, with their bisectors."""
    room = [[0, 0, 10, 0], [10, 0, 10, 8], [10, 8, 0, 8], [0, 8, 0, 0]]
    box = [[4, 3, 6, 3], [6, 3, 6, 5], [6, 5, 4, 5], [4, 5, 4, 3]]
    m = from_segments(room + box)
    h = CornerHash.build(m, RelocaliseParams(virtual_step_m=1.0))
    xy = h.corners.xy
    # Arms along the walls, away from the corner: their bisector.
    expected = [(4, 3, 0.25 * math.pi), (6, 5, -0.75 * math.pi), (0, 0, 0.25 * math.pi)]
    expected += [(10, 8, -0.75 * math.pi), (6, 3, 0.75 * math.pi)]
    for cx, cy, bis in expected:
        d = np.hypot(xy[:, 0] - cx, xy[:, 1] - cy)
        k = int(np.argmin(d))
        assert d[k] < 0.08
        assert abs(math.remainder(h.corners.bisector_rad[k] - bis, math.tau)) < math.radians(8)


def test_the_field_search_builds_for_any_index() -> None:
    """An index with nothing in it: the search has no candidate, and says so."""
    index = MapIndex.build(from_segments([[0.0, 0.0, 0.1, 0.0]]))
    search = FieldSearch.build(index)
    poses, scores = search.candidates(np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    assert poses.shape == (0, 3) and scores.shape == (0,)
