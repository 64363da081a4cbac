"""Wheel odometry in: the base's samples from Zenoh, validated into a track the worker fuses.

    Zenoh callback thread   sample → decode (JSON / MessagePack by its encoding) → clock check
                            → OdometryTrack.add, under the lock; every refusal is counted
    worker thread           snapshot() under the same lock, just before each estimator update
    main thread             status(): state none | ok | stale, counters, age

The callback never raises (Zenoh would only print the exception): a payload that does not decode
is dropped as "malformed", one that the track refuses under the track's reason, and each kind of
refusal is logged once per episode (an episode of a reason ends after `EPISODE_S` without it), so
a base sending garbage at 1 kHz writes one line, not a thousand a second. Losing the
odometry never stops the poses: without fresh samples `snapshot()` returns None and the
estimator carries on alone.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from daemon.config import OdometryConfig
from daemon.logging import get_logger
from estimator.odometry import OdometryLimits, OdometryNoise, OdometryTrack
from estimator.types import Pose2
from protocol.codec import Codec, CodecError
from protocol.messages import OdometryState, OdometryStatus

if TYPE_CHECKING:
    import zenoh

log = get_logger(__name__)

# Drop reasons of this module (the track adds non_finite, out_of_order, duplicate, absurd).
MALFORMED = "malformed"
CLOCK_OFFSET = "clock_offset"
HORIZON_S = 2.0  # samples kept behind the newest: a scan never needs older ones
EPISODE_S = 10.0  # a refusal of the same reason within this of the previous one is not logged


class OdometryInput:
    """The base's wheel odometry, subscribed on `key` and kept as a validated track.

    Args:
        key: the Zenoh key the base publishes on.
        config: `[odometry]` (staleness, clock tolerance, noise).
        mount: the laser on the robot (the track answers for the laser).
        max_speed_mps: a sample implying a faster motion since the previous one is absurd ...
        max_yaw_rate_rps: ... or a faster turn.
        codec: decodes the payloads.
        clock_ns: this host's Unix-epoch clock (injected by tests).
        monotonic_s: this host's monotonic clock (injected by tests).
        to_steady_ns: brings a sample's wall-clock stamp onto the clock the scans are stamped
            with (`daemon.wallclock.EpochClock.to_steady_ns`: after a wall-clock step the two
            differ by the step); the identity by default.
    """

    def __init__(
        self,
        key: str,
        config: OdometryConfig,
        mount: Pose2,
        *,
        max_speed_mps: float,
        max_yaw_rate_rps: float,
        codec: Codec | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
        monotonic_s: Callable[[], float] = time.monotonic,
        to_steady_ns: Callable[[int], int] | None = None,
    ) -> None:
        self.key = key
        self._to_steady_ns = to_steady_ns
        self.config = config
        self._codec = codec or Codec()
        self._clock_ns = clock_ns
        self._monotonic_s = monotonic_s
        noise = OdometryNoise(
            sigma_m_per_m=config.sigma_m_per_m,
            sigma_rad_per_rad=config.sigma_rad_per_rad,
            sigma_rad_per_m=config.sigma_rad_per_m,
            sigma_m_per_rad=config.sigma_m_per_rad,
            sigma_across_m_per_m=config.sigma_across_m_per_m,
            floor_m=config.floor_m,
            floor_rad=config.floor_rad,
        )
        limits = OdometryLimits(max_speed_mps=max_speed_mps, max_yaw_rate_rps=max_yaw_rate_rps)
        self._lock = threading.Lock()
        self._track = OdometryTrack(mount, noise, limits, horizon_s=HORIZON_S)
        self._dropped: Counter[str] = Counter()  # this module's reasons; the track has its own
        self._received = 0
        self._last_accepted_s: float | None = None  # monotonic arrival of the newest kept one
        self._latency_s = 0.0
        self._last_refusal_s: dict[str, float] = {}  # reason → monotonic time of the last one
        self._subscriber: Any = None
        # Counted by the worker (its own thread writes them; others only read).
        self.fused = 0
        self.lidar_rejected = 0

    # -- Zenoh ---------------------------------------------------------------------------------

    def declare(self, session: zenoh.Session) -> None:
        """Subscribe on `key` (undeclare with `undeclare`)."""
        self._subscriber = session.declare_subscriber(self.key, self._on_sample)

    def undeclare(self) -> None:
        if self._subscriber is not None:
            self._subscriber.undeclare()
            self._subscriber = None

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            self.feed(sample.payload.to_bytes(), str(sample.encoding))
        except Exception as exc:  # never let anything escape into Zenoh's thread
            log.exception("odometry_callback_failed", error=str(exc))

    # -- input (any thread) --------------------------------------------------------------------

    def feed(self, data: bytes, encoding: str = "") -> str | None:
        """Take one payload as received; None if kept, else the reason it was dropped."""
        try:
            message = self._codec.decode_odometry(data, encoding)
        except CodecError as exc:
            with self._lock:
                self._received += 1
                self._dropped[MALFORMED] += 1
            self._log_drop(MALFORMED, error=str(exc), bytes=len(data), encoding=encoding)
            return MALFORMED
        now_ns = self._clock_ns()
        offset_s = (now_ns - message.stamp_ns) * 1e-9
        if abs(offset_s) > self.config.max_clock_offset_s:
            with self._lock:
                self._received += 1
                self._dropped[CLOCK_OFFSET] += 1
            self._log_drop(CLOCK_OFFSET, offset_s=round(offset_s, 3))
            return CLOCK_OFFSET
        pose = Pose2(message.x, message.y, message.theta)
        # the base's stamp is on the wall clock, as `clock_ns`; the track is on the scans' clock
        stamp_ns = message.stamp_ns
        if self._to_steady_ns is not None:
            stamp_ns = self._to_steady_ns(stamp_ns)
        with self._lock:
            self._received += 1
            restarts = self._track.restarts
            reason = self._track.add(stamp_ns, pose)
            restarted = self._track.restarts != restarts
            if reason is None:
                self._last_accepted_s = self._monotonic_s()
                self._latency_s = offset_s
        if reason is not None:
            self._log_drop(reason, stamp_ns=message.stamp_ns)
            return reason
        if restarted:
            log.warning("odometry_clock_jumped_back", restarts=self._track.restarts)
        return None

    def _log_drop(self, reason: str, **fields: object) -> None:
        """One warning per episode of a reason (called from one thread: Zenoh's callback)."""
        now_s = self._monotonic_s()
        last_s = self._last_refusal_s.get(reason)
        self._last_refusal_s[reason] = now_s
        if last_s is not None and now_s - last_s < EPISODE_S:
            return
        with self._lock:
            total = self._dropped[reason] + self._track.dropped[reason]
        log.warning("odometry_dropped", reason=reason, key=self.key, total=total, **fields)

    # -- the worker ----------------------------------------------------------------------------

    def snapshot(self) -> OdometryTrack | None:
        """A copy of the track for the estimator, or None while the odometry is not fresh."""
        with self._lock:
            if self._state_locked() != "ok":
                return None
            return self._track.snapshot()

    def count(self, fused: bool, lidar_rejected: bool) -> None:
        """The worker reports what the estimator did with the odometry on one scan."""
        self.fused += int(fused)
        self.lidar_rejected += int(lidar_rejected)

    # -- status --------------------------------------------------------------------------------

    def _state_locked(self) -> OdometryState:
        if self._last_accepted_s is None:
            return "none"
        if self._monotonic_s() - self._last_accepted_s > self.config.stale_s:
            return "stale"
        return "ok"

    @property
    def state(self) -> OdometryState:
        """none (nothing accepted yet), ok, or stale (no usable sample for `stale_s`)."""
        with self._lock:
            return self._state_locked()

    def status(self) -> OdometryStatus:
        """The `odometry` block of status."""
        with self._lock:
            dropped = Counter(self._dropped)
            dropped.update(self._track.dropped)
            age_s = (
                -1.0
                if self._last_accepted_s is None
                else round(self._monotonic_s() - self._last_accepted_s, 3)
            )
            return OdometryStatus(
                state=self._state_locked(),
                key=self.key,
                received=self._received,
                accepted=self._track.accepted,
                dropped=sum(dropped.values()),
                dropped_by_reason={k: v for k, v in sorted(dropped.items()) if v},
                fused=self.fused,
                lidar_rejected=self.lidar_rejected,
                age_s=age_s,
                latency_s=round(self._latency_s, 4),
                restarts=self._track.restarts,
            )


__all__ = ["CLOCK_OFFSET", "MALFORMED", "OdometryInput"]
