"""systemd's readiness and watchdog protocol (sd_notify(3)) without a dependency.

Messages go as one datagram to $NOTIFY_SOCKET (a path, or '@' for the abstract namespace).
Outside systemd the variable is unset and every call is a cheap no-op returning False.
"""

from __future__ import annotations

import os
import socket


def _address() -> str | None:
    addr = os.environ.get("NOTIFY_SOCKET", "")
    if addr.startswith("@"):
        return "\0" + addr[1:]
    if addr.startswith("/"):
        return addr
    return None  # unset, or a transport we do not speak (vsock)


def notify(*fields: str) -> bool:
    """Send `fields` (e.g. "READY=1", "STATUS=…") to systemd; False when not under systemd."""
    addr = _address()
    if addr is None or not fields:
        return False
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
            sock.connect(addr)
            sock.sendall("\n".join(fields).encode())
    except OSError:
        return False  # systemd gone (shutdown) or socket unusable: nothing we can do about it
    return True


def ready(status: str = "") -> bool:
    """READY=1 (and a STATUS line): the service is up; systemd starts dependants now."""
    return notify("READY=1", *([f"STATUS={status}"] if status else []))


def status(text: str) -> bool:
    """STATUS=…: the one-line state `systemctl status` shows."""
    return notify(f"STATUS={text}")


def watchdog() -> bool:
    """WATCHDOG=1: the service is alive and making progress."""
    return notify("WATCHDOG=1")


def stopping(status: str = "") -> bool:
    """STOPPING=1: the service is shutting down."""
    return notify("STOPPING=1", *([f"STATUS={status}"] if status else []))


def watchdog_interval_s() -> float | None:
    """How often to ping: half of $WATCHDOG_USEC, or None when no watchdog is configured for us."""
    usec, pid = os.environ.get("WATCHDOG_USEC", ""), os.environ.get("WATCHDOG_PID", "")
    try:
        if not usec or (pid and int(pid) != os.getpid()):
            return None
        interval_s = int(usec) / 1e6 / 2.0
    except ValueError:
        return None
    return interval_s if interval_s > 0 else None
