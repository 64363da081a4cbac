"""The monitor's table of robots: the latest of everything each robot said, nothing queued.

The Zenoh feed writes into it (`on_pose`, `on_corners`, `on_status`, `on_alive`, `set_map`); each
takes one short lock and returns, whatever the browsers are doing. The push loop of every browser
reads from it at its own pace (`changed` then `snapshot`): a slow browser skips intermediate
states instead of queueing them, so nothing here grows with the message rate. The only history
kept is each robot's trail, a bounded ring of decimated positions that each reader follows with
its own cursor, so every browser draws the same trail whatever its pace.

Times: `now_s` arguments are `time.monotonic()` seconds (ages, rates); `wall_ms` arguments are
Unix epoch milliseconds (when a robot went, shown to the operator as a time of day).
"""

from __future__ import annotations

import itertools
import math
import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import msgspec

from estimator.types import Pose2
from protocol.codec import non_finite_path
from protocol.messages import Corners, Pose, Status

TRAIL_MAX_POINTS = 5000  # per robot: at 2 cm spacing, the last 100 m driven
TRAIL_MIN_STEP_M = 0.02  # a new trail point once the robot moved this far
RECENT_POSES = 16  # poses kept to place a corners message on the pose of the same scan
RATE_WINDOW_S = 2.0  # the pose rate is measured over this window
MAX_MAP_ITEMS = 20000  # lines/corners/keyframes of a served map drawn at most


@dataclass
class RobotView:
    """Everything the monitor knows of one robot (internal to FleetState, under its lock)."""

    robot: str
    version: int = 0
    alive: bool | None = None  # None: messages seen, but no liveliness token yet
    alive_since_ms: int | None = None
    gone_at_ms: int | None = None
    gone_at_s: float | None = None
    last_rx_s: float | None = None
    pose: Pose | None = None
    corners: Corners | None = None
    corners_pose: Pose | None = None
    corners_exact: bool = False
    # The latest scan that carried its points (a few a second), with the pose it is drawn from.
    scan_points: list[tuple[float, float]] = field(default_factory=list)
    scan_pose: Pose | None = None
    status: Status | None = None
    map: dict[str, Any] | None = None
    map_version: int = 0  # grows with each new map, so that readers send it only when new
    rejected: int = 0
    trail: deque[tuple[float, float, int]] = field(
        default_factory=lambda: deque(maxlen=TRAIL_MAX_POINTS)
    )
    trail_total: int = 0  # points ever appended: the index after the newest one
    segment: int = 0  # a new segment after a discontinuity or a change of frame
    recent: deque[Pose] = field(default_factory=lambda: deque(maxlen=RECENT_POSES))
    pose_times_s: deque[float] = field(default_factory=deque)


class FleetState:
    """Thread-safe table robot id → RobotView; see the module docstring."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._robots: dict[str, RobotView] = {}
        self._version = 0

    # --- writers (the Zenoh feed) -------------------------------------------------------------

    def _view(self, robot: str) -> RobotView:
        view = self._robots.get(robot)
        if view is None:
            view = self._robots[robot] = RobotView(robot)
        return view

    def _touch(self, view: RobotView) -> None:
        self._version += 1
        view.version = self._version

    def on_pose(self, robot: str, pose: Pose, now_s: float) -> bool:
        """A pose of `robot`; False (and counted as rejected) if it holds a non-finite number."""
        with self._lock:
            view = self._view(robot)
            if not _finite_pose(pose):
                view.rejected += 1
                self._touch(view)
                return False
            previous = view.pose
            if previous is not None and (pose.discontinuity or pose.frame != previous.frame):
                view.segment += 1
            last = view.trail[-1] if view.trail else None
            if (
                last is None
                or last[2] != view.segment
                or math.hypot(pose.x - last[0], pose.y - last[1]) >= TRAIL_MIN_STEP_M
            ):
                view.trail.append((pose.x, pose.y, view.segment))
                view.trail_total += 1
            view.pose = pose
            view.recent.append(pose)
            view.last_rx_s = now_s
            view.pose_times_s.append(now_s)
            while view.pose_times_s and view.pose_times_s[0] < now_s - RATE_WINDOW_S:
                view.pose_times_s.popleft()
            self._touch(view)
            return True

    def on_corners(self, robot: str, corners: Corners, now_s: float) -> bool:
        """The corners of `robot`'s latest scan; False if one holds a non-finite number."""
        with self._lock:
            view = self._view(robot)
            if non_finite_path(corners) is not None:
                view.rejected += 1
                self._touch(view)
                return False
            # Corners are in the laser frame: draw them on the pose of the same scan when it has
            # arrived (it usually comes first), else on the latest pose.
            same = next((p for p in reversed(view.recent) if p.seq == corners.seq), None)
            view.corners = corners
            view.corners_pose = same if same is not None else view.pose
            view.corners_exact = same is not None
            if corners.points:
                view.scan_points, view.scan_pose = corners.points, view.corners_pose
            view.last_rx_s = now_s
            self._touch(view)
            return True

    def on_status(self, robot: str, status: Status, now_s: float) -> bool:
        """The status of `robot`; False if it holds a non-finite number."""
        with self._lock:
            view = self._view(robot)
            if non_finite_path(status) is not None:
                view.rejected += 1
                self._touch(view)
                return False
            view.status = status
            view.last_rx_s = now_s
            self._touch(view)
            return True

    def on_rejected(self, robot: str) -> None:
        """A message of `robot` that could not be decoded."""
        with self._lock:
            view = self._view(robot)
            view.rejected += 1
            self._touch(view)

    def on_alive(self, robot: str, alive: bool, now_s: float, wall_ms: int) -> None:
        """`robot`'s liveliness token appeared (or was there at subscription) or went."""
        with self._lock:
            view = self._view(robot)
            if alive:
                if view.alive is not True:
                    view.alive_since_ms = wall_ms
                view.alive, view.gone_at_ms, view.gone_at_s = True, None, None
            elif view.alive is not False:
                view.alive, view.gone_at_ms, view.gone_at_s = False, wall_ms, now_s
            self._touch(view)

    def set_map(self, robot: str, meta: dict[str, Any]) -> None:
        """The map metadata `robot` serves (its shape is the daemon's; see `map_view`)."""
        with self._lock:
            view = self._view(robot)
            view.map = map_view(meta)
            view.map_version += 1
            self._touch(view)

    # --- readers (the push loop of each browser) ---------------------------------------------

    @property
    def version(self) -> int:
        """Grows by one with every change to any robot."""
        with self._lock:
            return self._version

    def robots(self) -> list[str]:
        with self._lock:
            return sorted(self._robots)

    def needs_map(self) -> list[str]:
        """Robots with a liveliness token and no map yet."""
        with self._lock:
            return sorted(r for r, v in self._robots.items() if v.alive and v.map is None)

    def changed(self, seen: dict[str, int]) -> list[str]:
        """Robots whose version is newer than `seen[robot]` (all robots not in `seen`)."""
        with self._lock:
            return sorted(r for r, v in self._robots.items() if v.version > seen.get(r, 0))

    def snapshot(
        self, robot: str, trail_from: int, now_s: float, map_since: int = 0
    ) -> tuple[dict[str, Any], int, int]:
        """(the robot as a JSON-ready dict, its version, the trail cursor after it).

        The dict carries the trail points from index `trail_from` on (all those still kept if
        older ones have gone round the ring): pass the returned cursor next time. It carries
        `map` only when the robot's `map_version` is newer than `map_since` (a map may be large
        and rarely changes); the reader keeps the one it had otherwise.
        """
        with self._lock:
            view = self._robots[robot]
            first_kept = view.trail_total - len(view.trail)
            start = max(trail_from, first_kept)
            # From the right end: a reader that keeps up takes a few points, not a copy of all.
            newest = list(itertools.islice(reversed(view.trail), view.trail_total - start))
            points = [list(p) for p in reversed(newest)]
            rate_hz = 0.0
            times = [t for t in view.pose_times_s if t >= now_s - RATE_WINDOW_S]
            if len(times) >= 2 and times[-1] > times[0]:
                rate_hz = (len(times) - 1) / (times[-1] - times[0])
            snap: dict[str, Any] = {
                "robot": robot,
                "alive": view.alive,
                "alive_since_ms": view.alive_since_ms,
                "gone_at_ms": view.gone_at_ms,
                "gone_age_s": None if view.gone_at_s is None else now_s - view.gone_at_s,
                "age_s": None if view.last_rx_s is None else max(0.0, now_s - view.last_rx_s),
                "pose": _pose_dict(view.pose),
                "pose_rate_hz": rate_hz,
                # laser-frame items are drawn from the laser's pose: the robot's and its mount
                "corners": _corners_dict(
                    view.corners, _laser(view.corners_pose, view.status), view.corners_exact
                ),
                "scan": _scan_dict(view.scan_points, _laser(view.scan_pose, view.status)),
                "status": _status_dict(view.status),
                "rejected": view.rejected,
                "trail": {"from": start, "reset": trail_from < first_kept, "points": points},
            }
            snap["map_version"] = view.map_version
            if view.map_version > map_since:
                snap["map"] = view.map
            return snap, view.version, view.trail_total


def _finite_pose(pose: Pose) -> bool:
    """Every number of `pose` is finite (what `non_finite_path` says, at a fraction of its cost
    for the message that comes at scan rate)."""
    numbers = (pose.x, pose.y, pose.theta, pose.vx, pose.vy, pose.omega, pose.residual_m)
    return all(map(math.isfinite, numbers)) and all(map(math.isfinite, pose.covariance))


def _pose_dict(pose: Pose | None) -> dict[str, Any] | None:
    if pose is None:
        return None
    return {
        "seq": pose.seq,
        "frame": pose.frame,
        "x": pose.x,
        "y": pose.y,
        "theta": pose.theta,
        "vx": pose.vx,
        "omega": pose.omega,
        "source": pose.source,
        "updated": pose.updated,
        "degenerate": pose.degenerate,
        "corners_seen": pose.corners_seen,
        "corners_matched": pose.corners_matched,
        "residual_m": pose.residual_m,
    }


def _laser(pose: Pose | None, status: Status | None) -> Pose | None:
    """The laser's pose for the robot's `pose`: composed with the mount its status gives (none
    known yet: the robot's own pose)."""
    if pose is None or status is None or status.laser_mount == (0.0, 0.0, 0.0):
        return pose
    laser = Pose2(pose.x, pose.y, pose.theta).compose(Pose2(*status.laser_mount))
    return msgspec.structs.replace(pose, x=laser.x_m, y=laser.y_m, theta=laser.theta_rad)


def _corners_dict(corners: Corners | None, pose: Pose | None, exact: bool) -> dict[str, Any] | None:
    if corners is None or pose is None:
        return None
    return {
        "seq": corners.seq,
        "frame": corners.frame,
        # The pose the laser-frame corners are drawn from, and whether it is that scan's own.
        "pose": {"x": pose.x, "y": pose.y, "theta": pose.theta, "seq": pose.seq},
        "exact": exact,
        "points": [[c.x, c.y, c.matched] for c in corners.corners],
        "lines": [[s.x1, s.y1, s.x2, s.y2] for s in corners.lines],
    }


def _scan_dict(points: list[tuple[float, float]], pose: Pose | None) -> dict[str, Any] | None:
    if not points or pose is None:
        return None
    return {
        "pose": {"x": pose.x, "y": pose.y, "theta": pose.theta, "seq": pose.seq},
        "points": [list(p) for p in points],
    }


def _status_dict(status: Status | None) -> dict[str, Any] | None:
    if status is None:
        return None
    return {
        "state": status.state,
        "device": status.device,
        "scan_rate_hz": status.scan_rate_hz,
        "estimator_ms_median": status.estimator_ms_median,
        "uptime_s": status.uptime_s,
        "version": status.version,
        "last_error": status.last_error,
        "odometry_state": status.odometry.state,
        "odometry_age_s": status.odometry.age_s,
        "scans": status.counters.scans,
        "dropped": status.counters.dropped,
    }


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _xy_list(items: Any, width: int) -> list[list[float]]:
    """Rows of `width` finite numbers from a list of lists or of {x, y, ...}-style dicts."""
    rows: list[list[float]] = []
    if not isinstance(items, list):
        return rows
    names = ("x1", "y1", "x2", "y2") if width == 4 else ("x", "y")
    for item in items[:MAX_MAP_ITEMS]:
        row = [item.get(n) for n in names] if isinstance(item, dict) else item
        if isinstance(row, list | tuple) and len(row) >= width and all(map(_finite, row[:width])):
            rows.append([float(v) for v in row[:width]])
    return rows


def map_view(meta: dict[str, Any]) -> dict[str, Any]:
    """What the page draws of a served map, taken leniently from its metadata.

    The daemon's map queryable (issue 10) is young, so only what is recognised is kept: the
    map_server keys (`resolution` m/px, `width`/`height` px, `origin` [x, y, yaw] of the lower-left
    pixel) give its outline; `lines` ([x1, y1, x2, y2] or {x1, y1, x2, y2}), `corners` and
    `keyframes` ([x, y, ...] or {x, y}) are drawn when present. Anything non-finite is dropped.
    """
    view: dict[str, Any] = {"frame": str(meta.get("frame", "map"))}
    resolution, width = meta.get("resolution", 0), meta.get("width", 0)
    height = meta.get("height", 0)
    origin = meta.get("origin")
    if (
        _finite(resolution)
        and _finite(width)
        and _finite(height)
        and isinstance(origin, list)
        and len(origin) >= 2
        and all(map(_finite, origin[:2]))
    ):
        view["bounds"] = {
            "x": float(origin[0]),
            "y": float(origin[1]),
            "width_m": float(width) * float(resolution),
            "height_m": float(height) * float(resolution),
        }
    view["lines"] = _xy_list(meta.get("lines"), 4)
    view["corners"] = _xy_list(meta.get("corners"), 2)
    view["keyframes"] = _xy_list(meta.get("keyframes"), 2)
    name = meta.get("name", meta.get("file", meta.get("image", "")))
    view["name"] = str(name) if isinstance(name, str) else ""
    return view


__all__ = ["TRAIL_MAX_POINTS", "TRAIL_MIN_STEP_M", "FleetState", "RobotView", "map_view"]
