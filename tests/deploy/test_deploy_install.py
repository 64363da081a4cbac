"""deploy/install.sh, staged into a DESTDIR from a copy of the checkout (the live system is never
touched: no user is created and nothing is reloaded in a DESTDIR)."""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from deploy_support import DEPLOY

CHECKOUT = DEPLOY.parent
SKIP = {"tests", "build", "dist", "out"}


def copy_checkout(dest: Path) -> Path:
    """The project's sources without venv, caches, tests or build output: what a robot gets."""
    for entry in CHECKOUT.iterdir():
        if entry.name.startswith(".") or entry.name in SKIP or entry.name.endswith(".egg-info"):
            continue
        if entry.is_dir():
            shutil.copytree(
                entry, dest / entry.name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc")
            )
        else:
            shutil.copy2(entry, dest / entry.name)
    return dest


def install(src: Path, destdir: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = dict(
        os.environ,
        DESTDIR=str(destdir),
        PYTHON=sys.executable,
        # lidarloc alone: its dependencies are the dev venv's business, and this keeps the
        # test fast; the build backend still comes from the package index.
        LIDARLOC_PIP_ARGS="--no-deps",
    )
    return subprocess.run(
        ["bash", str(src / "deploy" / "install.sh"), *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.slow
def test_install_stages_everything_and_runs_again_without_losing_edits(tmp_path: Path) -> None:
    """A staged install writes the venv with the lidarloc script, the unit, the rule, the user and
    the config with private modes; a second run succeeds, keeps an edited config and puts the new
    default beside it."""
    (tmp_path / "src").mkdir()
    src = copy_checkout(tmp_path / "src")
    root = tmp_path / "root"
    done = install(src, root)
    assert done.returncode == 0, done.stdout + done.stderr

    script = root / "opt/lidarloc/venv/bin/lidarloc"
    assert os.access(script, os.X_OK)
    assert script.read_text().startswith(f"#!{root}/opt/lidarloc/venv/bin/python")
    for staged, original, want in [
        ("etc/systemd/system/lidarloc.service", "lidarloc.service", 0o644),
        ("etc/udev/rules.d/99-lidar.rules", "99-lidar.rules", 0o644),
        ("etc/sysusers.d/lidarloc.conf", "lidarloc.sysusers", 0o644),
        ("etc/lidarloc/lidarloc.toml", "lidarloc.toml", 0o640),
        ("etc/lidarloc/zenoh/fleet-client.json5", "zenoh/fleet-client.json5", 0o640),
        ("etc/lidarloc/zenoh/cli-client.json5", "zenoh/cli-client.json5", 0o640),
        ("opt/lidarloc/share/fleet-router.json5", "zenoh/fleet-router.json5", 0o644),
    ]:
        assert (root / staged).read_bytes() == (DEPLOY / original).read_bytes(), staged
        assert mode(root / staged) == want, staged
    assert mode(root / "etc/lidarloc/tls") == 0o750
    assert "staged only: nothing reloaded" in done.stdout

    if shutil.which("systemd-analyze") and Path("/usr/lib/systemd/system").is_dir():
        # The staged unit against the staged, real console script.
        shutil.copytree("/usr/lib/systemd/system", root / "usr/lib/systemd/system", symlinks=True)
        verify = subprocess.run(
            ["systemd-analyze", "verify", f"--root={root}", "lidarloc.service"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert verify.returncode == 0, verify.stderr

    config = root / "etc/lidarloc/lidarloc.toml"
    edited = config.read_text().replace('id = "z250-01"', 'id = "z250-07"')
    config.write_text(edited)
    again = install(src, root)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "exists: upgrading lidarloc" in again.stdout
    assert config.read_text() == edited
    assert (root / "etc/lidarloc/lidarloc.toml.new").read_bytes() == (
        DEPLOY / "lidarloc.toml"
    ).read_bytes()
    assert not (root / "etc/lidarloc/zenoh/cli-client.json5.new").exists()


def test_dry_run_prints_the_plan_and_changes_nothing(tmp_path: Path) -> None:
    """--dry-run lists every command it would run and creates no file at all."""
    root = tmp_path / "root"
    done = install(CHECKOUT, root, "--dry-run")
    assert done.returncode == 0, done.stdout + done.stderr
    assert (
        f"+ install -D -m 0644 {DEPLOY}/lidarloc.service {root}/etc/systemd/system/lidarloc.service"
        in done.stdout
    )
    assert f"-m venv {root}/opt/lidarloc/venv" in done.stdout
    assert "pip install" in done.stdout
    assert not root.exists()


def test_unknown_option_is_a_usage_error(tmp_path: Path) -> None:
    """A mistyped option exits 2 with one line on stderr and does nothing."""
    done = install(CHECKOUT, tmp_path / "root", "--enabel")
    assert done.returncode == 2
    assert done.stderr.strip() == "install.sh: unknown option: --enabel (try --help)"
    assert not (tmp_path / "root").exists()
