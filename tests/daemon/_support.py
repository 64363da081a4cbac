"""Helpers for the daemon tests: a collector of decoded samples, configurations, the zenoh CLI.

The daemon process, the client session, queries and polling come from `support` (re-exported
here for this folder's tests)."""

from __future__ import annotations

import json
import shutil
import subprocess
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh
from support import CODEC, ROOT, DaemonProcess, client_session, free_port, poll, query

from drivers.fake import SimDevice, make_fake
from drivers.sim import SimScan
from protocol import Message, Pose

__all__ = [
    "CODEC",
    "ROOT",
    "Collector",
    "DaemonProcess",
    "FakeRig",
    "LiveDaemon",
    "client_session",
    "daemon_config",
    "fake_rig",
    "live_daemon",
    "poll",
    "query",
    "scan_of",
    "zenoh_cli",
    "zenoh_cli_get",
]


class Collector:
    """Decodes every sample on a key expression into a thread-safe list of (key, message)."""

    def __init__(self, session: zenoh.Session, keyexpr: str) -> None:
        self._lock = threading.Lock()
        self._items: list[tuple[str, Message, float]] = []
        self.sub = session.declare_subscriber(keyexpr, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        message = CODEC.decode(sample.payload.to_bytes(), str(sample.encoding))
        with self._lock:
            self._items.append((str(sample.key_expr), message, time.monotonic()))

    def items(self) -> list[tuple[str, Message, float]]:
        with self._lock:
            return list(self._items)

    def messages(self, kind: type[Any], since_s: float = 0.0) -> list[Any]:
        return [m for _, m, t in self.items() if isinstance(m, kind) and t >= since_s]

    def close(self) -> None:
        self.sub.undeclare()


@dataclass
class LiveDaemon:
    """A running daemon, a client session on its endpoint and a collector of all its keys."""

    daemon: DaemonProcess
    endpoint: str
    client: zenoh.Session
    collector: Collector


@dataclass
class FakeRig:
    """A live daemon on a fake lidar (what a module's `rig` fixture yields)."""

    fake: SimDevice
    daemon: DaemonProcess
    endpoint: str
    client: zenoh.Session
    collector: Collector


@contextmanager
def live_daemon(
    tmp: Path,
    robot: str,
    *,
    lidar: str | None = None,
    extra: str = "",
    ready: Callable[[Collector], object] | None = None,
    timeout_s: float = 20.0,
    env: Mapping[str, str] | None = None,
) -> Iterator[LiveDaemon]:
    """A daemon on the RPLIDAR at `lidar` (else the embedded sim) with `extra` configuration
    and `env` over the test's environment, yielded once `ready(collector)` (default: a pose
    arrived); it must exit 0 when stopped."""
    port = free_port()
    config = daemon_config(robot, port, port=lidar, extra=extra)
    daemon = DaemonProcess(tmp, robot, config, env)
    endpoint = f"tcp/127.0.0.1:{port}"
    client = client_session(endpoint)
    collector = Collector(client, f"robots/{robot}/lidarloc/**")
    try:
        poll(lambda: (ready or (lambda c: c.messages(Pose)))(collector), timeout_s=timeout_s)
        yield LiveDaemon(daemon, endpoint, client, collector)
    finally:
        collector.close()
        client.close()
        rc = daemon.stop()
        assert rc == 0, daemon.logs()[-3000:]


@contextmanager
def fake_rig(tmp: Path, robot: str, *, history: int = 600, **live: Any) -> Iterator[FakeRig]:
    """`live_daemon` (with its options `live`) on a fake RPLIDAR at `tmp/lidar` that keeps its
    last `history` revolutions (for `scan_of`)."""
    link = tmp / "lidar"
    fake = make_fake("rplidar", link=link, history=history)
    fake.start()
    try:
        with live_daemon(tmp, robot, lidar=str(link), **live) as d:
            yield FakeRig(fake, d.daemon, d.endpoint, d.client, d.collector)
    finally:
        fake.stop()


def daemon_config(
    robot: str,
    listen_port: int | None,
    *,
    port: str | None = None,
    extra: str = "",
    mode: str = "peer",
    connect: tuple[str, ...] = (),
    encoding: str = "json",
) -> str:
    """A TOML configuration: the embedded sim unless `port` (an RPLIDAR path) is given."""
    listen = [f"tcp/127.0.0.1:{listen_port}"] if listen_port else []
    lines = [
        f'[robot]\nid = "{robot}"',
        f'[lidar]\nmodel = "rplidar"\nport = "{port}"' if port else '[lidar]\nmodel = "sim"',
        f'[zenoh]\nmode = "{mode}"\nlisten = {json.dumps(listen)}',
        f'connect = {json.dumps(list(connect))}\nencoding = "{encoding}"',
        '[log]\nformat = "json"\nlevel = "info"',
        extra,
    ]
    return "\n".join(lines) + "\n"


def zenoh_cli() -> str | None:
    """The `zenoh` command-line tool (zenoh-cli, a test dependency), if installed."""
    return shutil.which("zenoh", path=str(Path(ROOT, ".venv", "bin"))) or shutil.which("zenoh")


def zenoh_cli_get(cli: str, endpoint: str, key: str, decoder: str) -> dict[str, Any]:
    """`zenoh get` of `key` with the shipped loopback client config pointed at `endpoint`, the
    payload decoded by `decoder`: the first reply's value, parsed from its JSON line."""
    out = subprocess.run(
        [
            "timeout",
            "20",
            cli,
            "--config",
            str(ROOT / "deploy/zenoh/cli-client.json5"),
            "--cfg",
            f'connect/endpoints:["{endpoint}"]',
            "get",
            "-s",
            key,
            "--decoder",
            decoder,
            "--line",
            "{value}",
        ],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 0, out.stderr
    line = next(line for line in out.stdout.splitlines() if line.strip().startswith("{"))
    value: dict[str, Any] = json.loads(line)
    return value


def scan_of(fake: SimDevice, pose: Pose) -> SimScan:
    """The simulated revolution a pose was computed from, matched by its first-beam time."""
    stamp_mono_s = pose.stamp_ns / 1e9 - (time.time() - time.monotonic())
    best = min(list(fake.history), key=lambda s: abs(fake.wall_time(s.start_s) - stamp_mono_s))
    assert abs(fake.wall_time(best.start_s) - stamp_mono_s) < 0.05, "no revolution matches"
    return best
