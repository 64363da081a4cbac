"""The worker thread: scan → estimator → robot pose and corners → published messages.

The estimator is used from this thread only. Requests from other threads (set_pose) are queued
and applied before the next scan; each gets a `SetPoseTicket` that says, once the first pose from
the requested position is published (and is `latest_pose`), which `seq` that pose has. A pose
that is not finite is never published: the estimator is reset to the last good pose and the next
pose is flagged `discontinuity`.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from daemon.frames import MountTransform
from daemon.logging import get_logger
from daemon.odometry import OdometryInput
from daemon.pacing import Pacer
from daemon.slot import LatestSlot
from daemon.thread_names import name_os_thread
from estimator import Estimator
from estimator.scan import Scan
from estimator.types import Pose2, PoseEstimate, wrap_angle
from protocol.messages import (
    MAX_BEAM_ANGLE_RAD,
    MAX_INTENSITY,
    MAX_SCAN_BEAMS,
    MAX_SCAN_RANGE_M,
    Corner,
    Corners,
    Pose,
    PoseSource,
    Segment,
)
from protocol.messages import Scan as ScanMessage

if TYPE_CHECKING:
    from daemon.localisation import MapLocalisation

log = get_logger(__name__)

NON_FINITE = "estimator produced a non-finite pose"


class SetPoseTicket:
    """A set_pose request on its way through the worker; `done` is set (and `on_done` called, on
    the worker's or the requesting thread) exactly once, when it is settled:

    - `seq` is the seq of the first pose published from the requested position (it is the
      worker's `latest_pose` by then), or
    - `superseded`: a later request replaced it before a scan took it; it never applies.

    A scan whose update fails does not settle it: the request is applied again at the next scan.
    """

    def __init__(
        self, robot_pose: Pose2, on_done: Callable[[SetPoseTicket], None] | None = None
    ) -> None:
        self.robot_pose = robot_pose
        self.seq: int | None = None
        self.superseded = False
        self.done = threading.Event()
        self._on_done = on_done

    def _settle(self, seq: int | None) -> None:
        self.seq, self.superseded = seq, seq is None
        self.done.set()
        if self._on_done is not None:
            self._on_done(self)


class Worker:
    """Runs in its own thread (`run`); `latest_pose` and the counters are safe to read elsewhere.

    Args:
        robot: the robot id put in every message.
        estimator: the odometry; used from the worker thread only.
        slot: where the reader leaves scans.
        mount: laser-to-robot conversion.
        publish: called with (pose, corners) for each scan, on this thread.
        stop: set to end `run` within about 0.1 s.
        odometry: the wheel odometry input, if any: its snapshot goes into each update.
        localisation: with a map, the localiser the poses go through (`daemon.localisation`).
        points_hz: how many scans a second carry their points on `corners` (0: none).
        publish_scan: called with the whole scan of at most `scan_hz` scans a second, on this
            thread, after their pose is out (None or `scan_hz` 0: never).
    """

    def __init__(
        self,
        robot: str,
        estimator: Estimator,
        slot: LatestSlot[Scan],
        mount: MountTransform,
        publish: Callable[[Pose, Corners], None],
        stop: threading.Event,
        odometry: OdometryInput | None = None,
        localisation: MapLocalisation | None = None,
        points_hz: float = 0.0,
        publish_scan: Callable[[ScanMessage], None] | None = None,
        scan_hz: float = 0.0,
    ) -> None:
        self._robot = robot
        self._publish_scan = publish_scan if scan_hz > 0.0 else None
        self._scan_pacer = Pacer(scan_hz)
        self.scan_errors = 0
        self._last_scan_error = ""
        self._points_pacer = Pacer(points_hz)
        self._odometry = odometry
        self._localisation = localisation  # with a map: pose in `map`, odom on its own key
        self._estimator = estimator
        self._slot = slot
        self._mount = mount
        self._publish = publish
        self._stop = stop
        self._lock = threading.Lock()
        self._pending_pose: SetPoseTicket | None = None  # a set_pose waiting for the next scan
        self._applying: SetPoseTicket | None = None  # the set_pose of the scan in progress
        self._last_laser = Pose2()
        self._first = True
        self._flag_next = False
        # Read by other threads:
        self.seq = 0
        self.not_updated = 0
        self.errors = 0
        self.last_error = ""
        self.last_progress_s = time.monotonic()
        self.latest_pose: Pose | None = None
        self.compute_s: deque[float] = deque(maxlen=256)
        self.pipeline_s: deque[float] = deque(maxlen=256)  # hand-over → published, per scan
        self.recent_updated: deque[bool] = deque(maxlen=20)

    def request_set_pose(
        self, robot_pose: Pose2, on_done: Callable[[SetPoseTicket], None] | None = None
    ) -> SetPoseTicket:
        """Put the robot at `robot_pose` (odom) from the next scan on; any thread. A request not
        yet taken by a scan is superseded by a newer one (its ticket settles at once)."""
        ticket = SetPoseTicket(robot_pose, on_done)
        with self._lock:
            replaced, self._pending_pose = self._pending_pose, ticket
        if replaced is not None:
            replaced._settle(None)
        return ticket

    def run(self) -> None:
        """Take scans and publish until `stop` is set."""
        name_os_thread()  # its CPU is then told apart from outside (`top -H`)
        while not self._stop.is_set():
            self.last_progress_s = time.monotonic()
            item = self._slot.take(timeout_s=0.1)
            if item is None:
                continue
            try:
                self._process(item.value, item.discontinuity, item.put_s)
            except Exception as exc:  # an estimator bug on one scan must not stop the daemon
                self.errors += 1
                error = f"estimator: {exc}"
                if error != self.last_error:  # a trace per new error, not one per scan
                    log.exception("scan_failed", error=str(exc), errors=self.errors)
                self.last_error = error
                self.recent_updated.append(False)
                self._requeue_set_pose()
                self._restart_from(self._last_laser)

    def _process(self, scan: Scan, gap: bool, put_s: float) -> None:
        with self._lock:
            pending, self._pending_pose = self._pending_pose, None
        self._applying = pending
        if pending is not None and self._localisation is not None:
            self._localisation.hint(self._mount.laser_pose(pending.robot_pose))  # checked
        elif pending is not None:
            self._restart_from(self._mount.laser_pose(pending.robot_pose))
        elif gap and not self._first:
            self._restart_from(self._last_laser)  # continue from where the gap began
        discontinuity, self._flag_next = self._flag_next, False

        odometry = self._odometry
        track = odometry.snapshot() if odometry is not None else None
        est = self._estimator.update(scan, odometry=track)
        if not est.pose.is_finite():
            self.compute_s.append(est.compute_s)
            self.errors += 1
            if self.last_error != NON_FINITE:  # one line per episode, not one per scan
                log.error("non_finite_pose", seq=self.seq, errors=self.errors)
            self.last_error = NON_FINITE
            self.recent_updated.append(False)
            self._requeue_set_pose()
            self._restart_from(self._last_laser)
            return
        self._last_laser = est.pose
        self._first = False
        self.recent_updated.append(est.updated)
        if not est.updated:
            self.not_updated += 1
        if odometry is not None:
            odometry.count(est.odometry_fused, est.lidar_rejected)
        odom_pose = None
        if self._localisation is not None:
            odom_pose = self._pose_message(est, discontinuity, scan.seq)  # for the odom key
            est = self._localisation.process(scan, est)
        pose = self._pose_message(est, discontinuity, scan.seq)
        # (paced by the scans' own stamps: an even share of them, see daemon.pacing)
        points = scan_points(scan) if self._points_pacer.take(scan.stamp_ns * 1e-9) else []
        corners = self._corners_message(est, points)
        if self._localisation is not None:
            pose = self._localisation.map_pose(pose)
        self.latest_pose = pose
        self.seq += 1
        self._publish(pose, corners)
        if self._localisation is not None and odom_pose is not None:
            self._localisation.publish_odom(odom_pose)
        self.pipeline_s.append(time.monotonic() - put_s)
        applied, self._applying = self._applying, None
        if applied is not None:
            applied._settle(pose.seq)  # after latest_pose: a pose query now returns ≥ seq
        # The pose is out: now the work the update left for the next (a new keyframe's index).
        t0 = time.perf_counter()
        self._estimator.finish()
        self.compute_s.append(est.compute_s + time.perf_counter() - t0)
        if self._publish_scan is not None:
            self._send_scan(scan, pose)

    def _send_scan(self, scan: Scan, pose: Pose) -> None:
        publish = self._publish_scan
        if publish is None:
            return
        # Paced by the scans' own times (sensor time, steady), not by when the worker gets to
        # them: a scan that waited behind a slow one does not make the next one early.
        if not self._scan_pacer.take(scan.stamp_ns * 1e-9):
            return
        try:
            publish(scan_message(self._robot, pose.seq, pose.stamp_ns, scan))
        except Exception as exc:  # the scan is extra: it must never cost the estimator a reset
            self.scan_errors += 1
            error = f"{type(exc).__name__}: {exc}"
            if error != self._last_scan_error:  # one line per new error, not one per scan
                log.warning("scan_not_published", error=error, seq=pose.seq)
            self._last_scan_error = error

    def _requeue_set_pose(self) -> None:
        # The scan that took a set_pose gave no pose: apply it again at the next one (unless a
        # newer request came meanwhile, which then supersedes it).
        ticket, self._applying = self._applying, None
        if ticket is None:
            return
        with self._lock:
            newer = self._pending_pose
            if newer is None:
                self._pending_pose = ticket
        if newer is not None:
            ticket._settle(None)

    def _restart_from(self, laser_pose: Pose2) -> None:
        self._estimator.reset(laser_pose)
        self._flag_next = True  # the next pose does not follow from the previous one

    def _pose_message(self, est: PoseEstimate, discontinuity: bool, scan_seq: int) -> Pose:
        robot = self._mount.robot_pose(est.pose)
        vx, vy, omega = self._mount.robot_velocity(est.velocity)
        cov = self._mount.robot_covariance(est.pose, np.asarray(est.covariance, dtype=np.float64))
        # exactly symmetric on the wire, whatever the float noise: 0.5 · (C + Cᵀ), element by
        # element on Python floats (the same IEEE operations as numpy's, without its calls)
        c = cov.tolist()
        covariance = [0.5 * (c[i][j] + c[j][i]) for i in range(3) for j in range(3)]
        if not all(math.isfinite(v) for v in covariance):
            covariance = [0.0] * 9
            covariance[0] = covariance[4] = covariance[8] = 1e6  # unknown, not NaN
        return Pose(
            robot=self._robot,
            seq=self.seq,
            stamp_ns=int(est.stamp_ns),
            x=float(robot.x_m),
            y=float(robot.y_m),
            theta=wrap_angle(float(robot.theta_rad)),
            vx=_finite(vx),
            vy=_finite(vy),
            omega=_finite(omega),
            covariance=covariance,
            corners_seen=int(est.corners_seen),
            corners_matched=int(est.corners_matched),
            residual_m=_finite(est.residual_m),
            degenerate=bool(est.degenerate),
            updated=bool(est.updated),
            discontinuity=discontinuity,
            scan_seq=int(scan_seq),
            source=pose_source(est),
        )

    def _corners_message(self, est: PoseEstimate, points: list[tuple[float, float]]) -> Corners:
        return Corners(
            robot=self._robot,
            seq=self.seq,
            stamp_ns=int(est.stamp_ns),
            corners=[
                Corner(x=float(c.x_m), y=float(c.y_m), angle=float(c.angle_rad), matched=c.matched)
                for c in est.corners
                if math.isfinite(c.x_m) and math.isfinite(c.y_m) and math.isfinite(c.angle_rad)
            ],
            lines=[
                Segment(x1=x1, y1=y1, x2=x2, y2=y2)
                for x1, y1, x2, y2 in np.round(est.lines, 4).tolist()
                if all(map(math.isfinite, (x1, y1, x2, y2)))
            ],
            points=points,
        )


MAX_POINTS = 360  # what a monitor draws of a scan: every beam of a 360-beam lidar


def scan_points(scan: Scan) -> list[tuple[float, float]]:
    """The scan's valid points (x, y) in the laser frame, mm-rounded, thinned evenly to at
    most `MAX_POINTS`."""
    ok = scan.valid & np.isfinite(scan.ranges_m) & np.isfinite(scan.angles_rad)
    r, a = scan.ranges_m[ok], scan.angles_rad[ok]
    step = max(1, -(-len(r) // MAX_POINTS))
    r, a = r[::step], a[::step]
    xy = np.round(np.column_stack([r * np.cos(a), r * np.sin(a)]), 3)
    return [(x, y) for x, y in xy.tolist()]


def scan_message(robot: str, seq: int, stamp_ns: int, scan: Scan) -> ScanMessage:
    """The scan as the wire's `scan` message: every beam in acquisition order, float32.

    A beam the driver marked invalid, or whose range is not finite, non-positive or beyond a
    kilometre, gets range 0.0 (no return); a beam with no finite angle is left out (it points
    nowhere). A scan of more than `MAX_SCAN_BEAMS` beams is thinned evenly to fit.
    """
    angles = np.asarray(scan.angles_rad, dtype=np.float64)
    ranges = np.asarray(scan.ranges_m, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        keep = np.isfinite(angles) & (np.abs(angles) <= MAX_BEAM_ANGLE_RAD)
        usable = (
            np.asarray(scan.valid, dtype=bool)
            & np.isfinite(ranges)
            & (ranges > 0.0)
            & (ranges <= MAX_SCAN_RANGE_M)
        )
    ranges = np.where(usable, ranges, 0.0)
    intensities = scan.intensities
    if intensities is not None and np.shape(intensities) != angles.shape:
        intensities = None  # not one per beam: not the sensor's, whatever they are
    if intensities is not None:
        intensities = np.asarray(intensities, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            finite = np.isfinite(intensities) & (np.abs(intensities) <= MAX_INTENSITY)
        intensities = np.where(finite, intensities, 0.0)[keep]
    angles, ranges = angles[keep], ranges[keep]
    step = max(1, -(-len(angles) // MAX_SCAN_BEAMS))
    if step > 1:
        angles, ranges = angles[::step], ranges[::step]
        intensities = None if intensities is None else intensities[::step]
    sweep_s = 0.0
    if scan.time_offsets_s is not None and len(scan.time_offsets_s):
        last_s = float(np.max(scan.time_offsets_s))
        sweep_s = min(last_s, 10.0) if math.isfinite(last_s) and last_s > 0.0 else 0.0
    max_range = float(scan.max_range_m)
    return ScanMessage(
        robot=robot,
        seq=seq,
        stamp_ns=int(stamp_ns),
        scan_seq=int(scan.seq),
        angles_rad=angles.astype("<f4").tobytes(),
        ranges_m=ranges.astype("<f4").tobytes(),
        intensities=b"" if intensities is None else intensities.astype("<f4").tobytes(),
        range_max_m=min(max(max_range, 0.0), MAX_SCAN_RANGE_M) if math.isfinite(max_range) else 0.0,
        sweep_s=sweep_s,
    )


def pose_source(est: PoseEstimate) -> PoseSource:
    """What carried the pose: the lidar, lidar and odometry fused, the odometry, or neither."""
    if est.lidar_rejected or (est.odometry_fused and not est.updated):
        return "odometry"
    if not est.updated:
        return "predicted"
    return "fused" if est.odometry_fused else "lidar"


def _finite(value: float) -> float:
    value = float(value)
    return value if math.isfinite(value) else 0.0
