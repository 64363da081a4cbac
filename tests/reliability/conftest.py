"""Fixtures for the reliability tests, and a summary of the measured recovery times.

Each fault test records what it measured (`figures.add(...)`); the figures are printed at the end
of the pytest run (they go into the README), whatever the capture mode.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from reliability_support import _FIGURES, Figures, Rig, running_rig


@pytest.fixture(scope="session")
def figures() -> Figures:
    return _FIGURES


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if not _FIGURES.rows:
        return
    terminalreporter.section("lidarloc reliability figures")
    for test, name, value, unit in _FIGURES.rows:
        terminalreporter.write_line(f"{test:<34} {name:<44} {value:10.3f} {unit}")


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    """One daemon on one fake RPLIDAR for a module's fault tests; poses flowing at the start."""
    with running_rig(tmp_path_factory.mktemp("rig"), "rel") as rig:
        yield rig
