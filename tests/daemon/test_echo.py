"""`lidarloc echo` and the MessagePack wire: a daemon on msgpack, read back as JSON lines."""

from __future__ import annotations

import json
import subprocess
import sys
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
from harness import free_port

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
