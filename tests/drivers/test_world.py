"""World geometry and ray casting (drivers/sim/world.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.sim.world import Mover, World, cast_segments_dense, default_warehouse

WALL_X5 = [[5.0, -100.0, 5.0, 100.0]]  # a long wall along x = 5


class TestCastAgainstHandGeometry:
    def test_ray_into_wall_at_known_distance(self) -> None:
        """A ray hits a wall at the perpendicular distance, or that over cos(angle) when slanted."""
        world = World(np.array(WALL_X5))
        angles = np.array([0.0, math.pi / 3, -math.pi / 4])
        ranges = world.cast(np.array([1.0, 0.0]), angles, max_range_m=30.0)
        np.testing.assert_allclose(ranges, [4.0, 8.0, 4.0 * math.sqrt(2.0)], rtol=0, atol=1e-12)

    def test_parallel_and_backward_rays_miss(self) -> None:
        """Rays parallel to the only segment, along it, or pointing away from it return inf."""
        world = World(np.array([[0.0, 0.0, 10.0, 0.0]]))
        origins = np.array([[-1.0, 1.0], [-1.0, 0.0], [5.0, 1.0]])
        ranges = world.cast(origins, np.array([0.0, math.pi, math.pi / 2]), max_range_m=30.0)
        assert np.all(np.isinf(ranges))

    def test_nearest_of_two_hits_in_any_order(self) -> None:
        """Of two walls on a ray, the nearer one counts, whatever their order in the scene."""
        near, far = [3.0, -5.0, 3.0, 5.0], [7.0, -5.0, 7.0, 5.0]
        for segments in ([near, far], [far, near]):
            ranges = World(np.array(segments)).cast(np.array([1.0, 0.0]), np.zeros(1), 30.0)
            assert ranges[0] == pytest.approx(2.0, abs=1e-12)

    def test_max_range_and_segment_ends(self) -> None:
        """Hits beyond max range are inf; a ray through a segment's end point hits it."""
        world = World(np.array([[5.0, 0.0, 5.0, 1.0]]))
        assert np.isinf(world.cast(np.zeros(2), np.zeros(1), max_range_m=4.9)[0])
        end_angle = math.atan2(1.0, 5.0)
        hit = world.cast(np.zeros(2), np.array([end_angle]), max_range_m=30.0)[0]
        assert hit == pytest.approx(math.hypot(5.0, 1.0), abs=1e-9)

    def test_circle_hit_distance(self) -> None:
        """A ray offset by b from a circle's centre is hit at d − √(r² − b²); past r, missed."""
        world = World(np.zeros((0, 4)), circles=np.array([[10.0, 0.0, 1.0]]))
        origins = np.array([[0.0, 0.0], [0.0, 0.5], [0.0, 1.5]])
        ranges = world.cast(origins, np.zeros(3), max_range_m=30.0)
        expected_offset = 10.0 - math.sqrt(1.0 - 0.5**2)
        np.testing.assert_allclose(ranges[:2], [9.0, expected_offset], atol=1e-12)
        assert np.isinf(ranges[2])

    def test_movers_are_positioned_by_time(self) -> None:
        """A person walking across a ray blocks it only while on it; per-ray times are honoured."""
        person = Mover((3.0, -4.0), (3.0, 4.0), period_s=10.0, radius_m=0.2)
        world = World(np.array(WALL_X5), movers=(person,))
        # At t = 0 the person is at (3, −4), at t = 2.5 s in the middle of the walk, on the ray.
        times = np.array([0.0, 2.5])
        ranges = world.cast(np.zeros(2), np.zeros(2), 30.0, t_s=times)
        np.testing.assert_allclose(ranges, [5.0, 2.8], atol=1e-12)
        assert world.without_movers().cast(np.zeros(2), np.zeros(1), 30.0, t_s=2.5)[0] == 5.0
        np.testing.assert_allclose(world.mover_centres(2.5), [[3.0, 0.0]], atol=1e-12)

    def test_bad_input_is_rejected(self) -> None:
        """NaN rays, a non-positive max range and degenerate segments raise ValueError."""
        world = World(np.array(WALL_X5))
        with pytest.raises(ValueError):
            world.cast(np.zeros(2), np.array([math.nan]), 30.0)
        with pytest.raises(ValueError):
            world.cast(np.zeros(2), np.zeros(1), 0.0)
        with pytest.raises(ValueError):
            World(np.array([[1.0, 1.0, 1.0, 1.0]]))


class TestCulledCastMatchesDense:
    @pytest.mark.parametrize("seed", range(8))
    def test_random_scenes_and_origin_clusters(self, seed: int) -> None:
        """The angle-culled caster finds exactly what intersecting every ray with every segment
        finds, including segments closer than the spread of the origins."""
        rng = np.random.default_rng(seed)
        starts = rng.uniform(-10, 10, (300, 2))
        ends = starts + rng.normal(0, 2.0, (300, 2))
        segments = np.hstack((starts, ends))
        n = 720
        spread = [0.0, 0.05, 0.5, 3.0][seed % 4]
        centre = rng.uniform(-3, 3, 2)
        origins = centre + rng.normal(0, spread, (n, 2)) if spread else np.tile(centre, (n, 1))
        angles = rng.uniform(-4 * math.pi, 4 * math.pi, n)  # any range of angles, unwrapped
        max_range = float(rng.uniform(3.0, 25.0))
        culled = World(segments).cast(origins, angles, max_range)
        dirs = np.column_stack((np.cos(angles), np.sin(angles)))
        dense = cast_segments_dense(origins, dirs, segments)
        dense[dense > max_range] = np.inf
        assert np.isfinite(dense).sum() > n // 10  # the scene is not trivially empty
        np.testing.assert_allclose(culled, dense, rtol=0, atol=1e-9)

    def test_split_casts_agree(self, monkeypatch: pytest.MonkeyPatch) -> None:
        """A cast too big for one batch of pairs is split by rays and still finds every hit."""
        import drivers.sim.world as world_module

        rng = np.random.default_rng(11)
        starts = rng.uniform(-10, 10, (200, 2))
        segments = np.hstack((starts, starts + rng.normal(0, 2.0, (200, 2))))
        origins = rng.uniform(-8, 8, (301, 2))
        angles = rng.uniform(-math.pi, math.pi, 301)
        whole = World(segments).cast(origins, angles, 30.0)
        monkeypatch.setattr(world_module, "_MAX_PAIRS", 64)
        split = World(segments).cast(origins, angles, 30.0)
        np.testing.assert_array_equal(split, whole)
        dirs = np.column_stack((np.cos(angles), np.sin(angles)))
        np.testing.assert_allclose(split, cast_segments_dense(origins, dirs, segments), atol=1e-9)


class TestDefaultWarehouse:
    def test_size_and_detail(self) -> None:
        """A 40 m × 25 m hall (dock recesses below y = 0), with hundreds of segments and people."""
        world = default_warehouse()
        x0, y0, x1, y1 = world.bounds()
        assert (x0, x1, y1) == (0.0, 40.0, 25.0)
        assert -2.0 < y0 < 0.0
        assert len(world.segments) > 300
        assert len(world.movers) >= 3

    def test_seed_changes_pallets_not_structure(self) -> None:
        """Seeds differ in the pallets but are reproducible; the walls and uprights stay."""
        a, b = default_warehouse(0), default_warehouse(1)
        assert a.segments.shape != b.segments.shape or not np.array_equal(a.segments, b.segments)
        np.testing.assert_array_equal(a.segments, default_warehouse(0).segments)
        np.testing.assert_array_equal(a.segments[:20], b.segments[:20])  # outer walls first

    def test_aisle_view_sees_rack_face_and_gaps(self) -> None:
        """From aisle 1's centre the rack side 1.5 m north shows pallet faces and uprights at
        1.5–1.6 m, and empty slots or gaps let some beams go deeper into the rack."""
        world = default_warehouse().without_movers()
        xs = np.linspace(8.0, 28.0, 400)
        origins = np.column_stack((xs, np.full_like(xs, 9.1)))
        ranges = world.cast(origins, np.full(len(xs), math.pi / 2), 30.0)
        assert np.all(np.isfinite(ranges))
        at_face = (ranges > 1.45) & (ranges < 1.6)
        assert at_face.mean() > 0.6
        assert (ranges > 1.7).sum() > 5

    def test_people_stay_clear_of_geometry(self) -> None:
        """The people walk at most 1.4 m/s and never overlap a wall, rack or pillar."""
        world = default_warehouse()
        t = np.linspace(0.0, 120.0, 600)  # every 0.2 s: under 0.25 m of walking
        for k, mover in enumerate(world.movers):
            centres = world.mover_centres(t)[:, k, :]
            assert world.clearance(centres).min() > mover.radius_m + 0.2
            speed = np.hypot(*np.diff(centres, axis=0).T) / np.diff(t)
            assert 0.5 < speed.max() < 1.4
