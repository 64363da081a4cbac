"""Fixtures for the reliability tests, and a summary of the measured recovery times.

Each fault test records what it measured (`figures.add(...)`); the figures are printed at the end
of the pytest run (they go into the README), whatever the capture mode.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh
from reliability_support import Daemon, Watch, client_session, daemon_toml, free_port, poll

from drivers.fake import Faults, SimDevice, make_fake
from protocol import RobotKeys, robot_keys


@dataclass
class Figures:
    """Measured figures, as (test, name, value, unit) rows."""

    rows: list[tuple[str, str, float, str]] = field(default_factory=list)

    def add(self, test: str, name: str, value: float, unit: str = "s") -> None:
        self.rows.append((test, name, value, unit))


_FIGURES = Figures()


@pytest.fixture(scope="session")
def figures() -> Figures:
    return _FIGURES


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if not _FIGURES.rows:
        return
    terminalreporter.section("lidarloc reliability figures")
    for test, name, value, unit in _FIGURES.rows:
        terminalreporter.write_line(f"{test:<34} {name:<44} {value:10.3f} {unit}")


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
    client = client_session(endpoint)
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


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    """One daemon on one fake RPLIDAR for a module's fault tests; poses flowing at the start."""
    rig = start_rig(tmp_path_factory.mktemp("rig"), "rel")
    try:
        poll(lambda: rig.watch.poses(), timeout_s=30.0)
        yield rig
    finally:
        logs = rig.daemon.logs()
        rc = stop_rig(rig)
        assert rc == 0, logs[-3000:]
        assert not rig.watch.bad, f"undecodable or non-finite payloads: {rig.watch.bad[:3]}"
