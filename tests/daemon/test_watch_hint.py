"""`lidarloc run` at a terminal says in one line how to watch it; under systemd it does not."""

from __future__ import annotations

import os
import pty
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

from _support import daemon_config
from support import free_port

ROOT = Path(__file__).resolve().parents[2]
HINT = "lidarloc: watch it: lidarloc monitor --connect tcp/127.0.0.1:{port}"


def _run(config: Path, stderr: int, stdout: int = subprocess.DEVNULL) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "daemon", "run", "--config", str(config)],
        cwd=ROOT,
        stdout=stdout,
        stderr=stderr,
    )


def test_a_terminal_is_told_how_to_watch_and_a_file_is_not(tmp_path: Path) -> None:
    port = free_port()
    config = tmp_path / "hint.toml"
    config.write_text(daemon_config("hint", port).replace('format = "json"', 'format = "console"'))
    master, slave = pty.openpty()
    proc = _run(config, slave)
    os.close(slave)
    seen = b""
    try:
        deadline = time.monotonic() + 60.0
        while HINT.format(port=port).encode() not in seen and time.monotonic() < deadline:
            if select.select([master], [], [], 0.5)[0]:
                try:
                    seen += os.read(master, 4096)
                except OSError:
                    break  # the daemon exited: the assertion below says what it printed
        assert HINT.format(port=port).encode() in seen, seen[-2000:]
        line = next(x for x in seen.decode(errors="replace").splitlines() if "watch it" in x)
        assert f"lidarloc echo --connect tcp/127.0.0.1:{port}" in line
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
        os.close(master)
    # Not a terminal (systemd's journal, a file): no hint among the log lines.
    log = tmp_path / "hint.log"
    with log.open("wb") as out:
        proc = _run(config, out.fileno(), out.fileno())  # the logs go to stdout
        try:
            deadline = time.monotonic() + 60.0
            while b"started" not in log.read_bytes():
                assert time.monotonic() < deadline and proc.poll() is None, log.read_text()
                time.sleep(0.1)
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
                # the daemon dumps its threads' stacks 3 s into a shutdown: they say where
                said = log.read_text()[-6000:]
                raise AssertionError(f"no exit 10 s after SIGTERM:\n{said}") from None
    assert b"watch it" not in log.read_bytes()
