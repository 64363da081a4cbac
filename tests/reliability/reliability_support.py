"""Helpers for the reliability tests: the daemon as a subprocess, watched over real Zenoh sessions.

Everything here talks to a real daemon (`python -m daemon run`) on a real pty through real Zenoh
sessions on loopback; nothing is mocked. `Watch` decodes *every* payload it receives and checks
that each number in it is finite, so every fault test also checks "no NaN is published".
"""

from __future__ import annotations

import itertools
import json
import math
import threading
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

import msgspec
import zenoh
from support import CODEC, ROOT, DaemonProcess, client_session, free_port, percentile, poll, query

from drivers.fake import Faults, SimDevice, make_fake
from protocol import Message, Pose, RobotKeys, Status, robot_keys

# Re-exported for this folder's tests (they import them from here).
__all__ = ["CODEC", "ROOT", "client_session", "free_port", "percentile", "poll", "query"]

T = TypeVar("T")

# Settled margins for leak checks. A leak grows with every repetition of a fault; these margins are
# smaller than the number of repetitions, so a per-fault leak of one thread or fd still fails:
# - threads: Zenoh's runtime may keep one lazily started worker of a tokio pool alive for a while
#   after a connection change;
# - fds: a TCP link Zenoh is still tearing down, or the pty being reopened at the instant of the
#   count, can hold one descriptor each for a moment.
THREAD_MARGIN = 2
FD_MARGIN = 2


def non_finite(obj: object) -> bool:
    """True if any number anywhere in a decoded JSON value is missing (null) or not finite."""
    if isinstance(obj, float):
        return not math.isfinite(obj)
    if isinstance(obj, dict):
        return any(non_finite(v) for v in obj.values())
    if isinstance(obj, list):
        return any(non_finite(v) for v in obj)
    return False


@dataclass(frozen=True, slots=True)
class Received:
    """One sample: when it arrived (monotonic s), its key and its decoded message."""

    t_s: float
    key: str
    message: Message


class Watch:
    """Subscribes to a key expression and keeps every decoded message with its arrival time.

    Payloads that do not decode, or hold a null / non-finite number, are kept in `bad`.
    """

    def __init__(self, session: zenoh.Session, keyexpr: str) -> None:
        self._lock = threading.Lock()
        self._items: list[Received] = []
        self.bad: list[bytes] = []
        self.sub = session.declare_subscriber(keyexpr, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        now_s = time.monotonic()
        data = sample.payload.to_bytes()
        try:
            message = CODEC.decode(data, str(sample.encoding))
            raw = msgspec.json.decode(data) if "json" in str(sample.encoding) else None
        except Exception:
            with self._lock:
                self.bad.append(data)
            return
        with self._lock:
            if raw is not None and non_finite(raw):
                self.bad.append(data)
            self._items.append(Received(now_s, str(sample.key_expr), message))

    def items(self, since_s: float = 0.0) -> list[Received]:
        with self._lock:
            return [r for r in self._items if r.t_s >= since_s]

    def poses(self, since_s: float = 0.0) -> list[Received]:
        return [r for r in self.items(since_s) if isinstance(r.message, Pose)]

    def statuses(self, since_s: float = 0.0) -> list[Received]:
        return [r for r in self.items(since_s) if isinstance(r.message, Status)]

    def first_status(self, state: str, since_s: float) -> Received | None:
        """The first status saying `state` that arrived at or after `since_s`."""
        return next((r for r in self.statuses(since_s) if r.message.state == state), None)  # type: ignore[attr-defined]

    def first_pose(self, since_s: float) -> Received | None:
        return next(iter(self.poses(since_s)), None)

    def close(self) -> None:
        self.sub.undeclare()  # type: ignore[no-untyped-call]


def status_now(session: zenoh.Session, key: str) -> Status:
    """The daemon's status, by query."""
    replies = query(session, key)
    assert len(replies) == 1 and replies[0][0], replies
    status: Status = replies[0][1]
    return status


def daemon_toml(
    robot: str,
    *,
    port: str | None,
    model: str = "rplidar",
    listen: Iterable[str] = (),
    connect: Iterable[str] = (),
    mode: str = "peer",
    extra: str = "",
) -> str:
    """A daemon configuration: a `model` lidar at `port` (a path), or the embedded sim if None."""
    lidar = (
        f'[lidar]\nmodel = "{model}"\nport = "{port}"\nbaud = 0'
        if port
        else '[lidar]\nmodel = "sim"'
    )
    return (
        "\n".join(
            [
                f'[robot]\nid = "{robot}"',
                lidar,
                f'[zenoh]\nmode = "{mode}"\nlisten = {json.dumps(list(listen))}\n'
                f"connect = {json.dumps(list(connect))}",
                '[log]\nformat = "json"\nlevel = "info"',
                extra,
            ]
        )
        + "\n"
    )


Daemon = DaemonProcess


# An open serial port holds 5 fds: the tty, and the two pipes pyserial makes for cancel_read and
# cancel_write. They are released on close (a replug replaces them, it does not add to them).
SERIAL_PORT_FDS = 5


def assert_no_leak(
    daemon: Daemon, before: tuple[int, int], timeout_s: float = 5.0, extra_fds: int = 0
) -> tuple[int, int]:
    """Wait until the daemon's threads and fds are back within the margins of `before`.

    Args:
        extra_fds: fds legitimately held now but not at `before` (e.g. SERIAL_PORT_FDS).

    Returns the settled counts; fails if they stay above `before` + margin past the deadline.
    """

    def settled() -> tuple[int, int] | None:
        now = daemon.counts()
        ok = now[0] <= before[0] + THREAD_MARGIN and now[1] <= before[1] + extra_fds + FD_MARGIN
        return now if ok else None

    try:
        return poll(settled, timeout_s=timeout_s, interval_s=0.1)
    except AssertionError:
        raise AssertionError(
            f"leak: (threads, fds) {before} before, {daemon.counts()} after "
            f"(margins {THREAD_MARGIN}, {FD_MARGIN})"
        ) from None


def baseline_counts(daemon: Daemon, settle_s: float = 1.0) -> tuple[int, int]:
    """(threads, fds) once they have not changed for `settle_s` (Zenoh starts threads lazily)."""
    last = daemon.counts()
    stable_since = time.monotonic()
    deadline = stable_since + 10.0
    while time.monotonic() < deadline:
        time.sleep(0.1)
        now = daemon.counts()
        if now != last:
            last, stable_since = now, time.monotonic()
        elif time.monotonic() - stable_since >= settle_s:
            break
    return last


def gaps_s(poses: list[Received]) -> list[float]:
    """Arrival gaps between consecutive poses."""
    return [b.t_s - a.t_s for a, b in itertools.pairwise(poses)]


V_MAX_MPS = 1.2  # the default trajectory's top speed (drivers.sim.trajectory)


def silent_jumps(poses: list[Received]) -> list[str]:
    """Consecutive poses further apart than the robot can move, without a discontinuity flag,
    each said in a line that shows both poses (a failure must say what jumped, and from what)."""
    jumps = []
    for a, b in itertools.pairwise(poses):
        pa, pb = a.message, b.message
        assert isinstance(pa, Pose) and isinstance(pb, Pose)
        dt_s = max(0.0, (pb.stamp_ns - pa.stamp_ns) / 1e9)
        reach_m = 1.5 * V_MAX_MPS * dt_s + 0.15
        moved_m = math.dist((pa.x, pa.y), (pb.x, pb.y))
        if not pb.discontinuity and moved_m > reach_m:
            jumps.append(
                f"{_said(pa)} -> {_said(pb)}: {moved_m:.3f} m in {dt_s:.3f} s "
                f"(stamps {pb.stamp_ns - pa.stamp_ns} ns apart; received "
                f"{b.t_s - a.t_s:.3f} s apart)"
            )
    return jumps


def _said(p: Pose) -> str:
    flags = [f for f in ("degenerate", "updated", "discontinuity") if getattr(p, f)]
    return (
        f"seq {p.seq} (scan {p.scan_seq}, {p.source}, {'+'.join(flags) or '-'}, "
        f"x {p.x:.3f} y {p.y:.3f} θ {math.degrees(p.theta):.2f}°)"
    )


# --- the daemon on a fake device, and the figures the tests record (used by conftest and tests)


@dataclass
class Figures:
    """Measured figures, as (test, name, value, unit) rows."""

    rows: list[tuple[str, str, float, str]] = field(default_factory=list)

    def add(self, test: str, name: str, value: float, unit: str = "s") -> None:
        self.rows.append((test, name, value, unit))


_FIGURES = Figures()


@dataclass
class Rig:
    """A fake RPLIDAR at a stable link, the daemon reading it, and a watching client."""

    fake: SimDevice
    daemon: Daemon
    endpoint: str
    client: zenoh.Session
    watch: Watch
    keys: RobotKeys


def start_rig(
    tmp: Path,
    robot: str,
    *,
    model: str = "rplidar",
    faults: Faults | None = None,
    start_fake: bool = True,
    env: dict[str, str] | None = None,
    extra: str = "",
) -> Rig:
    """Start a fake `model` at `tmp/lidar` (unless `start_fake` is False), the daemon, a watcher."""
    link = tmp / "lidar"
    fake = make_fake(model, link=link, history=64, faults=faults)
    if start_fake:
        fake.start()
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    config = daemon_toml(robot, port=str(link), model=model, listen=[endpoint], extra=extra)
    daemon = Daemon(tmp, robot, config, env=env)
    try:
        client = client_session(endpoint)
    except BaseException:
        # Never leave a daemon (holding the fake's pty) running past a failed start.
        daemon.stop()
        fake.stop()
        raise
    keys = robot_keys(robot)
    # `*` covers pose, corners, status and alive but not cmd/**: tests that put garbage on the
    # command keys must not count as "published by the daemon".
    watch = Watch(client, f"robots/{robot}/lidarloc/*")
    return Rig(fake, daemon, endpoint, client, watch, keys)


def stop_rig(rig: Rig) -> int:
    """Tear down; the daemon's exit code (0 after a clean SIGTERM)."""
    rig.watch.close()
    rig.client.close()  # type: ignore[no-untyped-call]
    rc = rig.daemon.stop()
    rig.fake.stop()
    return rc


@contextmanager
def running_rig(tmp: Path, robot: str, *, extra: str = "") -> Iterator[Rig]:
    """A rig with poses flowing, stopped cleanly at the end: the daemon exits 0 and no payload
    it published was undecodable or non-finite."""
    rig = start_rig(tmp, robot, extra=extra)
    try:
        poll(lambda: rig.watch.poses(), timeout_s=30.0)
        yield rig
    finally:
        logs = rig.daemon.logs()
        rc = stop_rig(rig)
        assert rc == 0, logs[-3000:]
        assert not rig.watch.bad, f"undecodable or non-finite payloads: {rig.watch.bad[:3]}"
