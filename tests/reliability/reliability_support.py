"""Helpers for the reliability tests: the daemon as a subprocess, watched over real Zenoh sessions.

Everything here talks to a real daemon (`python -m daemon run`) on a real pty through real Zenoh
sessions on loopback; nothing is mocked. `Watch` decodes *every* payload it receives and checks
that each number in it is finite, so every fault test also checks "no NaN is published".
"""

from __future__ import annotations

import importlib.util
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import msgspec
import zenoh

from daemon.zenoh_session import loopback_defaults
from protocol import Codec, Message, Pose, Status

T = TypeVar("T")
ROOT = Path(__file__).resolve().parents[2]
CODEC = Codec()

# Settled margins for leak checks. A leak grows with every repetition of a fault; these margins are
# smaller than the number of repetitions, so a per-fault leak of one thread or fd still fails:
# - threads: Zenoh's runtime may keep one lazily started worker of a tokio pool alive for a while
#   after a connection change;
# - fds: a TCP link Zenoh is still tearing down, or the pty being reopened at the instant of the
#   count, can hold one descriptor each for a moment.
THREAD_MARGIN = 2
FD_MARGIN = 2


def _root_free_port() -> Callable[[], int]:
    # tests/conftest.py's free_port, loaded by path: `import conftest` names whichever conftest
    # pytest imported last, and that depends on which directories run.
    path = ROOT / "tests" / "conftest.py"
    spec = importlib.util.spec_from_file_location("_lidarloc_root_conftest", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    func: Callable[[], int] = module.free_port
    return func


free_port = _root_free_port()


def poll(probe: Callable[[], T | None], timeout_s: float, interval_s: float = 0.02) -> T:
    """Call `probe` until it returns something truthy (not None, False, [], 0); fail at deadline."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = probe()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout_s} s: {probe}")
        time.sleep(interval_s)


def client_session(*endpoints: str, timeout_s: float = 20.0) -> zenoh.Session:
    """A loopback Zenoh client (no scouting) connected to `endpoints`, retried until it connects."""
    config = json.dumps(loopback_defaults("client", connect=list(endpoints)))

    def try_open() -> zenoh.Session | None:
        try:
            return zenoh.open(zenoh.Config.from_json5(config))
        except zenoh.ZError:
            return None  # nobody listening yet

    return poll(try_open, timeout_s=timeout_s, interval_s=0.1)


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


def query(
    session: zenoh.Session, key: str, payload: bytes | None = None, timeout_s: float = 5.0
) -> list[tuple[bool, Any]]:
    """A get: each reply as (ok, decoded message)."""
    replies = []
    for reply in session.get(key, payload=payload, timeout=timeout_s):
        sample = reply.ok if reply.ok is not None else reply.err
        assert sample is not None
        replies.append(
            (reply.ok is not None, CODEC.decode(sample.payload.to_bytes(), str(sample.encoding)))
        )
    return replies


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


class Daemon:
    """`python -m daemon run --config FILE` as a subprocess; logs in a file; /proc counts."""

    def __init__(
        self, tmp_path: Path, name: str, config_text: str, env: dict[str, str] | None = None
    ) -> None:
        self.config_path = tmp_path / f"{name}.toml"
        self.config_path.write_text(config_text)
        self.log_path = tmp_path / f"{name}.log"
        self._log = self.log_path.open("wb")
        full_env = dict(os.environ, PYTHONUNBUFFERED="1")
        for var in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID", "LIDARLOC_TEST_HOOKS"):
            full_env.pop(var, None)
        full_env.update(env or {})
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "daemon", "run", "--config", str(self.config_path)],
            cwd=ROOT,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=full_env,
        )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def logs(self) -> str:
        return self.log_path.read_text(errors="replace")

    def threads(self) -> int:
        return len(os.listdir(f"/proc/{self.pid}/task"))

    def fds(self) -> int:
        return len(os.listdir(f"/proc/{self.pid}/fd"))

    def counts(self) -> tuple[int, int]:
        """(threads, open file descriptors) of the daemon process now."""
        return self.threads(), self.fds()

    def signal(self, signum: int) -> None:
        self.proc.send_signal(signum)

    def wait(self, timeout_s: float) -> int:
        return self.proc.wait(timeout_s)

    def stop(self) -> int:
        """SIGTERM, then SIGKILL if it does not exit in time; the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self._log.close()
        return int(self.proc.returncode)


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


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


V_MAX_MPS = 1.2  # the default trajectory's top speed (drivers.sim.trajectory)


def silent_jumps(poses: list[Received]) -> list[tuple[Pose, Pose]]:
    """Consecutive poses further apart than the robot can move, without a discontinuity flag."""
    jumps = []
    for a, b in itertools.pairwise(poses):
        pa, pb = a.message, b.message
        assert isinstance(pa, Pose) and isinstance(pb, Pose)
        dt_s = max(0.0, (pb.stamp_ns - pa.stamp_ns) / 1e9)
        reach_m = 1.5 * V_MAX_MPS * dt_s + 0.15
        if not pb.discontinuity and math.dist((pa.x, pa.y), (pb.x, pb.y)) > reach_m:
            jumps.append((pa, pb))
    return jumps
