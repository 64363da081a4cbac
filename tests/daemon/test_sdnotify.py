"""sd_notify: datagrams to $NOTIFY_SOCKET (path and abstract), a no-op without it."""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from daemon import sdnotify


@pytest.fixture
def notify_socket(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[socket.socket]:
    path = tmp_path / "notify"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(2.0)
    monkeypatch.setenv("NOTIFY_SOCKET", str(path))
    yield sock
    sock.close()


class TestNotify:
    def test_ready_status_watchdog_stopping_arrive(self, notify_socket: socket.socket) -> None:
        """Each call sends one datagram with the sd_notify(3) fields."""
        assert sdnotify.ready("ok: sim")
        assert notify_socket.recv(4096) == b"READY=1\nSTATUS=ok: sim"
        assert sdnotify.watchdog()
        assert notify_socket.recv(4096) == b"WATCHDOG=1"
        assert sdnotify.status("no_device")
        assert notify_socket.recv(4096) == b"STATUS=no_device"
        assert sdnotify.stopping()
        assert notify_socket.recv(4096) == b"STOPPING=1"

    def test_abstract_socket(self, monkeypatch: pytest.MonkeyPatch) -> None:
        """An '@' address is the abstract namespace, as systemd sets it in containers."""
        name = f"lidarloc-test-{os.getpid()}"
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
            sock.bind("\0" + name)
            sock.settimeout(2.0)
            monkeypatch.setenv("NOTIFY_SOCKET", "@" + name)
            assert sdnotify.watchdog()
            assert sock.recv(4096) == b"WATCHDOG=1"

    def test_no_socket_is_a_no_op(self, monkeypatch: pytest.MonkeyPatch) -> None:
        """Outside systemd nothing is sent and nothing fails."""
        monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
        assert sdnotify.ready() is False
        monkeypatch.setenv("NOTIFY_SOCKET", "/nonexistent/notify")
        assert sdnotify.watchdog() is False  # systemd gone: still no exception


class TestWatchdogInterval:
    def test_half_of_watchdog_usec(self, monkeypatch: pytest.MonkeyPatch) -> None:
        """The ping interval is half of WatchdogSec, as sd_watchdog_enabled(3) advises."""
        monkeypatch.setenv("WATCHDOG_USEC", "4000000")
        monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
        assert sdnotify.watchdog_interval_s() == 2.0

    def test_other_pid_or_unset_means_no_watchdog(self, monkeypatch: pytest.MonkeyPatch) -> None:
        """A watchdog meant for another process (or none) is ignored."""
        monkeypatch.setenv("WATCHDOG_USEC", "4000000")
        monkeypatch.setenv("WATCHDOG_PID", str(os.getpid() + 1))
        assert sdnotify.watchdog_interval_s() is None
        monkeypatch.delenv("WATCHDOG_USEC")
        assert sdnotify.watchdog_interval_s() is None
