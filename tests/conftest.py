"""Shared test fixtures: benchmark-log location and free loopback ports."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def shared_data_dir() -> Path | None:
    """The shared benchmark logs: $LIDARLOC_DATA, else ../shared/data beside the checkout."""
    env = os.environ.get("LIDARLOC_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(ROOT.parent / "shared" / "data")
    for path in candidates:
        if (path / "carmen").is_dir():
            return path
    return None


@pytest.fixture
def carmen_dir() -> Path:
    """The CARMEN logs folder; skips the test when the shared data is absent."""
    data = shared_data_dir()
    if data is None:
        pytest.skip("benchmark logs not found: set LIDARLOC_DATA or provide ../shared/data/carmen")
    return data / "carmen"


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.fixture
def port() -> int:
    return free_port()
