"""MCAP recordings with Foxglove's schemas, so that a run dragged into Foxglove shows itself.

`McapRecording` writes one file through `foxglove-sdk` (its own `Context`, so two recordings in
one process never share channels). Per robot, topics under `/robots/{robot}/`:

| topic      | schema                   | what                                               |
|------------|--------------------------|----------------------------------------------------|
| `scan`     | foxglove.LaserScan       | the ranges, frame `laser` (no return: +inf); beams |
|            |                          | not equally spaced are put on a grid first         |
| `points`   | foxglove.PointCloud      | a live daemon's thinned scan points (x, y float32, |
|            |                          | frame `laser`), when it sends them (`points_hz`)   |
| `pose`     | foxglove.PoseInFrame     | the robot (base_link) in `odom`                    |
| `/tf`      | foxglove.FrameTransforms | odom → base_link and base_link → laser, every pose |
| `features` | foxglove.SceneUpdate     | the scan's lines (a line list) and corners         |
|            |                          | (spheres: green matched, orange not), in `laser`   |
| `status`   | JSON                     | the daemon's status message as it was published    |
| `/map`     | foxglove.Grid            | the occupancy grid (int8: 0 free, 100 occupied,    |
|            |                          | −1 unknown) in `map`, once; map → odom identity    |

Log times are the messages' sensor times (a scan's or pose's `stamp_ns`), kept increasing per
topic: a stamp that steps back (the Intel log's do) is moved 1 µs after the topic's last one.
`LogRecording` is the adapter `lidarloc eval --mcap` uses: it taps the estimator for the lines it
fitted (`daemon.plots.found.FeatureTap`) and writes each scan with its pose and features.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from estimator.mapping.model import Map
from estimator.scan import FloatArray, Scan
from estimator.types import Pose2, PoseEstimate

MIN_STEP_NS = 1_000  # a stamp stepping back goes this far after the topic's last
CORNER_SIZE_M = 0.15
LINE_WIDTH_M = 0.03
RGBA = tuple[float, float, float, float]
LINE_RGBA: RGBA = (0.84, 0.15, 0.16, 1.0)
MATCHED_RGBA: RGBA = (0.17, 0.63, 0.17, 1.0)
UNMATCHED_RGBA: RGBA = (1.0, 0.5, 0.05, 1.0)
STATUS_SCHEMA = {"type": "object", "title": "lidarloc.Status"}


class McapRecording:
    """One MCAP file of Foxglove messages (see the module doc). A context manager.

    Args:
        path: the file (overwritten).
        prefix_frames: name frames `{robot}/odom`, `{robot}/base_link`, `{robot}/laser` (a fleet
            recording); else `odom`, `base_link`, `laser` (one robot).

    Raises:
        OSError: the file cannot be created.
    """

    def __init__(self, path: Path, *, prefix_frames: bool = False) -> None:
        import foxglove

        self.path = Path(path)
        self._prefix = prefix_frames
        self._ctx = foxglove.Context()
        try:
            self._writer: Any = foxglove.open_mcap(
                str(self.path), allow_overwrite=True, context=self._ctx
            )
        except Exception as exc:  # the SDK raises its own error types for I/O
            raise OSError(f"{self.path}: cannot write: {exc}") from None
        self._channels: dict[tuple[str, str], Any] = {}
        self._last_ns: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self._map_written = False

    # --- frames and topics -------------------------------------------------------------------

    def frame(self, robot: str, name: str) -> str:
        """A robot's frame `name`; `map` is the fleet's, never prefixed."""
        return f"{robot}/{name}" if self._prefix and name != "map" else name

    def _channel(self, topic: str, kind: str) -> Any:
        key = (topic, kind)
        ch = self._channels.get(key)
        if ch is None:
            import foxglove
            from foxglove import channels

            if kind == "json":
                ch = foxglove.Channel(topic, schema=STATUS_SCHEMA, context=self._ctx)
            else:
                ch = getattr(channels, f"{kind}Channel")(topic, context=self._ctx)
            self._channels[key] = ch
        return ch

    def _log(self, topic: str, kind: str, message: Any, stamp_ns: int) -> int:
        """Log `message` at `stamp_ns` made increasing for its topic; the log time used."""
        last = self._last_ns.get(topic)
        t = stamp_ns if last is None or stamp_ns > last else last + MIN_STEP_NS
        self._last_ns[topic] = t
        self._channel(topic, kind).log(message, log_time=t)
        self.counts[topic] = self.counts.get(topic, 0) + 1
        return t

    # --- messages ----------------------------------------------------------------------------

    def scan(self, robot: str, scan: Scan) -> None:
        """The scan's ranges as a LaserScan: its beams in order when they are equally spaced,
        else put on an equally spaced grid (`equal_spacing`)."""
        from foxglove.messages import LaserScan

        if len(scan) == 0:
            return
        ok = scan.valid & np.isfinite(scan.ranges_m)
        ranges = np.where(ok, scan.ranges_m, math.inf)
        beams = equal_spacing(scan.angles_rad, ranges, scan.intensities)
        if beams is None:
            return
        t = self._stamp(robot, "scan", scan.stamp_ns)
        msg = LaserScan(
            timestamp=_timestamp(t),
            frame_id=self.frame(robot, "laser"),
            start_angle=beams.start_rad,
            end_angle=beams.end_rad,
            ranges=beams.ranges_m.tolist(),
            intensities=[] if beams.intensities is None else beams.intensities.tolist(),
        )
        self._log(_topic(robot, "scan"), "LaserScan", msg, t)

    def points(self, robot: str, stamp_ns: int, xy: FloatArray) -> None:
        """A scan's points (n × 2, m, laser frame) as a PointCloud: what a live daemon sends
        of its scans (thinned, `corners.points`), where a log's full scan is a LaserScan."""
        from foxglove.messages import PackedElementField, PackedElementFieldNumericType, PointCloud

        if xy.shape[0] == 0:
            return
        t = self._stamp(robot, "points", stamp_ns)
        f32 = PackedElementFieldNumericType.Float32
        msg = PointCloud(
            timestamp=_timestamp(t),
            frame_id=self.frame(robot, "laser"),
            pose=_pose3(Pose2()),
            point_stride=8,
            fields=[
                PackedElementField(name="x", offset=0, type=f32),
                PackedElementField(name="y", offset=4, type=f32),
            ],
            data=np.ascontiguousarray(xy, dtype="<f4").tobytes(),
        )
        self._log(_topic(robot, "points"), "PointCloud", msg, t)

    def pose(
        self,
        robot: str,
        stamp_ns: int,
        base: Pose2,
        mount: Pose2 = Pose2(),  # noqa: B008 (frozen)
        frame: str = "odom",
    ) -> None:
        """The robot (base_link) in `frame` (odom; map when the daemon is localised in one): a
        PoseInFrame and the transforms frame → base_link → laser (`mount`)."""
        from foxglove.messages import FrameTransform, FrameTransforms, PoseInFrame

        t = self._stamp(robot, "pose", stamp_ns)
        odom, base_link = self.frame(robot, frame), self.frame(robot, "base_link")
        msg = PoseInFrame(timestamp=_timestamp(t), frame_id=odom, pose=_pose3(base))
        self._log(_topic(robot, "pose"), "PoseInFrame", msg, t)
        transforms = []
        for parent, child, p in (
            (odom, base_link, base),
            (base_link, self.frame(robot, "laser"), mount),
        ):
            transforms.append(
                FrameTransform(
                    timestamp=_timestamp(t),
                    parent_frame_id=parent,
                    child_frame_id=child,
                    translation=_vector3(p),
                    rotation=_quaternion(p),
                )
            )
        self._log("/tf", "FrameTransforms", FrameTransforms(transforms=transforms), t)

    def features(
        self,
        robot: str,
        stamp_ns: int,
        segments: FloatArray,
        corners: FloatArray,
        matched: np.ndarray,
    ) -> None:
        """The scan's lines ((k, 2, 2) end points) and corners ((m, ≥2), `matched` flags) as
        one scene entity in the laser frame, replacing the previous one."""
        from foxglove.messages import (
            Color,
            LinePrimitive,
            LinePrimitiveLineType,
            Point3,
            SceneEntity,
            SceneUpdate,
            SpherePrimitive,
            Vector3,
        )

        t = self._stamp(robot, "features", stamp_ns)
        lines = []
        if len(segments):
            pts = [Point3(x=float(x), y=float(y), z=0.0) for x, y in segments.reshape(-1, 2)]
            lines.append(
                LinePrimitive(
                    type=LinePrimitiveLineType.LineList,
                    pose=_pose3(Pose2()),
                    thickness=LINE_WIDTH_M,
                    points=pts,
                    color=Color(r=LINE_RGBA[0], g=LINE_RGBA[1], b=LINE_RGBA[2], a=LINE_RGBA[3]),
                )
            )
        spheres = []
        for (x, y), m in zip(corners[:, :2].tolist(), np.asarray(matched).tolist(), strict=True):
            r, g, b, a = MATCHED_RGBA if m else UNMATCHED_RGBA
            spheres.append(
                SpherePrimitive(
                    pose=_pose3(Pose2(x, y, 0.0)),
                    size=Vector3(x=CORNER_SIZE_M, y=CORNER_SIZE_M, z=CORNER_SIZE_M),
                    color=Color(r=r, g=g, b=b, a=a),
                )
            )
        entity = SceneEntity(
            timestamp=_timestamp(t),
            frame_id=self.frame(robot, "laser"),
            id="features",
            lines=lines,
            spheres=spheres,
        )
        self._log(_topic(robot, "features"), "SceneUpdate", SceneUpdate(entities=[entity]), t)

    def status(self, robot: str, stamp_ns: int, message: dict[str, Any]) -> None:
        """A status message, as JSON."""
        self._log(_topic(robot, "status"), "json", message, self._stamp(robot, "status", stamp_ns))

    def grid(self, m: Map, stamp_ns: int, *, link_odom: bool = True) -> None:
        """The map's occupancy grid (once), in frame `map`; with `link_odom`, map → odom as
        identity on /tf_static (the map frame is the first pose of the run that built it: the
        same log's odom). A live recording leaves it out: a localised daemon's poses are in
        `map` already, and an unlocalised one's odom is not the map's."""
        from foxglove.messages import (
            FrameTransform,
            FrameTransforms,
            Grid,
            PackedElementField,
            PackedElementFieldNumericType,
            Vector2,
        )

        if self._map_written:
            return
        self._map_written = True
        g = m.grid
        cols = g.cells.shape[1]
        x0, y0, yaw = g.origin
        msg = Grid(
            timestamp=_timestamp(stamp_ns),
            frame_id="map",
            pose=_pose3(Pose2(x0, y0, yaw)),
            column_count=cols,
            cell_size=Vector2(x=g.resolution_m, y=g.resolution_m),
            row_stride=cols,
            cell_stride=1,
            fields=[
                PackedElementField(
                    name="occupancy", offset=0, type=PackedElementFieldNumericType.Int8
                )
            ],
            data=np.ascontiguousarray(g.cells, dtype=np.int8).tobytes(),  # row 0 at the origin
        )
        self._log("/map", "Grid", msg, stamp_ns)
        if not link_odom:
            return
        tf = FrameTransform(
            timestamp=_timestamp(stamp_ns),
            parent_frame_id="map",
            child_frame_id="odom",
            translation=_vector3(Pose2()),
            rotation=_quaternion(Pose2()),
        )
        self._log("/tf_static", "FrameTransforms", FrameTransforms(transforms=[tf]), stamp_ns)

    def _stamp(self, robot: str, what: str, stamp_ns: int) -> int:
        """The log time `stamp_ns` will get on its topic (increasing)."""
        topic = _topic(robot, what)
        last = self._last_ns.get(topic)
        return stamp_ns if last is None or stamp_ns > last else last + MIN_STEP_NS

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> McapRecording:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class LogRecording:
    """`lidarloc eval --mcap`: each scan of a log with the estimator's pose, lines and corners.

    Use as a context manager around the estimator's run (it taps the robust estimator's feature
    extraction while open); `add` after each update.

    Args:
        path: the MCAP file.
        robot: the name under `/robots/` (the log's name).
        mode: the estimator mode ("robust" taps the lines; "paper" refits them).
        map_: a map to write as a grid, or None.
    """

    def __init__(self, path: Path, *, robot: str, mode: str, map_: Map | None = None) -> None:
        from daemon.plots.found import FeatureTap

        self.robot = robot
        self.mode = mode
        self._map = map_
        self._tap = FeatureTap()
        self._rec: McapRecording | None = None
        self._path = Path(path)

    def __enter__(self) -> LogRecording:
        self._rec = McapRecording(self._path)
        if self.mode == "robust":
            self._tap.__enter__()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._tap.__exit__(exc_type, exc, tb)
        if self._rec is not None:
            self._rec.close()

    @property
    def counts(self) -> dict[str, int]:
        return dict(self._rec.counts) if self._rec is not None else {}

    def add(self, scan: Scan, estimate: PoseEstimate, mount: Pose2) -> None:
        """One scan: its ranges, the pose (laser in odom → base_link), lines and corners."""
        from daemon.plots.found import corners_of, paper_segments, robust_segments, valid_points

        rec = self._rec
        assert rec is not None, "use LogRecording as a context manager"
        if self._map is not None:
            rec.grid(self._map, scan.stamp_ns)
        features = self._tap.take() if self.mode == "robust" else None
        segments = (
            robust_segments(features)
            if self.mode == "robust"
            else paper_segments(valid_points(scan))
        )
        corners, matched = corners_of(estimate)
        rec.scan(self.robot, scan)
        rec.pose(self.robot, scan.stamp_ns, estimate.pose.compose(mount.inverse()), mount)
        rec.features(self.robot, scan.stamp_ns, segments, corners, matched)


# Beams off an equal spacing by more than this share of a beam are put on a grid: a LaserScan
# places beam i at start + i·(end − start)/(n − 1), and cannot say otherwise.
MAX_SPACING_ERROR_BEAMS = 0.1
MAX_GRID_FACTOR = 4  # a grid never has more than this many cells per beam


@dataclass(frozen=True, slots=True)
class EqualBeams:
    """Beams at start_rad + i·(end_rad − start_rad)/(n − 1), i = 0…n−1 (what a LaserScan says).

    Attributes:
        start_rad, end_rad: the first and last beams' angles (end < start for a sweep that turns
            clockwise in the laser frame, as a RPLIDAR's does).
        ranges_m: (n,), +inf for no return.
        intensities: (n,) or None.
        error_beams: the largest distance of a beam from where it is drawn, in beams (0 when
            the beams were equally spaced already; at most 0.5 on a grid).
    """

    start_rad: float
    end_rad: float
    ranges_m: FloatArray
    intensities: FloatArray | None
    error_beams: float


def equal_spacing(
    angles_rad: FloatArray, ranges_m: FloatArray, intensities: FloatArray | None = None
) -> EqualBeams | None:
    """The beams as a LaserScan can hold them; None when no angle is finite.

    Beams already equally spaced (within `MAX_SPACING_ERROR_BEAMS` of a beam: a log's, a
    Hokuyo's) are kept as they are, in order. Otherwise (a spinning lidar's beams, whose angles
    are those of its samples and whose count varies) each beam goes to the nearest cell of a
    grid at the sweep's median spacing, from its first beam's angle to its last, so that none is
    drawn more than half a cell from where it points; when two beams share a cell the nearer
    range is kept (the obstacle), and a cell that no beam hit has no return (+inf).
    """
    keep = np.isfinite(angles_rad)
    if not keep.any():
        return None
    angles = np.unwrap(np.asarray(angles_rad, np.float64)[keep])
    ranges = np.asarray(ranges_m, np.float64)[keep]
    inten = None if intensities is None else np.asarray(intensities, np.float64)[keep]
    n = len(angles)
    start, end = float(angles[0]), float(angles[-1])
    if n == 1:
        return EqualBeams(start, end, ranges, inten, 0.0)
    step = (end - start) / (n - 1)
    if step != 0.0:
        off = np.abs(angles - (start + step * np.arange(n))) / abs(step)
        error = float(off.max())
        if error <= MAX_SPACING_ERROR_BEAMS:
            return EqualBeams(start, end, ranges, inten, error)
    diffs = np.diff(angles)
    grid = float(np.median(diffs))
    if grid == 0.0 or not math.isfinite(grid):  # no sweep to speak of: the beams in order
        return EqualBeams(start, end, ranges, inten, 0.0)
    cells = min(round((end - start) / grid), MAX_GRID_FACTOR * n) + 1
    if cells < 2:
        return EqualBeams(start, end, ranges, inten, 0.0)
    grid = (end - start) / (cells - 1)  # (cells ≥ 2: the sweep spans a cell at least)
    k = np.rint((angles - start) / grid).astype(np.int64)
    inside = (k >= 0) & (k < cells)
    out = np.full(cells, math.inf)
    # Write the farthest first, so that the nearest range in a cell is the one that stays.
    order = np.argsort(-ranges[inside], kind="stable")
    cell = k[inside][order]
    out[cell] = ranges[inside][order]
    out_inten = None
    if inten is not None:
        out_inten = np.zeros(cells)
        out_inten[cell] = inten[inside][order]
    error = (
        float(np.abs((angles[inside] - start) / grid - k[inside]).max()) if inside.any() else 0.0
    )
    return EqualBeams(start, start + grid * (cells - 1), out, out_inten, error)


def _topic(robot: str, what: str) -> str:
    return f"/robots/{robot}/{what}"


def _timestamp(stamp_ns: int) -> Any:
    from foxglove.messages import Timestamp

    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return Timestamp(sec=sec, nsec=nsec)


def _vector3(p: Pose2) -> Any:
    from foxglove.messages import Vector3

    return Vector3(x=p.x_m, y=p.y_m, z=0.0)


def _quaternion(p: Pose2) -> Any:
    """The rotation by θ about z."""
    from foxglove.messages import Quaternion

    half = 0.5 * p.theta_rad
    return Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))


def _pose3(p: Pose2) -> Any:
    from foxglove.messages import Pose

    return Pose(position=_vector3(p), orientation=_quaternion(p))


__all__ = ["EqualBeams", "LogRecording", "McapRecording", "equal_spacing"]
