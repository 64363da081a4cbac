"""deploy/99-lidar.rules: a stable /dev/lidar for every supported USB lidar adapter."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from deploy_support import DEPLOY

RULES = DEPLOY / "99-lidar.rules"
ADAPTERS = {
    ("10c4", "ea60"): "CP210x (RPLIDAR, YDLIDAR)",
    ("1a86", "7523"): "CH340 (LD06)",
    ("15d1", "0000"): "Hokuyo (ttyACM)",
}
TOKEN = re.compile(r'([A-Z_]+(?:\{[^}]*\})?)\s*(==|!=|\+=|:=|=)\s*"([^"]*)"')


def rules() -> list[list[tuple[str, str, str]]]:
    """Each rule line as (key, operator, value) triples; comments and blank lines dropped."""
    out = []
    for line in RULES.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        tokens = TOKEN.findall(line)
        rebuilt = ", ".join(f'{k}{op}"{v}"' for k, op, v in tokens)
        assert rebuilt == line, f"unparsed text in rule: {line}"
        out.append(tokens)
    return out


def test_every_adapter_gets_dev_lidar_for_dialout_only() -> None:
    """Each supported vendor:product pair is matched once and given SYMLINK lidar, group dialout,
    mode 0660 and the systemd tag."""
    seen = {}
    for tokens in rules():
        keys = {(k, op): v for k, op, v in tokens}
        pair = (keys.get(("ATTRS{idVendor}", "==")), keys.get(("ATTRS{idProduct}", "==")))
        if pair == (None, None):
            continue
        assert pair in ADAPTERS, f"unexpected adapter {pair}"
        assert pair not in seen, f"adapter {pair} matched twice"
        seen[pair] = keys
        assert keys[("SYMLINK", "+=")] == "lidar"
        assert keys[("GROUP", "=")] == "dialout"
        assert keys[("MODE", "=")] == "0660"
        assert keys[("TAG", "+=")] == "systemd"
        assert keys[("ENV{ID_MM_DEVICE_IGNORE}", "=")] == "1"  # ModemManager stays away
    assert set(seen) == set(ADAPTERS)
    # gpsd's 60-gpsd.rules asks for gpsdctl@ on the CP210x: this later rule takes it back.
    assert seen[("10c4", "ea60")][("ENV{SYSTEMD_WANTS}", "=")] == ""


def test_ftdi_adapters_get_a_1_ms_latency_timer_but_no_symlink() -> None:
    """ftdi_sio's default 16 ms latency timer would delay every scan; the rule lowers it for
    any FTDI tty and claims none of them as /dev/lidar."""
    ftdi = [
        dict(((k, op), v) for k, op, v in t) for t in rules() if ("DRIVERS", "==", "ftdi_sio") in t
    ]
    assert len(ftdi) == 1
    assert ftdi[0][("ATTR{device/latency_timer}", "=")] == "1"
    assert ("SYMLINK", "+=") not in ftdi[0]


def test_rules_skip_removal_and_non_tty_devices() -> None:
    """The GOTOs jump to a label that exists, so a removal or another subsystem matches nothing."""
    text = RULES.read_text()
    assert 'ACTION=="remove", GOTO="lidar_end"' in text
    assert 'SUBSYSTEM!="tty", GOTO="lidar_end"' in text
    assert text.rstrip().endswith('LABEL="lidar_end"')
    assert "gpsd" in text and "USBAUTO" in text


def udev_complaints(rules_dir: Path) -> list[str]:
    """udevadm's complaints about the rules files in `rules_dir`.

    systemd 253+ has `udevadm verify`; older udevadm only parses rules while simulating an event
    with `udevadm test`, so the folder is bind-mounted over /etc/udev/rules.d in a private mount
    namespace (root only), leaving the system's rules untouched.
    """
    udevadm = shutil.which("udevadm")
    if udevadm is None:
        pytest.skip("udevadm not installed (Debian: apt-get install udev)")
    files = sorted(str(p) for p in rules_dir.glob("*.rules"))
    has_verify = subprocess.run([udevadm, "verify", "--help"], capture_output=True, timeout=30)
    if has_verify.returncode == 0:
        done = subprocess.run(
            [udevadm, "verify", *files], capture_output=True, text=True, timeout=30
        )
        return [] if done.returncode == 0 else (done.stdout + done.stderr).splitlines()
    if shutil.which("unshare") is None or os.geteuid() != 0:
        pytest.skip("udevadm < 253 needs root and unshare to parse a rules file")
    script = f"mount --bind {rules_dir} /etc/udev/rules.d && {udevadm} test /sys/class/tty/ptmx"
    done = subprocess.run(
        ["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=60
    )
    output = done.stdout + done.stderr
    if "Reading rules file: /etc/udev/rules.d/99-lidar.rules" not in output:
        pytest.skip(f"cannot run udevadm test here: {output.strip()[-200:]}")
    return [line for line in output.splitlines() if line.startswith("/etc/udev/rules.d/")]


def test_udevadm_parses_the_rules_without_complaint(tmp_path: Path) -> None:
    """udev reads the file without an error, and does flag a misspelt key in a copy (so the check
    is real)."""
    good = tmp_path / "good"
    good.mkdir()
    shutil.copy(RULES, good / RULES.name)
    assert udev_complaints(good) == []
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / RULES.name).write_text(RULES.read_text().replace('GROUP="dialout"', 'GRUOP="dialout"'))
    assert any("GRUOP" in line for line in udev_complaints(bad))
