"""Static warehouse geometry and moving people, with vectorised ray casting.

A `World` holds line segments (walls, rack uprights, pallets, pillars), static circles and
`Mover`s (people: circles walking back and forth). `World.cast` returns, for each ray, the distance
to the first surface it meets. Everything is in the world frame, metres and radians.

Casting culls by angle: the rays of one lidar revolution start from points a few centimetres
apart, so each segment can only be hit by the rays whose directions fall inside the angle the
segment subtends from the rays' centre (padded for the spread of the origins). Only those
(ray, segment) pairs are intersected, which is what keeps a 1081-beam scan in a warehouse of
about a thousand segments in the low milliseconds.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from estimator.scan import BoolArray, FloatArray

TWO_PI = 2.0 * math.pi
IntArray = npt.NDArray[np.intp]
# Hits closer than this along the ray are the ray's own origin touching a surface: ignored.
_MIN_HIT_M = 1e-9
# Most (ray, segment) pairs intersected at once (~10 MB of scratch). A cast needing more, e.g.
# rays from origins metres apart, which culls poorly, is split into halves of its rays.
_MAX_PAIRS = 1 << 17


@dataclass(frozen=True, slots=True)
class Mover:
    """A round obstacle (a person) walking back and forth between two points.

    The centre moves as `a + (b − a)·(1 − cos(2π(t + phase)/period))/2`: smooth, at rest at the
    ends, fastest (π·|b − a|/period) in the middle.

    Attributes:
        a_xy: one end of the walk, world frame (m).
        b_xy: the other end (m).
        period_s: time for a walk there and back.
        radius_m: the obstacle's radius.
        phase_s: time offset of the walk.
    """

    a_xy: tuple[float, float]
    b_xy: tuple[float, float]
    period_s: float
    radius_m: float = 0.2
    phase_s: float = 0.0

    def __post_init__(self) -> None:
        if not (self.period_s > 0.0 and self.radius_m > 0.0):
            raise ValueError(f"mover needs period_s > 0 and radius_m > 0, got {self}")


def _as_segments(segments: npt.ArrayLike) -> FloatArray:
    seg = np.array(segments, dtype=np.float64).reshape(-1, 4)  # a copy: the world is immutable
    if not np.all(np.isfinite(seg)):
        raise ValueError("segments must be finite")
    lengths = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    if np.any(lengths <= 0.0):
        raise ValueError("segments must have non-zero length")
    seg.setflags(write=False)
    return seg


def _as_circles(circles: npt.ArrayLike | None) -> FloatArray:
    if circles is None:
        return np.zeros((0, 3))
    circ = np.array(circles, dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(circ)) or np.any(circ[:, 2] <= 0.0):
        raise ValueError("circles must be finite (x, y, radius > 0)")
    circ.setflags(write=False)
    return circ


@dataclass(frozen=True, eq=False)
class World:
    """A 2D scene: line segments, static circles and moving circles.

    Attributes:
        segments: (m, 4) array of x1, y1, x2, y2 (m), world frame.
        circles: (k, 3) array of static circles x, y, radius (m).
        movers: people (moving circles); `cast`'s `t_s` positions them.
    """

    segments: FloatArray
    circles: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    movers: tuple[Mover, ...] = ()
    _columns: tuple[FloatArray, FloatArray, FloatArray, FloatArray] = field(init=False, repr=False)
    _walks: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "segments", _as_segments(self.segments))
        object.__setattr__(self, "circles", _as_circles(self.circles))
        object.__setattr__(self, "movers", tuple(self.movers))
        object.__setattr__(self, "_columns", _segment_columns(self.segments))
        # The movers as arrays, so that positioning all of them is a few numpy operations.
        walks = np.array(
            [[*m.a_xy, *m.b_xy, m.period_s, m.phase_s, m.radius_m] for m in self.movers]
        ).reshape(-1, 7)
        object.__setattr__(self, "_walks", walks)

    def without_movers(self) -> World:
        """The same scene with nobody walking in it."""
        return World(self.segments, self.circles, ())

    def mover_centres(self, t_s: float | npt.ArrayLike) -> FloatArray:
        """Centres of the movers at times t_s: (*t.shape, k, 2), metres (see `Mover`)."""
        t = np.asarray(t_s, dtype=np.float64)
        return self._mover_centres(t)

    def _mover_centres(self, t: FloatArray) -> FloatArray:
        w = self._walks
        frac = 0.5 * (1.0 - np.cos(TWO_PI * (t[..., None] + w[:, 5]) / w[:, 4]))
        return np.stack(
            (w[:, 0] + frac * (w[:, 2] - w[:, 0]), w[:, 1] + frac * (w[:, 3] - w[:, 1])), axis=-1
        )

    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of the static geometry, metres."""
        xs = np.concatenate((self.segments[:, 0], self.segments[:, 2]))
        ys = np.concatenate((self.segments[:, 1], self.segments[:, 3]))
        return float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())

    def clearance(self, points_xy: npt.ArrayLike) -> FloatArray:
        """Distance from each point to the nearest static surface (segments and circles), metres."""
        pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        # In blocks of points, so the (points × segments) temporaries stay a few MB.
        dist = np.concatenate(
            [
                _point_segment_distance(pts[i : i + 256], self.segments).min(axis=1, initial=np.inf)
                for i in range(0, len(pts), 256)
            ]
            or [np.zeros(0)]
        )
        if len(self.circles):
            cx, cy, radius = self.circles.T
            to_centre = np.hypot(pts[:, None, 0] - cx, pts[:, None, 1] - cy)
            dist = np.minimum(dist, (to_centre - radius).min(axis=1))
        return np.asarray(dist, dtype=np.float64)

    def cast(
        self,
        origins_xy: npt.ArrayLike,
        angles_world_rad: npt.ArrayLike,
        max_range_m: float,
        t_s: float | npt.ArrayLike = 0.0,
    ) -> FloatArray:
        """Distance along each ray to the first surface within `max_range_m`.

        Args:
            origins_xy: ray origins, (n, 2) or one (2,) origin for all rays, world frame (m).
            angles_world_rad: ray directions, (n,), world frame, counter-clockwise from +x.
            max_range_m: hits farther than this are ignored.
            t_s: time that positions the movers: one time, or (n,) per-ray times.

        Returns:
            (n,) distances in metres, `inf` where the ray meets nothing within range.
        """
        angles = np.asarray(angles_world_rad, dtype=np.float64).reshape(-1)
        n = angles.shape[0]
        origins = np.broadcast_to(np.asarray(origins_xy, dtype=np.float64), (n, 2))
        if not (max_range_m > 0.0 and math.isfinite(max_range_m)):
            raise ValueError(f"max_range_m must be positive and finite, got {max_range_m}")
        if not (np.all(np.isfinite(angles)) and np.all(np.isfinite(origins))):
            raise ValueError("ray origins and angles must be finite")
        ranges = np.full(n, np.inf)
        if n == 0:
            return ranges
        dirs = np.column_stack((np.cos(angles), np.sin(angles)))
        _cast_segments_culled(
            origins, angles, dirs, self.segments, self._columns, max_range_m, ranges
        )
        if len(self.circles):
            np.minimum(ranges, _cast_circles(origins, dirs, self.circles[None]), out=ranges)
        if self.movers:
            centres = self._mover_centres(np.broadcast_to(np.asarray(t_s, np.float64), (n,)))
            radii = np.broadcast_to(self._walks[:, 6], centres.shape[:2])
            people = np.concatenate((centres, radii[..., None]), axis=2)
            np.minimum(ranges, _cast_circles(origins, dirs, people), out=ranges)
        ranges[ranges > max_range_m] = np.inf
        return ranges


def _point_segment_distance(points: FloatArray, segments: FloatArray) -> FloatArray:
    """(p, m) distances from points (p, 2) to segments (m, 4)."""
    p = segments[None, :, 0:2]
    e = segments[None, :, 2:4] - segments[None, :, 0:2]
    w = points[:, None, :] - p
    u = np.minimum(np.maximum(np.sum(w * e, axis=2) / np.sum(e * e, axis=2), 0.0), 1.0)
    closest = p + u[..., None] * e
    return np.asarray(np.hypot(*(points[:, None, :] - closest).transpose(2, 0, 1)))


def _ray_segment_t(
    ox: FloatArray,
    oy: FloatArray,
    dx: FloatArray,
    dy: FloatArray,
    px: FloatArray,
    py: FloatArray,
    ex: FloatArray,
    ey: FloatArray,
) -> tuple[FloatArray, BoolArray]:
    """Ray parameter t of each (ray, segment) pair's intersection and whether they meet.

    All arguments broadcast against each other: ray origin o and unit direction d, segment start
    p and vector e. Solves o + t·d = p + u·e with 2D cross products. Parallel pairs
    (cross(d, e) = 0) never meet, which also covers a ray running along a segment: the segments
    at its ends are what such a ray sees.
    """
    wx = px - ox
    wy = py - oy
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / denom
        u = (wx * dy - wy * dx) / denom
    hit = (t > _MIN_HIT_M) & (u >= 0.0) & (u <= 1.0)  # NaN and ±inf (denom 0) compare False
    return t, hit


def _segment_columns(segments: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Contiguous start x, start y, vector x, vector y of each segment (fast to gather)."""
    px = np.ascontiguousarray(segments[:, 0])
    py = np.ascontiguousarray(segments[:, 1])
    return px, py, segments[:, 2] - px, segments[:, 3] - py


def cast_segments_dense(origins: FloatArray, dirs: FloatArray, segments: FloatArray) -> FloatArray:
    """Nearest hit of every ray against every segment, no culling: (n,) distances, inf if none.

    The reference the culled caster is tested against, and fine for a handful of rays.
    """
    if len(segments) == 0:
        return np.full(len(origins), np.inf)
    px, py, ex, ey = (c[None, :] for c in _segment_columns(segments))
    t, hit = _ray_segment_t(
        origins[:, 0:1], origins[:, 1:2], dirs[:, 0:1], dirs[:, 1:2], px, py, ex, ey
    )
    return np.asarray(np.where(hit, t, np.inf).min(axis=1))


def _cast_segments_culled(
    origins: FloatArray,
    angles: FloatArray,
    dirs: FloatArray,
    segments: FloatArray,
    columns: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    max_range_m: float,
    out: FloatArray,
) -> None:
    """Nearest segment hit per ray, written into `out` (which starts at inf)."""
    centre = origins.mean(axis=0)
    spread_m = float(np.max(np.hypot(origins[:, 0] - centre[0], origins[:, 1] - centre[1])))
    # A ray of length max_range from an origin within spread of the centre reaches no farther.
    dist = _point_segment_distance(centre[None, :], segments)[0]
    near = np.flatnonzero(dist <= max_range_m + spread_m)
    if len(near) == 0:
        return
    seg = segments[near]
    dist = dist[near]
    # Angular window of each segment as seen from the centre. From an origin displaced by at most
    # `spread` the direction to any point of the segment differs by at most asin(spread / (d −
    # spread)), d the segment's distance from the centre. Segments closer than twice the spread
    # (or touching the centre) get the whole circle.
    a1 = np.arctan2(seg[:, 1] - centre[1], seg[:, 0] - centre[0])
    a2 = np.arctan2(seg[:, 3] - centre[1], seg[:, 2] - centre[0])
    width = np.mod(a2 - a1 + math.pi, TWO_PI) - math.pi
    start = np.where(width >= 0.0, a1, a2)
    width = np.abs(width)
    whole = dist <= 2.0 * spread_m + 1e-9
    with np.errstate(invalid="ignore", divide="ignore"):
        pad = np.where(whole, math.pi, np.arcsin(np.minimum(spread_m / (dist - spread_m), 1.0)))
    pad = pad + 1e-9  # rounding of the arctan2s above
    lo = np.mod(start - pad, TWO_PI)
    span = width + 2.0 * pad
    whole |= span >= TWO_PI

    # Rays sorted by direction in [0, 2π); each segment takes a contiguous run (two if it wraps).
    ray_angle = np.mod(angles, TWO_PI)
    ray_angle[ray_angle >= TWO_PI] = 0.0  # np.mod(−1e-20, 2π) rounds to 2π itself
    order = np.argsort(ray_angle, kind="stable")
    sorted_angle = ray_angle[order]
    n = len(angles)
    hi = lo + span
    first = np.searchsorted(sorted_angle, lo, side="left")
    last = np.searchsorted(sorted_angle, np.minimum(hi, TWO_PI), side="right")
    wrap_last = np.searchsorted(sorted_angle, hi - TWO_PI, side="right")  # 0 when no wrap
    wraps = (hi > TWO_PI) & ~whole
    first = np.where(whole, 0, first)
    last = np.where(whole, n, last)
    run_seg = np.concatenate((near, near[wraps]))
    run_first = np.concatenate((first, np.zeros(int(wraps.sum()), dtype=first.dtype)))
    run_last = np.concatenate((last, wrap_last[wraps]))
    counts = np.maximum(run_last - run_first, 0)
    total = int(counts.sum())
    if total == 0:
        return
    if total > _MAX_PAIRS and n > 1:
        # Consecutive rays of a scan start close together: halves also cull better.
        half = n // 2
        for part in (slice(0, half), slice(half, n)):
            _cast_segments_culled(
                origins[part], angles[part], dirs[part], segments, columns, max_range_m, out[part]
            )
        return
    # Expand the runs into (ray, segment) pairs without a Python loop.
    pair_seg = np.repeat(run_seg, counts)
    run_start = np.cumsum(counts) - counts
    pair_ray = order[np.arange(total) - np.repeat(run_start - run_first, counts)]
    _nearest_pair_hits(origins, dirs, columns, pair_ray, pair_seg, out)


class _Workspace(threading.local):
    """Per-thread scratch arrays for the pair intersection kernel.

    Fresh temporaries of ~100 kB per numpy operation make glibc hand memory back to the system
    and fault it in again on every call, which tripled the kernel's time; reusing buffers
    avoids that. Thread-local because fake devices may render from several threads.
    """

    def __init__(self) -> None:
        self.floats = np.empty((9, 0))
        self.mask = np.empty(0, dtype=bool)

    def get(self, size: int) -> tuple[list[FloatArray], BoolArray]:
        if self.floats.shape[1] < size:
            self.floats = np.empty((9, max(size, min(2 * self.floats.shape[1], _MAX_PAIRS))))
            self.mask = np.empty(self.floats.shape[1], dtype=bool)
        return [row[:size] for row in self.floats], self.mask[:size]


_WORKSPACE = _Workspace()


def _nearest_pair_hits(
    origins: FloatArray,
    dirs: FloatArray,
    columns: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    pair_ray: IntArray,
    pair_seg: IntArray,
    out: FloatArray,
) -> None:
    """`_ray_segment_t` over (ray, segment) pairs in reused buffers, min-reduced into `out`."""
    (ox, oy, dx, dy, wx, wy, ex, ey, tmp), hit = _WORKSPACE.get(len(pair_ray))
    px, py, sx, sy = columns
    np.take(origins[:, 0], pair_ray, out=ox)
    np.take(origins[:, 1], pair_ray, out=oy)
    np.take(dirs[:, 0], pair_ray, out=dx)
    np.take(dirs[:, 1], pair_ray, out=dy)
    np.take(px, pair_seg, out=wx)
    np.take(py, pair_seg, out=wy)
    np.take(sx, pair_seg, out=ex)
    np.take(sy, pair_seg, out=ey)
    np.subtract(wx, ox, out=wx)  # w = p − o
    np.subtract(wy, oy, out=wy)
    denom, t_num, u_num = ox, oy, tmp  # o is no longer needed: reuse its rows
    np.multiply(dx, ey, out=denom)
    np.multiply(dy, ex, out=t_num)
    np.subtract(denom, t_num, out=denom)  # cross(d, e)
    np.multiply(wx, ey, out=t_num)
    np.multiply(wy, ex, out=ey)
    np.subtract(t_num, ey, out=t_num)  # cross(w, e)
    np.multiply(wx, dy, out=u_num)
    np.multiply(wy, dx, out=ex)
    np.subtract(u_num, ex, out=u_num)  # cross(w, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        np.divide(t_num, denom, out=t_num)
        np.divide(u_num, denom, out=u_num)
    t, u = t_num, u_num
    # NaN and ±inf (parallel pairs, denom 0) compare False, so they never count as hits.
    np.greater(t, _MIN_HIT_M, out=hit)
    hit &= u >= 0.0
    hit &= u <= 1.0
    np.minimum.at(out, pair_ray[hit], t[hit])


def _cast_circles(origins: FloatArray, dirs: FloatArray, circles: FloatArray) -> FloatArray:
    """Nearest circle hit per ray: circles is (n or 1, k, 3); returns (n,), inf if none.

    A ray starting inside a circle hits it on the way out.
    """
    wx = origins[:, None, 0] - circles[..., 0]
    wy = origins[:, None, 1] - circles[..., 1]
    b = wx * dirs[:, None, 0] + wy * dirs[:, None, 1]
    c = wx * wx + wy * wy - circles[..., 2] ** 2
    disc = b * b - c
    with np.errstate(invalid="ignore"):
        root = np.sqrt(disc)
    near_t = -b - root
    far_t = -b + root
    t = np.where(near_t > _MIN_HIT_M, near_t, far_t)
    t = np.where((disc >= 0.0) & (t > _MIN_HIT_M), t, np.inf)
    return np.asarray(t.min(axis=1))


# --------------------------------------------------------------------------------------------
# The default scene


def _box(cx: float, cy: float, w: float, h: float, yaw_rad: float = 0.0) -> list[list[float]]:
    """The four sides of a w × h rectangle centred on (cx, cy), rotated by yaw."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    corners = [
        (cx + c * dx - s * dy, cy + s * dx + c * dy)
        for dx, dy in ((-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2))
    ]
    return [[*corners[i], *corners[(i + 1) % 4]] for i in range(4)]


def _polyline(points: list[tuple[float, float]]) -> list[list[float]]:
    return [[*points[i], *points[i + 1]] for i in range(len(points) - 1)]


# Layout of the default warehouse, metres. Rack rows run along x; aisle centre lines are where
# `default_trajectory` drives.
WAREHOUSE_SIZE_M = (40.0, 25.0)
RACK_X0_M = 6.5  # west end of the rack rows
BAY_M = 2.7  # upright spacing along a row
N_BAYS = 9
RACK_DEPTH_M = 1.1  # one rack side, front face to back face
FLUE_M = 0.2  # gap between two back-to-back racks
UPRIGHT_M = (0.10, 0.08)  # upright section along the row and across it
PALLET_M = (0.8, 1.0)  # pallet + load, along the row and into the rack (EUR pallet, short face out)
# (y of the row's south face, double row?) for each rack row.
RACK_ROWS: tuple[tuple[float, bool], ...] = ((5.2, True), (10.6, True), (16.0, True), (21.4, False))
AISLE_CENTRES_Y_M = (9.1, 14.5, 19.9)  # aisles 3 m wide between the rows
DOCK_DOORS_X_M = ((13.0, 17.0), (22.0, 26.0))  # recesses in the south wall
DOCK_DEPTH_M = 1.2
OFFICE_M = (33.0, 22.0)  # south-west corner of the office in the north-east corner
OFFICE_DOOR_X_M = (35.0, 36.0)
PILLARS_XY_M = ((35.0, 11.8), (4.8, 12.0), (9.5, 4.6), (20.2, 4.6), (38.4, 16.5))
PILLAR_M = 0.6


def _outer_walls() -> list[list[float]]:
    width, height = WAREHOUSE_SIZE_M
    south: list[tuple[float, float]] = [(0.0, 0.0)]
    for x0, x1 in DOCK_DOORS_X_M:
        south += [(x0, 0.0), (x0, -DOCK_DEPTH_M), (x1, -DOCK_DEPTH_M), (x1, 0.0)]
    south += [(width, 0.0), (width, height), (0.0, height), (0.0, 0.0)]
    return _polyline(south)


def _office() -> list[list[float]]:
    width, height = WAREHOUSE_SIZE_M
    x0, y0 = OFFICE_M
    d0, d1 = OFFICE_DOOR_X_M
    return _polyline([(x0, height), (x0, y0), (d0, y0)]) + _polyline([(d1, y0), (width, y0)])


def _rack_side(
    y_front: float,
    facing_south: bool,
    rng: np.random.Generator,
    *,
    x0_m: float = RACK_X0_M,
    n_bays: int = N_BAYS,
    pallets: bool = True,
) -> list[list[float]]:
    """One rack side: uprights at every bay boundary (front and back) and floor-level pallets.

    The row starts at x0_m and has n_bays bays of BAY_M; without `pallets`, only the uprights
    (and no draws from `rng`).
    """
    segments: list[list[float]] = []
    sign = 1.0 if facing_south else -1.0  # direction from the front face into the rack
    uw, ud = UPRIGHT_M
    for i in range(n_bays + 1):
        x = x0_m + i * BAY_M
        for depth in (ud / 2, RACK_DEPTH_M - ud / 2):
            segments += _box(x, y_front + sign * depth, uw, ud)
    if not pallets:
        return segments
    pw, pd = PALLET_M
    per_bay = 3
    gap = (BAY_M - uw - per_bay * pw) / (per_bay + 1)
    for i in range(n_bays):
        for j in range(per_bay):
            if rng.random() < 0.15:  # an empty slot: the lidar sees into the rack
                continue
            x = x0_m + i * BAY_M + uw / 2 + gap * (j + 1) + pw * (j + 0.5)
            x += rng.uniform(-0.03, 0.03)
            inset = 0.05 + rng.uniform(-0.03, 0.03)  # pallets are pushed in, not quite flush
            yaw = math.radians(rng.uniform(-2.0, 2.0))
            segments += _box(x, y_front + sign * (inset + pd / 2), pw, pd, yaw)
    return segments


def default_warehouse(seed: int = 0) -> World:
    """A 40 m × 25 m warehouse: racks, aisles, pillars, an office, dock doors and four people.

    The seed picks the empty pallet slots and small pallet offsets; the walls, racks, pillars and
    aisles are the same for every seed, so `default_trajectory` fits them all.

    Layout (x east, y north, origin at the south-west corner): four rack rows from x = 6.5 m to
    30.8 m (three back-to-back double rows and a single row), aisles 3 m wide centred on
    y = 9.1, 14.5 and 19.9 m, cross aisles at both ends, a staging area along the south wall with
    two dock door recesses, an office in the north-east corner, and five square pillars.
    """
    rng = np.random.default_rng(seed)
    segments = _outer_walls() + _office()
    for y_south, double in RACK_ROWS:
        segments += _rack_side(y_south, facing_south=True, rng=rng)
        if double:
            segments += _rack_side(y_south + 2 * RACK_DEPTH_M + FLUE_M, facing_south=False, rng=rng)
    for x, y in PILLARS_XY_M:
        segments += _box(x, y, PILLAR_M, PILLAR_M)
    # Two pallets left in the staging area by the wall and a desk in the office.
    segments += _box(8.0, 0.9, 1.2, 0.8) + _box(30.0, 0.9, 1.2, 0.8)
    segments += _box(37.5, 24.2, 1.6, 0.7)
    # Walking at up to π·length/period ≈ 1.1–1.2 m/s, slowing to turn at the ends.
    people = (
        Mover((8.0, 23.7), (29.0, 23.7), period_s=60.0),  # walkway behind the single row
        Mover((38.6, 8.0), (38.6, 15.5), period_s=20.0, phase_s=3.0),  # east side, by the wall
        Mover((1.0, 5.0), (1.0, 18.0), period_s=34.0, phase_s=7.0),  # west cross aisle
        Mover((10.0, 1.7), (28.5, 1.7), period_s=48.0, phase_s=11.0),  # staging, along the docks
    )
    return World(np.array(segments), movers=people)


# --------------------------------------------------------------------------------------------
# Degenerate scenes: what a scan matcher finds hard


def corridor_world(length_m: float = 25.0, width_m: float = 2.5) -> World:
    """Two bare parallel walls, y = ±width/2 from x = 0 to x = length_m, open at both ends.

    Nothing else: beyond either end a ray meets nothing at any range. Inside, a scan sees two
    parallel lines, which fix y and the heading but say nothing about x (the far ends of the
    walls, where in range, are the only hint).
    """
    if not (length_m > 0.0 and width_m > 0.0):
        raise ValueError(f"need length_m > 0 and width_m > 0, got {length_m}, {width_m}")
    half = width_m / 2.0
    return World(np.array([[0.0, -half, length_m, -half], [0.0, half, length_m, half]]))


def rack_aisle_world(
    n_bays: int = 16, aisle_width_m: float = 3.0, *, pallets: bool = False, seed: int = 0
) -> World:
    """A straight aisle along x between two single rack rows, and nothing else.

    The rows (the default warehouse's racks, `BAY_M` = 2.7 m bays, uprights at the front and back
    of every bay boundary) run from x = 0 to x = n_bays·BAY_M, their front faces at
    y = ±aisle_width_m/2. Without `pallets` the scene is exactly periodic along x with the
    upright pitch, which aliases a matcher; with them, the seed leaves some slots empty as in
    `default_warehouse`.
    """
    if n_bays < 1 or not aisle_width_m > 0.0:
        raise ValueError(f"need n_bays >= 1 and aisle_width_m > 0, got {n_bays}, {aisle_width_m}")
    rng = np.random.default_rng(seed)
    half = aisle_width_m / 2.0
    segments = [
        segment
        for y_front, facing_south in ((half, True), (-half, False))  # the north row, the south
        for segment in _rack_side(
            y_front, facing_south, rng, x0_m=0.0, n_bays=n_bays, pallets=pallets
        )
    ]
    return World(np.array(segments))
