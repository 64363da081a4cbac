"""The import rule of DESIGN.md: each layer imports only what it may."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# package -> top-level modules it must never import
FORBIDDEN = {
    "protocol": {"daemon", "drivers", "estimator", "serial", "zenoh", "structlog"},
    "estimator": {"daemon", "drivers", "protocol", "serial", "zenoh", "structlog"},
    "drivers": {"daemon", "zenoh", "protocol"},
    # Map files: numpy, PyYAML and estimator only (the daemon loads maps without gtsam).
    "maps": {"daemon", "drivers", "protocol", "serial", "zenoh", "structlog", "gtsam"},
}


def imported_top_levels(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_respects_import_rule(package: str) -> None:
    """No module of a layer imports a package the design forbids it."""
    offenders = {
        str(path.relative_to(ROOT)): sorted(imported_top_levels(path) & FORBIDDEN[package])
        for path in sorted((ROOT / package).rglob("*.py"))
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_import_rule_checker_sees_imports(tmp_path: Path) -> None:
    """The checker itself finds plain, dotted and from-imports (so the rule test can fail)."""
    probe = tmp_path / "probe.py"
    probe.write_text("import zenoh\nimport serial.tools\nfrom structlog import get_logger\n")
    assert imported_top_levels(probe) == {"zenoh", "serial", "structlog"}
