"""The paper mode (`estimator/paper.py`): each step of the published method against exact truth."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from estimator import make_estimator
from estimator.paper import (
    Lines,
    PaperEstimator,
    best_conditioned_pair,
    fit_lines,
    group_points,
    intersect_consecutive,
    match_nearest,
    motion_from_two_points,
)
from estimator.scan import FloatArray, Scan
from estimator.types import Pose2, PoseEstimate

Wall = tuple[tuple[float, float], tuple[float, float]]

# A skewed four-wall room (no wall parallel to another or to an axis), in the odom frame.
ROOM: list[Wall] = [
    ((-3.0, -2.0), (4.0, -2.5)),
    ((4.0, -2.5), (5.0, 3.0)),
    ((5.0, 3.0), (-2.0, 3.5)),
    ((-2.0, 3.5), (-3.0, -2.0)),
]


def ray_cast(
    walls: Sequence[Wall], laser: Pose2, n_beams: int = 360, fov_rad: float = 1.5 * math.pi
) -> Scan:
    """An exact scan of line-segment walls from `laser` (laser in odom), beams CCW from −fov/2."""
    angles = -fov_rad / 2 + fov_rad / n_beams * np.arange(n_beams)
    world = angles + laser.theta_rad
    ux, uy = np.cos(world), np.sin(world)
    ranges = np.full(n_beams, np.inf)
    for (ax, ay), (bx, by) in walls:
        ex, ey = bx - ax, by - ay
        # Solve laser + t·u = a + s·e for the range t and the wall parameter s.
        det = ux * (-ey) + uy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((ax - laser.x_m) * (-ey) + (ay - laser.y_m) * ex) / det
            s = (ux * (ay - laser.y_m) - uy * (ax - laser.x_m)) / det
        hit = (det != 0) & (t > 0) & (s >= 0) & (s <= 1)
        ranges = np.where(hit & (t < ranges), t, ranges)
    return Scan.from_ranges(0, angles, ranges)


def polyline(vertices: FloatArray, points_per_side: int) -> tuple[FloatArray, list[int]]:
    """Points along a polyline, each vertex the last point of its side; and the side lengths."""
    chunks = [vertices[:1]]
    for v0, v1 in itertools.pairwise(vertices):
        s = np.arange(1, points_per_side + 1)[:, None] / points_per_side
        chunks.append(v0 + s * (v1 - v0))
    # The first vertex belongs to the first side.
    sizes = [points_per_side + 1] + [points_per_side] * (len(vertices) - 2)
    return np.vstack(chunks), sizes


def fit_reference(x: Sequence[float], y: Sequence[float]) -> tuple[float, float]:
    """Eqs. 3 and 4 written out as loops, the denominator n·Σx² − (Σx)² as it must read."""
    n = len(x)
    sum_x = sum_y = sum_xx = sum_xy = 0.0
    for xi, yi in zip(x, y, strict=True):
        sum_x += xi
        sum_y += yi
        sum_xx += xi * xi
        sum_xy += xi * yi
    b = (n * sum_xy - sum_y * sum_x) / (n * sum_xx - sum_x**2)
    a = (sum_y - b * sum_x) / n
    return a, b


# --- eq. 1: grouping -------------------------------------------------------------------------


def test_grouping_splits_exactly_at_each_direction_change() -> None:
    """A polyline turning by 90°, 60° and 120° gives one group per side, split at the vertices."""
    headings = np.radians([20.0, 110.0, 170.0, 290.0])
    steps = 2.0 * np.column_stack((np.cos(headings), np.sin(headings)))
    first = np.array([[1.0, -2.0]])
    vertices = np.vstack((first, first + np.cumsum(steps, axis=0)))
    xy, sizes = polyline(vertices, 12)
    labels = group_points(xy, math.radians(45.0))
    assert np.bincount(labels).tolist() == sizes


@given(angle_rad=st.floats(-math.pi, math.pi), spacing_m=st.floats(0.001, 0.5))
def test_straight_run_of_any_direction_is_one_group(angle_rad: float, spacing_m: float) -> None:
    """Collinear points form a single group whatever their direction, horizontal (Δy = 0) too."""
    s = spacing_m * np.arange(50)[:, None]
    xy = np.array([0.5, -1.0]) + s * np.array([math.cos(angle_rad), math.sin(angle_rad)])
    assert np.all(group_points(xy, math.radians(10.0)) == 0)


def test_horizontal_and_vertical_runs_split_without_nan() -> None:
    """A run along y = const then along x = const (Δy = 0, then Δx = 0) splits at the corner."""
    horizontal = np.column_stack((np.linspace(-2.0, 2.0, 20), np.full(20, 1.0)))
    vertical = np.column_stack((np.full(20, 2.0), np.linspace(1.2, 5.0, 20)))
    labels = group_points(np.vstack((horizontal, vertical)), math.radians(30.0))
    assert labels.tolist() == [0] * 20 + [1] * 20


def test_repeated_points_and_tiny_inputs_do_not_split() -> None:
    """Zero-length steps have no direction; empty and one-point inputs give trivial labels."""
    xy = np.array([[1.0, 1.0], [1.0, 1.0], [1.1, 1.0], [1.1, 1.0], [1.2, 1.0]])
    assert group_points(xy, 0.1).tolist() == [0] * 5
    assert group_points(np.zeros((0, 2)), 0.1).shape == (0,)
    assert group_points(np.ones((1, 2)), 0.1).tolist() == [0]


# --- eqs. 2–4: least-squares lines ------------------------------------------------------------


@settings(max_examples=60)
@given(
    data=st.lists(
        st.tuples(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0)), min_size=3, max_size=40
    ),
)
def test_line_fit_matches_loop_reference_and_polyfit(data: list[tuple[float, float]]) -> None:
    """On random points the vectorised eqs. 3–4 equal a loop reference and numpy.polyfit."""
    xy = np.array(data)
    x, y = xy[:, 0], xy[:, 1]
    if np.var(x) < 1e-3:  # polyfit is ill-posed there; the vertical case has its own test
        return
    lines = fit_lines(xy, np.zeros(len(xy), dtype=np.intp), 3, 1e-12)
    a_ref, b_ref = fit_reference(x.tolist(), y.tolist())
    b_np, a_np = np.polyfit(x, y, 1)
    assert lines.a.shape == (1,)
    assert lines.b[0] == pytest.approx(b_ref, rel=1e-7, abs=1e-7)
    assert lines.a[0] == pytest.approx(a_ref, rel=1e-7, abs=1e-6)
    assert lines.b[0] == pytest.approx(b_np, rel=1e-7, abs=1e-7)
    assert lines.a[0] == pytest.approx(a_np, rel=1e-7, abs=1e-6)


def test_each_group_gets_its_own_line_and_small_groups_none() -> None:
    """Three groups fit three exact lines; a group under the minimum size is left out."""
    x = np.linspace(0.0, 1.0, 6)
    xy = np.vstack(
        (
            np.column_stack((x, 1.0 + 2.0 * x)),
            np.column_stack((x[:3], np.zeros(3))),  # too small
            np.column_stack((x + 2, -0.5 * (x + 2))),
        )
    )
    labels = np.repeat([0, 1, 2], [6, 3, 6])
    lines = fit_lines(xy, labels, 5, 1e-12)
    np.testing.assert_allclose(lines.a, [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(lines.b, [2.0, -0.5], atol=1e-12)
    assert lines.vertical_skipped == 0


def test_vertical_group_is_skipped_and_counted() -> None:
    """A group on x = const has no line y = a + b·x: it is counted, and nothing is inf or NaN."""
    vertical = np.column_stack((np.full(10, 1.5), np.linspace(-1.0, 1.0, 10)))
    sloped = np.column_stack((np.linspace(2.0, 3.0, 10), np.linspace(2.0, 3.0, 10)))
    lines = fit_lines(np.vstack((vertical, sloped)), np.repeat([0, 1], 10), 5, 1e-12)
    assert lines.vertical_skipped == 1
    assert lines.b.tolist() == pytest.approx([1.0])
    assert np.isfinite(lines.a).all() and np.isfinite(lines.b).all()


# --- eq. 8: intersections ---------------------------------------------------------------------


@given(
    corner=st.tuples(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0)),
    slopes=st.tuples(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0)),
)
def test_intersection_of_two_lines_is_their_corner(
    corner: tuple[float, float], slopes: tuple[float, float]
) -> None:
    """Two lines through a known point meet there (eq. 8), unless their slopes are equal."""
    (cx, cy), (b0, b1) = corner, slopes
    lines = Lines(np.array([cy - b0 * cx, cy - b1 * cx]), np.array([b0, b1]), 0)
    points, angles = intersect_consecutive(lines)
    if abs(b1 - b0) < 1e-3:
        return  # the corner is ill-conditioned there; exact equality is tested below
    scale = 1.0 + max(abs(b0), abs(b1))
    assert points.shape == (1, 2)
    assert points[0, 0] == pytest.approx(cx, abs=1e-9 * scale**2)
    assert points[0, 1] == pytest.approx(cy, abs=1e-9 * scale**3)
    expected = abs(math.atan(b1) - math.atan(b0))
    assert angles[0] == pytest.approx(min(expected, math.pi - expected), abs=1e-9)


def test_parallel_lines_do_not_intersect() -> None:
    """b_i = b_{i−1}: no point; the other consecutive pair still meets; one line gives none."""
    lines = Lines(np.array([0.0, 1.0, 3.0]), np.array([0.5, 0.5, -1.0]), 0)
    points, _ = intersect_consecutive(lines)
    np.testing.assert_allclose(points, [[4.0 / 3.0, 1.0 + 0.5 * 4.0 / 3.0]])
    assert intersect_consecutive(Lines(np.ones(1), np.ones(1), 0))[0].shape == (0, 2)


# --- matching ---------------------------------------------------------------------------------


def test_matching_is_one_to_one_nearest_within_the_gate() -> None:
    """Each point takes its nearest partner once, closest pairs first; far points stay unmatched."""
    previous = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 5.0]])
    current = np.array([[1.05, 0.0], [0.02, 0.0], [0.9, 0.0], [9.0, 9.0]])
    pairs = match_nearest(previous, current, gate_m=0.3)
    assert sorted(map(tuple, pairs.tolist())) == [(0, 1), (1, 0)]
    assert match_nearest(previous, np.zeros((0, 2)), 0.3).shape == (0, 2)


# --- eqs. 9–15: motion from two points --------------------------------------------------------


def paper_motion(p: FloatArray, dtheta: float, d: tuple[float, float]) -> FloatArray:
    """The paper's model of a point's displacement: Δθ·l ⟂ to the radius plus a common Δd."""
    moved: FloatArray = p + dtheta * np.array([-p[1], p[0]]) + np.array(d)
    return moved


@given(
    pi=st.tuples(st.floats(-8.0, 8.0), st.floats(-8.0, 8.0)),
    pj=st.tuples(st.floats(-8.0, 8.0), st.floats(-8.0, 8.0)),
    dtheta=st.floats(-0.2, 0.2),
    d=st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)),
)
def test_two_point_solution_is_exact_for_the_papers_model(
    pi: tuple[float, float],
    pj: tuple[float, float],
    dtheta: float,
    d: tuple[float, float],
) -> None:
    """Points displaced as eqs. 9–12 model it give back Δθ and Δd exactly, by either component."""
    a, b = np.array(pi), np.array(pj)
    for use_y, gap in ((False, abs(a[1] - b[1])), (True, abs(a[0] - b[0]))):
        if gap < 0.1:
            continue  # that component's denominator vanishes
        motion = motion_from_two_points(
            pi, tuple(paper_motion(a, dtheta, d)), pj, tuple(paper_motion(b, dtheta, d)), use_y
        )
        assert motion is not None
        assert motion.dtheta_rad == pytest.approx(dtheta, abs=1e-9)
        assert (motion.dx_m, motion.dy_m) == pytest.approx(d, abs=1e-8)


@pytest.mark.parametrize("dtheta", [1e-4, 0.01, 0.05])
def test_two_point_solution_of_a_rigid_motion_is_first_order(dtheta: float) -> None:
    """A true rotation + translation is recovered up to the paper's own O(Δθ²) linearisation."""
    c, s = math.cos(dtheta), math.sin(dtheta)
    d = (0.12, -0.07)
    pi, pj = np.array([2.0, -1.5]), np.array([-0.5, 3.0])
    move = np.array([[c, -s], [s, c]])
    motion = motion_from_two_points(
        tuple(pi), tuple(move @ pi + d), tuple(pj), tuple(move @ pj + d)
    )
    assert motion is not None
    bound = 5.0 * dtheta**2  # |radius| ≤ 3.1 m here, and the error is ~l·Δθ²/2
    assert motion.dtheta_rad == pytest.approx(dtheta, abs=bound)
    assert (motion.dx_m, motion.dy_m) == pytest.approx(d, abs=bound)


def test_coincident_points_have_no_solution_and_the_widest_gap_is_picked() -> None:
    """Coincident points give no motion and no pair; otherwise the largest denominator wins."""
    p = (1.0, 2.0)
    assert motion_from_two_points(p, p, p, p) is None
    assert best_conditioned_pair(np.array([[1.0, 2.0], [1.0, 2.0]])) is None
    pair = best_conditioned_pair(np.array([[0.0, 0.0], [1.0, 0.1], [5.0, 0.2]]))
    assert pair is not None
    i, j, use_y = pair
    assert {i, j} == {0, 2} and use_y  # the x gap (5 m) beats every y gap: eq. 15's y twin


# --- the whole estimator on ray-cast scenes ---------------------------------------------------


@pytest.mark.parametrize(
    "step",
    [Pose2(0.05, 0.01, 0.02), Pose2(0.0, 0.0, 0.04), Pose2(0.1, 0.0, 0.0), Pose2(-0.03, 0.06, 0.0)],
)
def test_one_step_in_a_room_is_recovered(step: Pose2) -> None:
    """Between two exact scans of a room, the laser's motion comes out within the linearisation."""
    start = Pose2(0.1, 0.2, 0.3)
    estimator = PaperEstimator()
    first = estimator.update(ray_cast(ROOM, start))
    assert not first.updated and first.corners_seen >= 2
    estimate = estimator.update(ray_cast(ROOM, start.compose(step)))
    assert estimate.updated and estimate.corners_matched >= 2
    assert estimate.pose.x_m == pytest.approx(step.x_m, abs=0.01)
    assert estimate.pose.y_m == pytest.approx(step.y_m, abs=0.01)
    assert estimate.pose.theta_rad == pytest.approx(step.theta_rad, abs=math.radians(0.25))
    assert estimate.residual_m < 0.01
    assert estimate.compute_s > 0.0
    assert np.all(np.linalg.eigvalsh(estimate.covariance) > 0)


def test_increments_compose_into_the_trajectory() -> None:
    """Ten steps of a turning drive end where the laser is, in the frame of the first scan."""
    step = Pose2(0.04, 0.0, 0.015)
    start = Pose2(-0.5, 0.0, 0.1)
    estimator = PaperEstimator()
    truth = start
    estimator.update(ray_cast(ROOM, truth))
    for _ in range(10):
        truth = truth.compose(step)
        estimate = estimator.update(ray_cast(ROOM, truth))
        assert estimate.updated
    expected = start.between(truth)
    assert estimate.pose.x_m == pytest.approx(expected.x_m, abs=0.03)
    assert estimate.pose.y_m == pytest.approx(expected.y_m, abs=0.03)
    assert estimate.pose.theta_rad == pytest.approx(expected.theta_rad, abs=math.radians(0.5))


def test_reset_continues_from_the_given_pose() -> None:
    """After reset the next scan only sets the reference; the one after moves on from the pose."""
    estimator = PaperEstimator()
    estimator.update(ray_cast(ROOM, Pose2()))
    origin = Pose2(10.0, -2.0, 1.0)
    estimator.reset(origin)
    assert estimator.update(ray_cast(ROOM, Pose2())).pose == origin
    moved = estimator.update(ray_cast(ROOM, Pose2(0.05, 0.0, 0.0)))
    assert moved.updated
    expected = origin.compose(Pose2(0.05, 0.0, 0.0))
    assert (moved.pose.x_m, moved.pose.y_m) == pytest.approx((expected.x_m, expected.y_m), abs=0.01)


def test_make_estimator_builds_the_paper_mode() -> None:
    """`make_estimator("paper")` is this class."""
    assert isinstance(make_estimator("paper"), PaperEstimator)


# --- bad input --------------------------------------------------------------------------------


def vertical_wall_scan() -> Scan:
    """A wall exactly along x = 2 m in the laser frame (every group on it is vertical)."""
    angles = np.linspace(-1.0, 1.0, 181)
    return Scan.from_ranges(0, angles, 2.0 / np.cos(angles))


BAD_SCANS = {
    "empty": Scan.from_ranges(0, np.zeros(0), np.zeros(0)),
    "all nan": Scan.from_ranges(0, np.linspace(-1, 1, 90), np.full(90, np.nan)),
    "all inf": Scan.from_ranges(0, np.linspace(-1, 1, 90), np.full(90, np.inf)),
    "all zero": Scan.from_ranges(0, np.linspace(-1, 1, 90), np.zeros(90)),
    "max range": Scan.from_ranges(0, np.linspace(-1, 1, 90), np.full(90, 30.0)),
    "all one point": Scan.from_ranges(0, np.zeros(90), np.full(90, 2.0)),
    "one point": Scan.from_ranges(0, np.zeros(1), np.ones(1)),
    "valid but nan": Scan(0, np.linspace(-1, 1, 90), np.full(90, np.nan), np.ones(90, bool)),
    "shape mismatch": Scan(0, np.zeros(5), np.ones(4), np.ones(3, bool)),
    "vertical wall": vertical_wall_scan(),
}


def assert_finite(estimate: PoseEstimate) -> None:
    assert estimate.pose.is_finite()
    assert np.isfinite(estimate.covariance).all()
    assert all(math.isfinite(v) for v in estimate.velocity)
    assert math.isfinite(estimate.residual_m) and math.isfinite(estimate.compute_s)
    for corner in estimate.corners:
        assert math.isfinite(corner.x_m) and math.isfinite(corner.y_m)
        assert math.isfinite(corner.angle_rad)


@pytest.mark.parametrize("name", sorted(BAD_SCANS))
def test_bad_scan_is_not_used_and_all_numbers_stay_finite(name: str) -> None:
    """An unusable scan, after a good one, leaves the pose as it was with a large covariance."""
    estimator = PaperEstimator()
    estimator.update(ray_cast(ROOM, Pose2()))
    estimate = estimator.update(BAD_SCANS[name])
    assert not estimate.updated and estimate.degenerate
    assert estimate.pose == Pose2()
    assert estimate.covariance[0, 0] >= 1.0 and estimate.covariance[2, 2] >= 1.0
    assert_finite(estimate)


def test_vertical_wall_is_counted_and_a_good_scan_recovers() -> None:
    """Vertical groups are counted as skipped; after a bad scan good ones are used again."""
    estimator = PaperEstimator()
    estimator.update(vertical_wall_scan())
    assert estimator.vertical_skipped >= 1
    estimator.update(ray_cast(ROOM, Pose2()))
    assert estimator.update(ray_cast(ROOM, Pose2(0.02, 0.0, 0.0))).updated


FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(0.0, 5.0),
    st.sampled_from([0.0, 1.0, 1e-300, 1e300]),
)


@settings(max_examples=40, deadline=None)
@given(
    ranges=st.lists(FLOATS, max_size=120),
    angles=st.one_of(st.none(), st.lists(FLOATS, min_size=120, max_size=120)),
)
def test_garbage_ranges_never_raise_nor_give_nan(
    ranges: list[float], angles: list[float] | None
) -> None:
    """Any ranges and angles, NaN, inf, huge and tiny included, give finite output."""
    estimator = PaperEstimator()
    bearings = np.linspace(-2.0, 2.0, len(ranges)) if angles is None else angles[: len(ranges)]
    for _ in range(2):
        scan = Scan.from_ranges(0, bearings, np.array(ranges, dtype=float))
        assert_finite(estimator.update(scan))


# --- a real log -------------------------------------------------------------------------------


@pytest.mark.data
def test_real_log_excerpt_runs_and_stays_finite(carmen_dir: Path) -> None:
    """On 600 Intel scans (standing still at first) poses stay finite and over 40 % are used."""
    from drivers.carmen import iter_log

    estimator = make_estimator("paper")
    used = 0
    for k, item in enumerate(iter_log(carmen_dir / "intel" / "intel.clf.gz")):
        if k == 600:
            break
        estimate = estimator.update(item.scan)
        assert_finite(estimate)
        used += estimate.updated
    assert used > 0.4 * 600
