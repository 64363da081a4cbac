"""Segmentation and corners on synthetic scans: breaks, straight segments, the 360° seam."""

from __future__ import annotations

import math

import numpy as np
from synthetic_scenes import make_scan, polygon, room

from estimator.features import extract, refit
from estimator.params import RobustParams
from estimator.segments import break_before, is_ring
from estimator.types import Pose2

PARAMS = RobustParams()
_GROUPS = (PARAMS.segments, PARAMS.corners, PARAMS.range_sigma_m)


def features_of(scan):  # type: ignore[no-untyped-def]
    xy = scan.points_xy()
    angles = scan.angles_rad[scan.valid]
    return extract(xy, angles, float(np.mean(np.diff(scan.angles_rad))), *_GROUPS)


def test_square_room_gives_four_lines_and_four_corners_at_the_truth() -> None:
    """A square room seen from inside, all round: 4 walls, 4 corners at the true vertices."""
    walls = polygon((-3.0, -2.0), (4.0, -2.0), (4.0, 3.0), (-3.0, 3.0))
    pose = Pose2(0.3, 0.2, 0.4)
    scan = make_scan(walls, pose, n_beams=720, fov_rad=2 * math.pi, noise_m=0.005)
    feats = features_of(scan)
    assert len(feats.lines) == 4
    assert len(feats.corners) == 4
    truth = np.array([(-3.0, -2.0), (4.0, -2.0), (4.0, 3.0), (-3.0, 3.0)])
    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    world = feats.corners.xy @ np.array([[c, s], [-s, c]]) + [pose.x_m, pose.y_m]
    for corner in world:
        assert np.min(np.hypot(*(truth - corner).T)) < 0.02
    assert np.allclose(feats.corners.angle_rad, math.pi / 2, atol=math.radians(1.0))
    assert np.all(np.linalg.eigvalsh(feats.corners.cov) > 0)


def test_a_wall_across_the_seam_of_a_full_turn_is_one_line() -> None:
    """With 360° beams starting at 0°, the wall straight ahead is split by the seam in the
    raw order; the ring is rolled so that it comes out as one segment and its corners exist."""
    walls = polygon((-3.0, -2.0), (4.0, -2.0), (4.0, 3.0), (-3.0, 3.0))
    scan = make_scan(walls, Pose2(), n_beams=360, fov_rad=2 * math.pi, start_rad=0.0)
    assert is_ring(scan.angles_rad)
    feats = features_of(scan)
    assert len(feats.lines) == 4
    ahead = np.flatnonzero(np.abs(feats.lines.rho_m - 4.0) < 1e-6)
    assert ahead.size == 1
    assert len(feats.corners) == 4


def test_a_half_turn_scan_is_not_a_ring() -> None:
    """180° and 270° scans have no neighbouring first and last beams."""
    assert not is_ring(np.linspace(-math.pi / 2, math.pi / 2, 181))
    assert not is_ring(np.linspace(-0.75 * math.pi, 0.75 * math.pi, 1081))
    assert is_ring(np.linspace(0, 2 * math.pi, 400, endpoint=False))


def test_occluding_edges_break_and_make_no_corner() -> None:
    """A box in front of a far wall: range jumps break the clusters, and the virtual crossing
    of the box face and the wall behind it is not a corner."""
    walls = [(6.0, -10.0, 6.0, 10.0), *polygon((2.0, -0.5), (2.6, -0.5), (2.6, 0.5), (2.0, 0.5))]
    scan = make_scan(walls, Pose2(), n_beams=361, fov_rad=math.pi)
    xy = scan.points_xy()
    angles = scan.angles_rad[scan.valid]
    breaks = break_before(xy, angles, PARAMS.segments.breakpoint_lambda_rad, 0.01, ring=False)
    assert int(breaks.sum()) == 3  # the start, onto the box, off the box
    feats = features_of(scan)
    # The box's front face (x = 2) and the far wall (x = 6) are parallel: no corner between
    # them, and the only lines are those two.
    assert sorted(np.round(feats.lines.rho_m, 2).tolist()) == [2.0, 6.0, 6.0]
    assert len(feats.corners) == 0


def test_room_lines_lie_on_the_true_walls() -> None:
    """Every fitted line of the irregular room coincides with one of its walls."""
    walls = room()
    pose = Pose2(-0.5, 0.5, -0.3)
    scan = make_scan(walls, pose, n_beams=1081, fov_rad=1.5 * math.pi, noise_m=0.01)
    feats = features_of(scan)
    assert len(feats.lines) >= 6
    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    for a, first, last in zip(
        feats.lines.alpha_rad, feats.lines.first_xy, feats.lines.last_xy, strict=True
    ):
        mx, my = 0.5 * (first + last)
        world_mid = np.array([c * mx - s * my + pose.x_m, s * mx + c * my + pose.y_m])
        world_dir = a + pose.theta_rad
        best = min(
            abs(math.sin(math.atan2(y2 - y1, x2 - x1) - world_dir + math.pi / 2))
            + abs((world_mid[0] - x1) * (y2 - y1) - (world_mid[1] - y1) * (x2 - x1))
            / math.hypot(x2 - x1, y2 - y1)
            for x1, y1, x2, y2 in walls
        )
        assert best < 0.03


def test_refit_keeps_the_segmentation_and_refits_moved_points() -> None:
    """Refitting a full-turn scan (rolled at its seam) to its own points changes nothing; to the
    points moved a little, it gives the lines and corners a fresh extraction gives."""
    walls = room()
    scan = make_scan(walls, Pose2(0.3, -0.2, 0.4), n_beams=360, fov_rad=2 * math.pi, start_rad=0.0)
    xy = scan.points_xy()
    angles = scan.angles_rad[scan.valid]
    spacing = float(np.mean(np.diff(scan.angles_rad)))
    feats = extract(xy, angles, spacing, *_GROUPS)
    assert feats.shift != 0  # the seam case: refit must roll the same way
    same = refit(feats, xy, PARAMS.corners, PARAMS.range_sigma_m)
    np.testing.assert_array_equal(same.xy, feats.xy)
    np.testing.assert_allclose(same.lines.rho_m, feats.lines.rho_m)
    np.testing.assert_allclose(same.corners.xy, feats.corners.xy)
    # Moved by a small rigid motion (2 mm, 0.05°): as a deskew correction would.
    c, s = math.cos(math.radians(0.05)), math.sin(math.radians(0.05))
    moved = xy @ np.array([[c, s], [-s, c]]) + [0.002, -0.001]
    fresh, again = (
        extract(moved, angles, spacing, *_GROUPS),
        refit(feats, moved, PARAMS.corners, PARAMS.range_sigma_m),
    )
    np.testing.assert_array_equal(again.lines.start, fresh.lines.start)
    np.testing.assert_allclose(again.lines.alpha_rad, fresh.lines.alpha_rad, atol=1e-12)
    np.testing.assert_allclose(again.lines.rho_m, fresh.lines.rho_m, atol=1e-12)
    np.testing.assert_allclose(again.corners.xy, fresh.corners.xy, atol=1e-12)
    assert not np.allclose(again.corners.xy, feats.corners.xy, atol=1e-4)
