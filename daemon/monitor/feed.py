"""The monitor's Zenoh side: one loopback client session that fills the fleet table.

It subscribes to every robot's pose, corners and status and to the liveliness of every robot's
`alive` token (with history, so robots already up appear at once). Samples go into Zenoh ring
channels (bounded, oldest dropped: Zenoh is never made to wait) that the feed's own thread
drains into the fleet table; no Python callback runs on Zenoh's threads, which would abort the
process ("FATAL: exception not rethrown") if one ran while the interpreter exits right after a
link loss. Anything that waits — opening the session while no daemon or router answers yet,
querying a robot's map — happens on the feed's threads, never on Zenoh's.
"""

from __future__ import annotations

import json
import threading
import time
from typing import TYPE_CHECKING, Any

import msgspec

from daemon.monitor.fleet import FleetState
from daemon.zenoh_session import error_text, loopback_defaults
from protocol.codec import Codec, CodecError, mime_of
from protocol.keys import FLEET_ALIVE, PREFIX, SERVICE, robot_of
from protocol.messages import Corners, Pose, Status

if TYPE_CHECKING:
    import zenoh

FLEET_CORNERS = f"{PREFIX}/*/{SERVICE}/corners"
FLEET_STATUS = f"{PREFIX}/*/{SERVICE}/status"
FLEET_POSE = f"{PREFIX}/*/{SERVICE}/pose"
OPEN_RETRY_S = 0.5  # between attempts to reach a daemon or router that is not up yet
MAP_QUERY_TIMEOUT_S = 2.0
MAP_RETRY_S = 30.0  # a robot that served no map is asked again this often (one may be loaded)
MAX_MAP_BYTES = 4 * 1024 * 1024
RING_CAPACITY = 4096  # samples per subscription held between drains (a drain is every ~10 ms)
IDLE_S = 0.01  # the drain loop's sleep when nothing arrived


def map_key(robot: str) -> str:
    """The queryable a daemon with a map serves its metadata on (issue 10)."""
    return f"{PREFIX}/{robot}/{SERVICE}/map"


def decode_generic(payload: bytes, encoding: str) -> Any:
    """A JSON or MessagePack payload as Python builtins (what a map's metadata is).

    Raises:
        CodecError: too large, or neither valid JSON nor valid MessagePack.
    """
    if len(payload) > MAX_MAP_BYTES:
        raise CodecError(f"payload of {len(payload)} bytes; at most {MAX_MAP_BYTES}")
    try:
        if mime_of(encoding) == "application/msgpack":
            return msgspec.msgpack.decode(payload)
        return msgspec.json.decode(payload)
    except msgspec.DecodeError as exc:
        raise CodecError(str(exc)) from None


class ZenohFeed:
    """Opens the session (retrying until something answers), subscribes, and asks for maps.

    Args:
        fleet: the table to fill.
        endpoints: the Zenoh endpoints to connect to as a client.
    """

    def __init__(self, fleet: FleetState, endpoints: list[str]) -> None:
        self.fleet = fleet
        self.endpoints = list(endpoints)
        self.last_error = ""
        self._codec = Codec()
        self._stop = threading.Event()
        self._connected = threading.Event()
        self._thread = threading.Thread(target=self._run, name="monitor-zenoh", daemon=True)
        self._session: zenoh.Session | None = None
        self._linked = False
        self._map_asked_s: dict[str, float] = {}

    @property
    def connected(self) -> bool:
        """The session is open and linked to a daemon or router right now (a client session
        opens only once one answers, and stays open, retrying, when it goes)."""
        return self._connected.is_set() and self._linked

    def _check_link(self, session: zenoh.Session) -> None:
        try:
            info = session.info
            self._linked = bool(info.routers_zid() or info.peers_zid())
        except Exception:  # a closing session: not linked
            self._linked = False
        if not self._linked:
            self.last_error = "link lost; retrying"
        elif self.last_error == "link lost; retrying":
            self.last_error = ""

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = MAP_QUERY_TIMEOUT_S + 4.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)

    def wait_connected(self, timeout_s: float) -> bool:
        return self._connected.wait(timeout_s)

    # --- samples: decode, store, return -----------------------------------------------------

    def _on_sample(self, sample: zenoh.Sample) -> None:
        robot = robot_of(str(sample.key_expr))
        if robot is None:
            return
        now_s = time.monotonic()
        try:
            message = self._codec.decode(sample.payload.to_bytes(), str(sample.encoding))
        except CodecError:
            self.fleet.on_rejected(robot)
            return
        # The key names the robot (its id was validated by the daemon); a message that claims
        # another robot is not believed.
        if isinstance(message, Pose) and message.robot == robot:
            self.fleet.on_pose(robot, message, now_s)
        elif isinstance(message, Corners) and message.robot == robot:
            self.fleet.on_corners(robot, message, now_s)
        elif isinstance(message, Status) and message.robot == robot:
            self.fleet.on_status(robot, message, now_s)
        else:
            self.fleet.on_rejected(robot)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        import zenoh

        robot = robot_of(str(sample.key_expr))
        if robot is not None:
            alive = sample.kind == zenoh.SampleKind.PUT
            self.fleet.on_alive(robot, alive, time.monotonic(), time.time_ns() // 1_000_000)

    # --- the feed's thread -------------------------------------------------------------------

    def _open(self) -> zenoh.Session | None:
        import zenoh

        config = zenoh.Config.from_json5(
            json.dumps(loopback_defaults("client", connect=self.endpoints))
        )
        while not self._stop.is_set():
            try:
                return zenoh.open(config)
            except zenoh.ZError as exc:  # nothing answers yet: a client cannot open before
                self.last_error = error_text(exc)
            self._stop.wait(OPEN_RETRY_S)
        return None

    def _run(self) -> None:
        import zenoh

        session = self._open()
        if session is None:
            return
        self._session = session
        maps = threading.Thread(target=self._map_loop, name="monitor-maps", daemon=True)
        try:
            data = [
                session.declare_subscriber(key, zenoh.handlers.RingChannel(RING_CAPACITY))
                for key in (FLEET_POSE, FLEET_CORNERS, FLEET_STATUS)
            ]
            alive = session.liveliness().declare_subscriber(
                FLEET_ALIVE, zenoh.handlers.RingChannel(RING_CAPACITY), history=True
            )
            self.last_error = ""
            self._check_link(session)
            self._connected.set()
            maps.start()
            next_check_s = time.monotonic()
            while not self._stop.is_set():
                drained = 0
                while (change := alive.try_recv()) is not None:
                    self._on_alive(change)
                    drained += 1
                for sub in data:
                    while (sample := sub.try_recv()) is not None:
                        self._on_sample(sample)
                        drained += 1
                if time.monotonic() >= next_check_s:
                    self._check_link(session)
                    next_check_s = time.monotonic() + 0.25
                if not drained:
                    self._stop.wait(IDLE_S)
            if maps.is_alive():
                maps.join(MAP_QUERY_TIMEOUT_S + 1.0)  # a map query ends at its timeout
            for sub in (*data, alive):
                sub.undeclare()  # type: ignore[no-untyped-call]
        finally:
            self._connected.clear()
            session.close()  # type: ignore[no-untyped-call]

    def _map_loop(self) -> None:
        while not self._stop.wait(0.25):
            self._ask_maps()

    def _ask_maps(self) -> None:
        """Ask each live robot without a map for one, at most every MAP_RETRY_S."""
        session = self._session
        if session is None:
            return
        now_s = time.monotonic()
        for robot in self.fleet.needs_map():
            asked = self._map_asked_s.get(robot)
            if asked is not None and now_s - asked < MAP_RETRY_S:
                continue
            self._map_asked_s[robot] = now_s
            meta = self.query_map(session, robot)
            if meta is not None:
                self.fleet.set_map(robot, meta)
            if self._stop.is_set():
                return

    @staticmethod
    def query_map(session: zenoh.Session, robot: str) -> dict[str, Any] | None:
        """The map metadata `robot` serves, or None (no map queryable, no or bad reply)."""
        try:
            replies = session.get(map_key(robot), timeout=MAP_QUERY_TIMEOUT_S)
            for reply in replies:
                if reply.ok is None:
                    continue
                sample = reply.ok
                try:
                    meta = decode_generic(sample.payload.to_bytes(), str(sample.encoding))
                except CodecError:
                    continue
                if isinstance(meta, dict):
                    return meta
        except Exception:  # a closing session raises ZError: the map is optional, carry on
            return None
        return None


__all__ = [
    "FLEET_CORNERS",
    "FLEET_POSE",
    "FLEET_STATUS",
    "ZenohFeed",
    "decode_generic",
    "map_key",
]
