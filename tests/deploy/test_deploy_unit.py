"""deploy/lidarloc.service: the daemon's contract, systemd's own checks, the install paths."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
from deploy_support import DEPLOY, parse_unit

UNIT = DEPLOY / "lidarloc.service"
SYSTEM_UNITS = next(
    (p for p in (Path("/usr/lib/systemd/system"), Path("/lib/systemd/system")) if p.is_dir()), None
)
needs_analyze = pytest.mark.skipif(
    shutil.which("systemd-analyze") is None or SYSTEM_UNITS is None,
    reason="systemd-analyze not installed (Debian: apt-get install systemd)",
)


def service() -> dict[str, list[str]]:
    return parse_unit(UNIT.read_text())["Service"]


def seconds(value: str) -> float:
    match = re.fullmatch(r"(\d+(?:\.\d+)?)\s*(ms|s|min)?", value)
    assert match, f"not a simple time span: {value}"
    return float(match[1]) * {"ms": 0.001, "s": 1.0, "min": 60.0, None: 1.0}[match[2]]


def test_unit_speaks_the_daemons_notify_protocol() -> None:
    """Type=notify from the main process, a watchdog of a few seconds, restart on failure but not on
    a bad config (exit 78), journald priorities from the <N> prefix."""
    svc = service()
    assert svc["Type"] == ["notify"]
    assert svc["NotifyAccess"] == ["main"]
    assert 1.0 <= seconds(svc["WatchdogSec"][-1]) <= 30.0
    assert svc["Restart"] == ["on-failure"]
    assert "78" in " ".join(svc["RestartPreventExitStatus"]).split()
    assert svc["SyslogLevelPrefix"] == ["true"]
    assert svc["ExecStart"] == [
        "/opt/lidarloc/venv/bin/lidarloc run --config /etc/lidarloc/lidarloc.toml"
    ]


def test_unit_reaches_serial_lidars_and_no_other_device() -> None:
    """Closed device policy with the ttyUSB/ttyACM groups, the dialout group, and no PrivateDevices
    (which would hide /dev/ttyUSB*)."""
    svc = service()
    assert svc["DevicePolicy"] == ["closed"]
    assert set(svc["DeviceAllow"]) == {
        "char-ttyUSB rw",
        "char-ttyACM rw",
        "/dev/lidar rw",
        "/dev/ptmx rw",
        "char-pts rw",
    }
    assert svc.get("PrivateDevices", ["no"])[-1] in ("no", "false")
    assert svc["SupplementaryGroups"] == ["dialout"]
    for key in (
        "NoNewPrivileges",
        "ProtectHome",
        "PrivateTmp",
        "LockPersonality",
        "RestrictNamespaces",
    ):
        assert svc[key] == ["yes"], key
    assert svc["ProtectSystem"] == ["strict"]
    assert svc["CapabilityBoundingSet"] == [""]


def test_unit_user_and_paths_match_the_installer() -> None:
    """The unit runs as the user that lidarloc.sysusers creates, from the venv and config that
    install.sh writes."""
    svc = service()
    sysusers = [
        line.split()
        for line in (DEPLOY / "lidarloc.sysusers").read_text().splitlines()
        if line and not line.startswith("#")
    ]
    assert ["u", svc["User"][0]] == sysusers[0][:2]
    assert ["m", svc["User"][0], "dialout"] == sysusers[1]
    installer = (DEPLOY / "install.sh").read_text()
    assert "readonly PREFIX=/opt/lidarloc\n" in installer
    assert "readonly CONFDIR=/etc/lidarloc\n" in installer
    assert '"$CONFDIR/lidarloc.toml"' in installer


def make_root(root: Path, with_binary: bool) -> None:
    """A root for `systemd-analyze --root`: the system's units, ours, and the ExecStart binary."""
    shutil.copytree(SYSTEM_UNITS, root / "usr/lib/systemd/system", symlinks=True)  # type: ignore[arg-type]
    (root / "etc/systemd/system").mkdir(parents=True)
    shutil.copy(UNIT, root / "etc/systemd/system/lidarloc.service")
    if with_binary:
        binary = root / "opt/lidarloc/venv/bin/lidarloc"
        binary.parent.mkdir(parents=True)
        binary.write_text("#!/bin/sh\n")
        binary.chmod(0o755)


def analyze_verify(root: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["systemd-analyze", "verify", f"--root={root}", "lidarloc.service"],
        capture_output=True,
        text=True,
        timeout=60,
    )


@needs_analyze
def test_unit_passes_systemd_analyze_verify(tmp_path: Path) -> None:
    """`systemd-analyze verify` accepts the unit without a warning once its ExecStart exists, and
    refuses it while it does not (so the check is real)."""
    make_root(tmp_path / "ok", with_binary=True)
    done = analyze_verify(tmp_path / "ok")
    assert done.returncode == 0, done.stderr
    assert [line for line in done.stderr.splitlines() if "lidarloc" in line] == []

    make_root(tmp_path / "missing", with_binary=False)
    done = analyze_verify(tmp_path / "missing")
    assert done.returncode != 0
    assert "/opt/lidarloc/venv/bin/lidarloc" in done.stderr


@needs_analyze
def test_unit_security_exposure_is_at_most_2() -> None:
    """`systemd-analyze security --offline=true` rates the unit 2.0 or better."""
    done = subprocess.run(
        ["systemd-analyze", "security", "--offline=true", "--no-pager", str(UNIT)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    match = re.search(r"Overall exposure level for lidarloc\.service: (\d+(?:\.\d+)?)", done.stdout)
    assert match, done.stdout + done.stderr
    assert float(match[1]) <= 2.0
