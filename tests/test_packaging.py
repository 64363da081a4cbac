"""pyproject.toml: every dependency bounded by what the suite runs on, no stale package data."""

from __future__ import annotations

import tomllib
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
# Packages whose API (not only a command line) the project calls: bounded by the next major.
API_DEPENDENCIES = {"numpy", "pyserial", "eclipse-zenoh", "msgspec", "pytest", "hypothesis"}
# The dev extra's tools: a test run installs `[test]` only.
DEV_ONLY = {
    Requirement(t).name
    for t in PROJECT["project"]["optional-dependencies"]["dev"]
    if not t.startswith("lidarloc")
}


def requirements() -> list[Requirement]:
    project = PROJECT["project"]
    texts = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        texts += [t for t in extra if not t.startswith("lidarloc")]
    return [Requirement(t) for t in texts]


@pytest.mark.parametrize("req", requirements(), ids=str)
def test_each_dependency_has_the_lower_bound_it_was_tested_with(req: Requirement) -> None:
    """A lower bound, which the installed version (the one this suite runs on) satisfies."""
    lower = [s for s in req.specifier if s.operator == ">="]
    assert lower, f"{req} has no lower bound"
    try:
        installed = Version(version(req.name))
    except PackageNotFoundError:
        # The dev tools (ruff, mypy) are not in the test environment the README installs.
        assert req.name in DEV_ONLY, f"{req.name} is a dependency but not installed"
        pytest.skip(f"{req.name} is a dev tool, not installed in this environment")
    assert req.specifier.contains(installed, prereleases=True), f"{installed} outside {req}"


@pytest.mark.parametrize("req", [r for r in requirements() if r.name in API_DEPENDENCIES], ids=str)
def test_api_dependencies_stop_before_the_next_major(req: Requirement) -> None:
    """An upper bound on the next major: Zenoh's config keys and API changed between majors."""
    (lower,) = [Version(s.version) for s in req.specifier if s.operator == ">="]
    (upper,) = [Version(s.version) for s in req.specifier if s.operator == "<"]
    assert upper == Version(f"{max(lower.major + 1, 1)}"), req


def test_package_data_globs_match_files() -> None:
    """Every package-data pattern names files that exist (a stale entry misleads packagers)."""
    package_data = PROJECT["tool"].get("setuptools", {}).get("package-data", {})
    for package, patterns in package_data.items():
        for pattern in patterns:
            assert list((ROOT / package).glob(pattern)), f"{package}/{pattern} matches nothing"
