"""Shared test fixtures: benchmark-log location and free loopback ports."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from harness import free_port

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


@pytest.fixture
def port() -> int:
    return free_port()
