"""`lidarloc echo` and the MessagePack wire: a daemon on msgpack, read back as JSON lines."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _support import (
    ROOT,
    DaemonProcess,
    client_session,
    daemon_config,
    poll,
    query,
    zenoh_cli,
    zenoh_cli_get,
)
from support import free_port

from protocol import Pose, robot_keys


def test_echo_prints_decoded_msgpack_messages(tmp_path: Path) -> None:
    """With encoding = msgpack the daemon publishes application/msgpack; echo prints each
    message as one JSON line, and queries are answered in msgpack too."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    daemon = DaemonProcess(tmp_path, "m1", daemon_config("m1", port, encoding="msgpack"))
    try:
        session = client_session(endpoint)
        poll(lambda: any(ok for ok, _ in query(session, robot_keys("m1").pose)), timeout_s=20.0)
        ((ok, pose),) = query(session, robot_keys("m1").pose)
        assert ok and isinstance(pose, Pose)
        session.close()

        out = subprocess.run(
            [
                sys.executable,
                "-m",
                "daemon",
                "echo",
                "--connect",
                endpoint,
                "--count",
                "5",
                "--timeout",
                "10",
                "robots/*/lidarloc/**",
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert out.returncode == 0, out.stderr
        lines = [json.loads(line) for line in out.stdout.splitlines()]
        assert len(lines) == 5
        assert {line["encoding"] for line in lines} == {"application/msgpack"}
        kinds = {line["message"]["kind"] for line in lines}
        assert kinds <= {"pose", "corners", "status"} and "pose" in kinds
        assert all(line["key"].startswith("robots/m1/lidarloc/") for line in lines)

        # The `zenoh` tool reads the same wire through our msgpack decoder plugin.
        cli = zenoh_cli()
        if cli is not None:
            assert zenoh_cli_get(cli, endpoint, robot_keys("m1").pose, "msgpack")["kind"] == "pose"
    finally:
        assert daemon.stop() == 0


@pytest.mark.parametrize("args", [["--liveliness"], []])
def test_echo_times_out_cleanly_when_nothing_comes(args: list[str]) -> None:
    """With --timeout and no daemon, echo exits 1 with one line on stderr (not a traceback)."""
    port = free_port()
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "daemon",
            "echo",
            "--connect",
            f"tcp/127.0.0.1:{port}",
            "--timeout",
            "1",
            *args,
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 1
    assert len(out.stderr.strip().splitlines()) == 1


def echo(*args: str) -> subprocess.Popen[str]:
    """`lidarloc echo ARGS` as a subprocess, its output in pipes."""
    return subprocess.Popen(
        [sys.executable, "-m", "daemon", "echo", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_echo_started_before_the_daemon_waits_for_it(tmp_path: Path) -> None:
    """echo started while no daemon listens keeps trying (it used to exit at once) and prints
    the daemon's messages once it is up."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = echo("--connect", endpoint, "--count", "2", "robots/e1/lidarloc/pose")
    daemon: DaemonProcess | None = None
    try:
        time.sleep(1.5)  # several of its connection attempts fail meanwhile
        assert proc.poll() is None, proc.communicate()
        daemon = DaemonProcess(tmp_path, "e1", daemon_config("e1", port))
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        lines = [json.loads(line) for line in out.splitlines()]
        assert [line["message"]["kind"] for line in lines] == ["pose", "pose"]
        assert "waiting" in err  # it said what it was doing
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        if daemon is not None:
            assert daemon.stop() == 0


def test_liveliness_lines_are_alive_then_gone_as_the_readme_says(tmp_path: Path) -> None:
    """`echo --liveliness` prints {"key", "alive": true} for a running daemon and
    "alive": false once it stops; the README shows that same line."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    daemon = DaemonProcess(tmp_path, "l1", daemon_config("l1", port))
    proc: subprocess.Popen[str] | None = None
    try:
        client_session(endpoint).close()  # the daemon listens
        proc = echo("--connect", endpoint, "--liveliness", "--count", "2", "--timeout", "30")
        assert proc.stdout is not None
        first = json.loads(proc.stdout.readline())
        assert first == {"key": robot_keys("l1").alive, "alive": True}
        assert daemon.stop() == 0
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, err
        assert json.loads(out) == {"key": robot_keys("l1").alive, "alive": False}
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.communicate()
        daemon.stop()
    readme = (ROOT / "README.md").read_text()
    (shown,) = re.findall(r"^\.venv/bin/lidarloc echo --liveliness .*$", readme, re.M)
    assert '{"key": …, "alive": true}' in shown and "false" in shown, shown
