"""Progress bars: drawn on a real terminal (a pty), silent off one, with --quiet or --json."""

from __future__ import annotations

import io
import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_mcap import write_sim_log

from daemon.progress import log_scan_count, progress

ROOT = Path(__file__).resolve().parents[2]
N_SCANS = 60


@pytest.fixture
def sim_log(tmp_path: Path) -> Path:
    log = tmp_path / "sim.clf"
    write_sim_log(log, N_SCANS)
    return log


def on_pty(*args: str) -> tuple[int, str, str]:
    """`lidarloc ARGS` with stderr on a pty: (exit code, stdout, what the terminal got)."""
    master, slave = pty.openpty()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "daemon", *args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=slave,
            text=True,
        )
        os.close(slave)
        got = b""
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                try:
                    chunk = os.read(master, 65536)
                except OSError:  # the child closed the terminal
                    break
                if not chunk:
                    break
                got += chunk
            elif proc.poll() is not None:
                break
        out, _ = proc.communicate(timeout=30)
    finally:
        os.close(master)
    return proc.returncode, out, got.decode(errors="replace")


def test_eval_draws_a_bar_on_a_terminal(sim_log: Path, tmp_path: Path) -> None:
    code, out, terminal = on_pty("eval", str(sim_log), "--out", str(tmp_path / "t.txt"))
    assert code == 0, terminal
    assert "sim.clf" in terminal and f"/{N_SCANS}" in terminal  # desc and the counted total
    assert "\r" in terminal  # redrawn in place
    assert "trajectory written to" in out


@pytest.mark.parametrize("flag", ["--quiet", "--json"])
def test_eval_is_quiet_on_a_terminal_when_asked(sim_log: Path, tmp_path: Path, flag: str) -> None:
    code, out, terminal = on_pty("eval", str(sim_log), "--out", str(tmp_path / "t.txt"), flag)
    assert code == 0
    assert terminal == ""
    assert out


def test_map_build_draws_a_bar_then_says_it_optimises(sim_log: Path, tmp_path: Path) -> None:
    pytest.importorskip("gtsam", reason="map building needs the map extra (gtsam)")
    code, out, terminal = on_pty("map", "build", str(sim_log), "--out", str(tmp_path / "m"))
    assert code == 0, terminal
    assert "map sim.clf" in terminal and f"/{N_SCANS}" in terminal and "\r" in terminal
    assert f"{N_SCANS} scans tracked, optimising the pose graph" in terminal
    assert "map written to" in out
    code, out, terminal = on_pty(
        "map", "build", str(sim_log), "--out", str(tmp_path / "q"), "--quiet"
    )
    assert code == 0 and terminal == "" and "map written to" in out


def test_eval_is_silent_off_a_terminal(sim_log: Path, tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "daemon", "eval", str(sim_log), "--out", str(tmp_path / "t.txt")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0
    assert done.stderr == ""


def test_helper_counts_only_when_it_draws(sim_log: Path) -> None:
    calls = []

    def total() -> int:
        calls.append(1)
        return log_scan_count(sim_log)

    with progress(total, desc="x", stream=io.StringIO()) as bar:
        bar.update(5)
    assert not bar.shown and calls == []
    master, slave = pty.openpty()
    try:
        with os.fdopen(slave, "w", closefd=False) as tty:
            with progress(total, desc="x", stream=tty, enabled=False) as quiet:
                quiet.update()
            assert not quiet.shown and calls == []
            with progress(total, desc="x", stream=tty) as shown:
                shown.update(3)
            assert shown.shown and calls == [1]
    finally:
        os.close(slave)
        os.close(master)
    assert log_scan_count(sim_log) == N_SCANS
    assert log_scan_count(sim_log, limit=7) == 7
    assert log_scan_count(sim_log.with_name("missing.clf")) == 0
