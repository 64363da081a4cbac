"""The daemon itself: one Zenoh session, three threads, supervision and clean shutdown.

    reader thread   driver.read_scans() → LatestSlot (latest-only; drops counted); reopens the
                    device with backoff while `status.state` says no_device
    worker thread   LatestSlot → estimator → robot pose + corners → publishers
    main thread     signals (via `stop`), status at 1 Hz and on every state change, the systemd
                    watchdog (pinged only while reader and worker make progress), thread health

Everything declared on the session (publishers, queryables, the liveliness token) is declared
once here and undeclared in reverse order before the session closes.
"""

from __future__ import annotations

import faulthandler
import gc
import math
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

import msgspec
import zenoh

from daemon import sdnotify
from daemon.config import Config, EstimatorConfig, odometry_key, odometry_source
from daemon.device import Device
from daemon.frames import MountTransform
from daemon.logging import get_logger
from daemon.odometry import OdometryInput
from daemon.reader import Reader
from daemon.slot import LatestSlot
from daemon.wallclock import EpochClock
from daemon.worker import SetPoseTicket, Worker
from daemon.zenoh_session import error_text, open_session, session_dict
from estimator import Estimator, kernels, make_estimator
from estimator.scan import Scan
from estimator.types import Pose2, wrap_angle
from protocol.codec import Codec, CodecError
from protocol.keys import robot_keys
from protocol.messages import (
    Corners,
    Counters,
    ErrorReply,
    LocalizationStatus,
    OdometryState,
    OdometryStatus,
    Pose,
    SetPoseReply,
    State,
    Status,
    ZenohStatus,
)
from protocol.messages import Scan as ScanMessage

if TYPE_CHECKING:
    from daemon.localisation import MapLocalisation
    from drivers.driver import LidarDriver

log = get_logger(__name__)
# A message published with its scan's stamp:
_Stamped = TypeVar("_Stamped", Pose, Corners, ScanMessage)

MAX_REQUEST_BYTES = 4096  # a set_pose request is ~50 bytes; anything far bigger is refused unread
JOIN_TIMEOUT_S = 1.5  # shutdown must finish within 2 s of SIGTERM
# A shutdown still running this long after the signal is stuck: every thread's stack goes to
# stderr (the journal), so the cause of a stop that systemd ends with SIGKILL can be read.
SHUTDOWN_DUMP_S = 3.0
LINK_CHECK_PERIOD_S = 0.5  # how often the session's links to routers and peers are looked at
# A router restart takes a second or two and the session retries every second at most: only a
# longer outage (or a router never reached since start) is worth a warning.
UNREACHABLE_WARN_S = 3.0
# A set_pose is answered once the first pose from the new position is published (one scan,
# 0.1 s at 10 Hz). With no scan for this long (no device, a stalled one) it is answered anyway,
# "not applied yet": it stays queued and applies at the next scan.
SET_POSE_REPLY_S = 1.0


@dataclass(eq=False, slots=True)
class _WaitingSetPose:
    """A set_pose query kept open until its pose is published (or SET_POSE_REPLY_S passes)."""

    query: zenoh.Query
    reply: SetPoseReply  # the accepted pose; `applied` and `seq` are filled in when answering
    deadline_s: float
    ticket: SetPoseTicket | None = None


def build_estimator(config: EstimatorConfig) -> Estimator:
    """The estimator of `[estimator]`, with the robot's physical limits in robust mode."""
    if config.mode == "robust":
        from estimator.params import MotionParams, RobustParams
        from estimator.robust import RobustEstimator

        motion = MotionParams(
            max_speed_mps=config.max_speed_mps, max_yaw_rate_rps=config.max_yaw_rate_rps
        )
        return RobustEstimator(RobustParams(motion=motion))
    return make_estimator(config.mode)


class Daemon:
    """Serves one robot's lidarloc keys until `stop` is set.

    Args:
        config: the effective configuration.
        device: the lidar to read.
        stop: set (by a signal handler) to shut down.
        version: reported in status.
        estimator: the worker's estimator; by default `build_estimator(config.estimator)`.
    """

    def __init__(
        self,
        config: Config,
        device: Device,
        stop: threading.Event,
        version: str,
        estimator: Estimator | None = None,
        clock: EpochClock | None = None,
    ) -> None:
        self.config = config
        self.device = device
        # Scans are stamped on the monotonic clock (plus a fixed epoch), published stamps on
        # the wall clock: a wall-clock step moves the published epoch once, never a pose.
        self.clock = clock or EpochClock()
        self.stop = stop
        self.version = version
        self.keys = robot_keys(config.robot.id)
        self.codec = Codec(config.zenoh.encoding)
        self.started_s = time.monotonic()
        # Counted by the worker (poses, corners) and the main thread (status): `+=` is not atomic.
        self._publish_errors_lock = threading.Lock()
        self._publish_errors = 0
        self.stopping = False
        self.loaded = False  # READY said: the kernels are in (until then the state is "starting")
        self._slot: LatestSlot[Scan] = LatestSlot()
        mount = config.lidar.mount
        mount_pose = Pose2(mount.x, mount.y, mount.yaw)
        self._mount = (mount.x, mount.y, mount.yaw)
        self.reader = Reader(
            self._make_driver, self._slot, device.port, config.daemon, stop, device.device_error
        )
        self.odometry: OdometryInput | None = None
        if odometry_source(config) == "zenoh":
            # Twice the physical limits: a sample beyond them is a glitch, not a fast robot
            # (the margin absorbs jitter in the base's own stamps).
            self.odometry = OdometryInput(
                odometry_key(config),
                config.odometry,
                mount_pose,
                max_speed_mps=2.0 * config.estimator.max_speed_mps,
                max_yaw_rate_rps=2.0 * config.estimator.max_yaw_rate_rps,
                codec=self.codec,
                to_steady_ns=self.clock.to_steady_ns,
            )
        self.localisation: MapLocalisation | None = None
        if config.map.file:
            from daemon.localisation import MapLocalisation

            self.localisation = MapLocalisation(config, self.keys, self.codec)
        self.worker = Worker(
            config.robot.id,
            estimator if estimator is not None else build_estimator(config.estimator),
            self._slot,
            MountTransform(mount_pose),
            self._publish_scan,
            stop,
            self.odometry,
            localisation=self.localisation,
            points_hz=config.daemon.points_hz,
            publish_scan=self._publish_laser_scan,
            scan_hz=config.daemon.scan_hz,
        )
        self._pose_pub: Any = None
        self._corners_pub: Any = None
        self._status_pub: Any = None
        self._scan_pub: Any = None  # declared only with `[daemon] scan_hz`
        # The last pose's stamp, steady and as published (worker thread only): its scan goes
        # out later, and must carry the very stamp its pose did, whatever the clock did since.
        self._pose_stamps_ns = (-1, -1)
        merged = session_dict(config.zenoh)
        # (A router's endpoints may be a map by mode; a daemon is a peer or a client.)
        connect, listen = merged["connect"].get("endpoints", []), merged["listen"].get("endpoints")
        self.connect: list[str] = [str(e) for e in connect] if isinstance(connect, list) else []
        # A link from one of these ports was opened by a remote (a peer connecting in); any other
        # link is one the session opened itself, to a `connect` endpoint.
        self._listen_ports = {_port(str(e)) for e in listen} if isinstance(listen, list) else set()
        self.zenoh_status = ZenohStatus(connect=list(self.connect))
        self._session: zenoh.Session | None = None
        self._unlinked_since_s: float | None = None  # since when `connect` is unreachable
        self._unreachable_warned = False
        self._set_pose_lock = threading.Lock()  # the Zenoh, worker and main threads answer
        self._waiting_set_poses: list[_WaitingSetPose] = []

    def _make_driver(self) -> LidarDriver:
        """The device's driver, stamping its reads with the daemon's steady epoch clock."""
        factory: Callable[..., LidarDriver] = self.device.make_driver  # make_driver(**options)
        return factory(clock_ns=self.clock.now_ns)

    # -- lifetime ------------------------------------------------------------------------------

    def serve(self) -> int:
        """Open the session, run until `stop`, shut down cleanly; the process exit code.

        Raises:
            ConfigError: the Zenoh configuration is refused.
        """
        session = open_session(self.config.zenoh)
        self._session = session
        try:
            with self._declared(session):
                return self._main_loop()
        finally:
            session.close()  # type: ignore[no-untyped-call]
            faulthandler.cancel_dump_traceback_later()
            log.info("stopped")

    @contextmanager
    def _declared(self, session: zenoh.Session) -> Iterator[None]:
        encoding = zenoh.Encoding(self.codec.encoding)
        drop = zenoh.CongestionControl.DROP  # a slow subscriber must never stall the worker
        self._pose_pub = session.declare_publisher(
            self.keys.pose,
            encoding=encoding,
            congestion_control=drop,
            priority=zenoh.Priority.DATA_HIGH,
            express=True,
        )
        self._corners_pub = session.declare_publisher(
            self.keys.corners, encoding=encoding, congestion_control=drop, express=True
        )
        self._status_pub = session.declare_publisher(
            self.keys.status, encoding=encoding, congestion_control=drop
        )
        if self.config.daemon.scan_hz > 0.0:
            # Below the poses' priority: a link that is short of bandwidth drops scans first.
            self._scan_pub = session.declare_publisher(
                self.keys.scan,
                encoding=encoding,
                congestion_control=drop,
                priority=zenoh.Priority.DATA_LOW,
            )
        queryables = [
            session.declare_queryable(self.keys.pose, self._on_pose_query, complete=True),
            session.declare_queryable(self.keys.status, self._on_status_query, complete=True),
            session.declare_queryable(self.keys.set_pose, self._on_set_pose, complete=True),
        ]
        token = session.liveliness().declare_token(self.keys.alive)
        if self.odometry is not None:
            self.odometry.declare(session)
        undeclare_map = (
            self.localisation.declare(session, self._on_wall_clock)
            if self.localisation is not None
            else None
        )
        stop_side = self.device.side_publisher(session) if self.device.side_publisher else None
        threads = [
            threading.Thread(target=self.reader.run, name="lidarloc-reader", daemon=True),
            threading.Thread(target=self.worker.run, name="lidarloc-worker", daemon=True),
        ]
        for thread in threads:
            thread.start()
        self._threads = threads
        try:
            yield
        finally:
            faulthandler.dump_traceback_later(SHUTDOWN_DUMP_S, file=sys.stderr)
            self.stopping = True
            self.stop.set()
            sdnotify.stopping("stopping")
            self._slot.close()
            for thread in threads:
                thread.join(JOIN_TIMEOUT_S / len(threads))
                if thread.is_alive():
                    log.warning("thread_not_joined", thread=thread.name)
            self._answer_waiting_set_poses(math.inf)
            self._publish_status()  # the last word: state "stopping"
            if stop_side is not None:
                stop_side()
            if undeclare_map is not None:
                undeclare_map()
            if self.odometry is not None:
                self.odometry.undeclare()
            token.undeclare()  # type: ignore[no-untyped-call]
            for queryable in queryables:
                queryable.undeclare()  # type: ignore[no-untyped-call]
            if self._scan_pub is not None:
                self._scan_pub.undeclare()
            for publisher in (self._status_pub, self._corners_pub, self._pose_pub):
                publisher.undeclare()

    def _main_loop(self) -> int:
        cfg = self.config.daemon
        watchdog_s = sdnotify.watchdog_interval_s()
        state = self.state()
        self._publish_status(state)
        # The kernels may still be loading on their own thread (`lidarloc run` starts them while
        # the device and the session come up): READY, and the watchdog's pings, wait for them,
        # so that a cold compile counts against systemd's start timeout, not its watchdog.
        if kernels.wait_prepared(0.0):
            self._ready()
        log.info(
            "started",
            robot=self.config.robot.id,
            device=self.device.label,
            keys=self.keys.all,
            encoding=self.codec.encoding,
            watchdog_s=watchdog_s,
            odometry=self.odometry.key if self.odometry is not None else "none",
            connect=self.connect,
        )
        odometry_state = self._odometry_state()
        odometry_logged_s = -math.inf
        next_status_s = time.monotonic() + cfg.status_period_s
        next_ping_s = time.monotonic()
        next_link_check_s = time.monotonic()
        while not self.stop.wait(0.05):
            now_s = time.monotonic()
            if not self.loaded and kernels.wait_prepared(0.0):
                self._ready()
            if self.clock.check() is not None:  # logged there, once
                next_status_s = now_s  # and in the next status, at once
            self._answer_waiting_set_poses(now_s)
            if now_s >= next_link_check_s:
                next_link_check_s = now_s + LINK_CHECK_PERIOD_S
                if self._watch_links(now_s):
                    next_status_s = now_s  # linked or unlinked: tell subscribers at once
            new_state = self.state()
            if new_state != state:
                log.info("state_changed", old=state, new=new_state, error=self.reader.last_error)
                state = new_state
                sdnotify.status(self._status_line(state))
                next_status_s = now_s  # tell subscribers at once, not at the next tick
            new_odometry_state = self._odometry_state()
            if new_odometry_state != odometry_state:
                # A base slower than stale_s flips ok/stale every sample: log at most every 10 s.
                quiet = now_s - odometry_logged_s < 10.0
                (log.debug if quiet else log.info)(
                    "odometry_state_changed", old=odometry_state, new=new_odometry_state
                )
                odometry_logged_s = odometry_logged_s if quiet else now_s
                odometry_state = new_odometry_state
                next_status_s = now_s
            if now_s >= next_status_s:
                self._publish_status(state)
                next_status_s = now_s + cfg.status_period_s
            if self.loaded and watchdog_s is not None and now_s >= next_ping_s:
                if self.healthy(now_s):
                    sdnotify.watchdog()
                next_ping_s = now_s + watchdog_s
            dead = [t.name for t in self._threads if not t.is_alive()]
            # A thread that ended because a signal set `stop` meanwhile (the reader leaves its
            # backoff at once) has not died: this loop is about to end with 0.
            if dead and not self.stop.is_set():
                log.error("thread_died", threads=dead)
                return 1
        return 0

    def _ready(self) -> None:
        """Everything is loaded: say READY, and freeze the heap.

        What is loaded by now (numba and its kernels, Zenoh, numpy: ~10⁵ objects) lives as long
        as the process. Out of the collector's sight, a full collection, which stalls every
        thread, takes 0.01 ms instead of ~0.1 s.
        """
        gc.collect()
        gc.freeze()
        self.loaded = True
        sdnotify.ready(self._status_line(self.state()))

    def healthy(self, now_s: float) -> bool:
        """Reader and worker both made progress within `daemon.stall_s` (the watchdog rule)."""
        stall_s = self.config.daemon.stall_s
        return (
            now_s - self.reader.last_progress_s < stall_s
            and now_s - self.worker.last_progress_s < stall_s
        )

    # -- state and status ----------------------------------------------------------------------

    def state(self) -> State:
        """ok, degraded, no_device, starting or stopping, from what the threads report."""
        if self.stopping:
            return "stopping"
        if not self.reader.device_open:
            return "no_device"
        if not self.loaded:
            return "starting"  # the kernels still load (a cold compile): no pose yet
        now_s = time.monotonic()
        last_scan_s = self.reader.last_scan_s
        if last_scan_s is None:
            opened_s = self.reader.opened_at_s or now_s
            return "starting" if now_s - opened_s < self.config.daemon.gap_s else "degraded"
        if now_s - last_scan_s > self.config.daemon.gap_s:
            return "degraded"  # the device is open but silent
        recent = list(self.worker.recent_updated)
        if recent and sum(recent) < len(recent) / 2:
            return "degraded"  # scans arrive but the estimator cannot use most of them
        return "ok"

    def _watch_links(self, now_s: float) -> bool:
        """Look at the session's links (main thread; status reads the copy kept here); log when
        the `connect` endpoints stay unreachable, and when they are reached. True if
        `connected` changed."""
        assert self._session is not None, "serve() opened it"
        info = self._session.info
        routers, peers = len(info.routers_zid()), len(info.peers_zid())
        outgoing = [k for k in info.links() if _port(str(k.src)) not in self._listen_ports]
        was_connected = self.zenoh_status.connected
        self.zenoh_status = ZenohStatus(
            connect=list(self.connect), connected=bool(outgoing), routers=routers, peers=peers
        )
        if not self.connect:
            return False  # it only listens: nothing to reach, nothing to warn about
        if self.zenoh_status.connected:
            if self._unreachable_warned or not was_connected:
                log.info("zenoh_connected", connect=self.connect, routers=routers, peers=peers)
            self._unlinked_since_s, self._unreachable_warned = None, False
        else:
            if self._unlinked_since_s is None:
                self._unlinked_since_s = now_s
            unlinked_s = now_s - self._unlinked_since_s
            if not self._unreachable_warned and unlinked_s >= UNREACHABLE_WARN_S:
                # Said once per outage: the session keeps retrying in the background.
                log.warning("zenoh_unreachable", connect=self.connect, for_s=round(unlinked_s, 1))
                self._unreachable_warned = True
        return was_connected != self.zenoh_status.connected

    def _odometry_state(self) -> OdometryState:
        return self.odometry.state if self.odometry is not None else "none"

    def _status_line(self, state: State) -> str:
        error = self.reader.last_error if state == "no_device" else ""
        return f"{state}: {self.device.label}" + (f" ({error})" if error else "")

    def status(self, state: State | None = None) -> Status:
        """The current Status message."""
        totals = self.reader.totals()
        median_ms, p99_ms = _median_p99_ms(self.worker.compute_s)
        pipeline_median_ms, pipeline_p99_ms = _median_p99_ms(self.worker.pipeline_s)
        last_error = self.reader.last_error or self.worker.last_error
        return Status(
            robot=self.config.robot.id,
            stamp_ns=self.clock.to_wall_ns(self.clock.now_ns()),  # the wall clock, as checked
            state=state or self.state(),
            device=self.device.label,
            scan_rate_hz=round(self.reader.scan_rate_hz(), 3),
            estimator_ms_median=median_ms,
            estimator_ms_p99=p99_ms,
            uptime_s=round(time.monotonic() - self.started_s, 3),
            version=self.version,
            last_error=last_error,
            counters=Counters(
                frames_good=totals["frames"],
                bad_checksum=totals["bad_checksum"],
                resyncs=totals["resyncs"],
                bytes_skipped=totals["bytes_skipped"],
                scans=self.reader.scans,
                dropped=self._slot.dropped,
                poses=self.worker.seq,
                not_updated=self.worker.not_updated,
                device_opens=self.reader.opens,
                device_errors=self.reader.errors,
                publish_errors=self.publish_errors,
            ),
            device_info=dict(self.reader.device_info),
            pipeline_ms_median=pipeline_median_ms,
            pipeline_ms_p99=pipeline_p99_ms,
            odometry=self.odometry.status() if self.odometry is not None else OdometryStatus(),
            zenoh=self.zenoh_status,
            clock_steps=self.clock.steps,
            clock_step_s=round(self.clock.last_step_s, 6),
            localization=(
                self.localisation.status()
                if self.localisation is not None
                else LocalizationStatus()
            ),
            laser_mount=self._mount,
        )

    # -- publishing (worker and main thread) ---------------------------------------------------

    def _publish_scan(self, pose: Pose, corners: Corners) -> None:
        try:
            steady_ns = pose.stamp_ns
            pose, corners = self._on_wall_clock(pose), self._on_wall_clock(corners)
            self._pose_stamps_ns = (steady_ns, pose.stamp_ns)
            self._pose_pub.put(self.codec.encode(pose))
            self._corners_pub.put(self.codec.encode(corners))
        except (CodecError, zenoh.ZError) as exc:
            self._count_publish_error()
            log.warning("publish_failed", error=error_text(exc), seq=pose.seq)

    def _publish_laser_scan(self, scan: ScanMessage) -> None:
        publisher = self._scan_pub
        if publisher is None:
            return
        steady_ns, wall_ns = self._pose_stamps_ns
        try:
            if scan.stamp_ns == steady_ns:
                scan = msgspec.structs.replace(scan, stamp_ns=wall_ns)
            else:
                scan = self._on_wall_clock(scan)
            publisher.put(self.codec.encode(scan))
        except (CodecError, zenoh.ZError) as exc:
            self._count_publish_error()
            log.warning("scan_publish_failed", error=error_text(exc), seq=scan.seq)

    @property
    def publish_errors(self) -> int:
        """Messages that could not be encoded or put, since start (any thread)."""
        with self._publish_errors_lock:
            return self._publish_errors

    def _count_publish_error(self) -> None:
        with self._publish_errors_lock:
            self._publish_errors += 1

    def _publish_status(self, state: State | None = None) -> None:
        try:
            self._status_pub.put(self.codec.encode(self.status(state)))
        except (CodecError, zenoh.ZError) as exc:
            self._count_publish_error()
            log.warning("status_publish_failed", error=error_text(exc))

    # -- queryables (Zenoh's callback threads: quick, never raising) ---------------------------

    def _on_wall_clock(self, message: _Stamped) -> _Stamped:
        """`message` with its stamp (the scan's, on the steady clock) on the wall clock."""
        return msgspec.structs.replace(message, stamp_ns=self.clock.to_wall_ns(message.stamp_ns))

    def _on_pose_query(self, query: zenoh.Query) -> None:
        with query:
            pose = self.worker.latest_pose
            if pose is None:
                self._reply_error(query, "no pose yet")
            else:
                pose = self._on_wall_clock(pose)
                self._reply(query, self.keys.pose, self.codec.encode(pose))

    def _on_status_query(self, query: zenoh.Query) -> None:
        with query:
            self._reply(query, self.keys.status, self.codec.encode(self.status()))

    def _on_set_pose(self, query: zenoh.Query) -> None:
        payload = query.payload
        if payload is None:
            with query:
                self._reply_error(query, 'missing payload: send {"x": m, "y": m, "theta": rad}')
            return
        data = payload.to_bytes()
        if len(data) > MAX_REQUEST_BYTES:
            with query:
                self._reply_error(query, f"payload of {len(data)} bytes is too large")
            return
        try:
            request = self.codec.decode_set_pose(data, query.encoding or "")
        except CodecError as exc:
            with query:
                self._reply_error(query, f"bad set_pose request: {exc}")
            return
        if self.stopping:  # the worker is gone: nothing would ever apply or answer it
            with query:
                self._reply_error(query, "the daemon is stopping: set_pose not applied")
            return
        theta = wrap_angle(request.theta)
        reply = SetPoseReply(robot=self.config.robot.id, x=request.x, y=request.y, theta=theta)
        # Answered later, without blocking this Zenoh thread: when the worker has published
        # the first pose from there (it calls back), or by the main loop at the deadline.
        waiting = _WaitingSetPose(query, reply, time.monotonic() + SET_POSE_REPLY_S)
        with self._set_pose_lock:
            self._waiting_set_poses.append(waiting)
        log.info("set_pose", x=request.x, y=request.y, theta=theta)
        waiting.ticket = self.worker.request_set_pose(
            Pose2(request.x, request.y, theta),
            on_done=lambda ticket: self._answer_set_pose(waiting, ticket),
        )
        # Not `with query` around it all: the query is dropped (its final reply sent) when it
        # is answered, so only the refusals above drop it here.

    def _answer_waiting_set_poses(self, now_s: float) -> None:
        """Answer the set_poses whose deadline passed (all of them at shutdown: `inf`)."""
        with self._set_pose_lock:
            due = [w for w in self._waiting_set_poses if now_s >= w.deadline_s]
        for waiting in due:
            self._answer_set_pose(waiting, waiting.ticket)

    def _answer_set_pose(self, waiting: _WaitingSetPose, ticket: SetPoseTicket | None) -> None:
        """Reply to a waiting set_pose once (whichever thread comes first) and drop its query."""
        with self._set_pose_lock:
            if waiting not in self._waiting_set_poses:
                return  # already answered
            self._waiting_set_poses.remove(waiting)
        query = waiting.query
        try:
            if ticket is not None and ticket.superseded:
                self._reply_error(query, "superseded by a later set_pose before a scan took it")
            elif self.stopping and (ticket is None or ticket.seq is None):
                self._reply_error(query, "the daemon is stopping: set_pose not applied")
            else:
                seq = ticket.seq if ticket is not None else None
                applied = seq is not None
                reply = msgspec.structs.replace(
                    waiting.reply, applied=applied, seq=seq if seq is not None else -1
                )
                self._reply(query, self.keys.set_pose, self.codec.encode(reply))
        finally:
            query.drop()  # type: ignore[no-untyped-call]

    def _reply(self, query: zenoh.Query, key: str, data: bytes) -> None:
        try:
            query.reply(key, data, encoding=zenoh.Encoding(self.codec.encoding))
        except zenoh.ZError as exc:
            log.debug("reply_failed", error=error_text(exc))

    def _reply_error(self, query: zenoh.Query, message: str) -> None:
        error = ErrorReply(error=message, robot=self.config.robot.id)
        try:
            query.reply_err(self.codec.encode(error), encoding=zenoh.Encoding(self.codec.encoding))
        except zenoh.ZError as exc:
            log.debug("reply_failed", error=error_text(exc))


def _port(endpoint: str) -> str:
    """The port of a Zenoh endpoint or locator, "tcp/127.0.0.1:7447#opts" -> "7447"."""
    return endpoint.split("#", 1)[0].split("?", 1)[0].rsplit(":", 1)[-1]


def _median_p99_ms(samples_s: Iterable[float]) -> tuple[float, float]:
    times_ms = sorted(1e3 * t for t in list(samples_s))
    if not times_ms:
        return 0.0, 0.0
    p99 = times_ms[min(len(times_ms) - 1, int(0.99 * len(times_ms)))]
    return round(times_ms[len(times_ms) // 2], 4), round(p99, 4)
