"""Synthetic scenes with exact truth for the estimator tests: polygon worlds and a ray caster.

Plain numpy, written for obviousness rather than speed. Worlds are lists of wall segments
(x1, y1, x2, y2) in metres; scans are cast from a laser pose in the world.
"""

from __future__ import annotations

import math

import numpy as np

from estimator.scan import Scan
from estimator.types import Pose2

Walls = list[tuple[float, float, float, float]]


def polygon(*xy: tuple[float, float]) -> Walls:
    """The closed polygon through the given vertices, as wall segments."""
    pts = list(xy)
    return [(*pts[i], *pts[(i + 1) % len(pts)]) for i in range(len(pts))]


def room() -> Walls:
    """An irregular room: walls of many orientations, convex and concave corners, a pillar."""
    walls = polygon((-4.0, -3.0), (5.0, -3.5), (6.0, 1.0), (3.0, 4.0), (-1.0, 4.5), (-5.0, 2.0))
    walls += polygon((1.5, -0.5), (2.3, -0.6), (2.4, 0.3), (1.6, 0.4))  # a pillar
    return walls


def corridor(length_m: float = 60.0, width_m: float = 2.0) -> Walls:
    """Two long parallel walls: nothing fixes the position along x."""
    h = 0.5 * width_m
    return [(-0.5 * length_m, -h, 0.5 * length_m, -h), (-0.5 * length_m, h, 0.5 * length_m, h)]


def cast(walls: Walls, pose: Pose2, angles_rad: np.ndarray, max_range_m: float) -> np.ndarray:
    """Ranges from the laser at `pose` along each beam angle (laser frame); inf on no hit."""
    w = np.asarray(walls, dtype=np.float64)
    a = pose.theta_rad + angles_rad
    dx, dy = np.cos(a)[:, None], np.sin(a)[:, None]
    ex, ey = (w[:, 2] - w[:, 0])[None, :], (w[:, 3] - w[:, 1])[None, :]
    ox, oy = (w[:, 0] - pose.x_m)[None, :], (w[:, 1] - pose.y_m)[None, :]
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ox * ey - oy * ex) / den  # along the ray
        u = (ox * dy - oy * dx) / den  # along the wall
    hit = (np.abs(den) > 1e-12) & (t > 1e-6) & (u >= 0.0) & (u <= 1.0)
    t = np.where(hit, t, np.inf).min(axis=1)
    return np.where(t < max_range_m, t, np.inf)


def make_scan(
    walls: Walls,
    pose: Pose2,
    *,
    n_beams: int = 360,
    fov_rad: float = math.pi,
    start_rad: float | None = None,
    noise_m: float = 0.0,
    max_range_m: float = 30.0,
    stamp_ns: int = 0,
    rng: np.random.Generator | None = None,
) -> Scan:
    """A scan of `walls` from `pose`, beams evenly over `fov_rad` (a full turn has no repeat)."""
    full = abs(fov_rad - 2.0 * math.pi) < 1e-9
    step = fov_rad / (n_beams if full else n_beams - 1)
    start = -0.5 * fov_rad if start_rad is None else start_rad
    angles = start + step * np.arange(n_beams)
    ranges = cast(walls, pose, angles, max_range_m)
    if noise_m > 0.0:
        gen = rng if rng is not None else np.random.default_rng(0)
        ranges = ranges + gen.normal(0.0, noise_m, n_beams)
    return Scan.from_ranges(stamp_ns, angles, ranges, max_range_m=max_range_m)


def pose_error(a: Pose2, b: Pose2) -> tuple[float, float]:
    """(translation m, |rotation| rad) between two poses."""
    d = a.between(b)
    return math.hypot(d.x_m, d.y_m), abs(d.theta_rad)
