"""The unit's sandbox admits what the daemon really does.

systemd is not running here, so the filters cannot be applied for real. Instead the daemon runs on
its simulated lidar under strace until it publishes poses and is stopped, and every system call,
socket family and memory protection it used is checked against lidarloc.service's
SystemCallFilter=, RestrictAddressFamilies= and MemoryDenyWriteExecute=. A call outside them would
fail with EPERM on the robot (SystemCallErrorNumber=EPERM) or, worse, kill it.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import time
from collections.abc import Callable
from functools import cache
from pathlib import Path

import pytest
import zenoh
from deploy_daemon import Poses, daemon
from deploy_fleet import client_config, fleet_robot_config, router_config
from deploy_support import DEPLOY, Pki, parse_unit

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("strace") is None, reason="strace not installed"),
    pytest.mark.skipif(
        shutil.which("systemd-analyze") is None,
        reason="systemd-analyze not installed (Debian: apt-get install systemd)",
    ),
]

CALL = re.compile(r"^\d+\s+([a-z0-9_]+)\(")


@cache
def syscall_set(name: str) -> frozenset[str]:
    """A system call name, or a systemd @group expanded recursively."""
    if not name.startswith("@"):
        return frozenset({name})
    listing = subprocess.run(
        ["systemd-analyze", "syscall-filter", "--no-pager", name],
        capture_output=True,
        text=True,
        timeout=30,
        check=True,
    ).stdout
    names: set[str] = set()
    for line in listing.splitlines()[1:]:
        entry = line.strip().split(" ")[0]
        if entry and not entry.startswith("#"):
            names |= syscall_set(entry)
    return frozenset(names)


def allowed_syscalls(filters: list[str]) -> set[str]:
    """systemd's rule: the first SystemCallFilter= is an allow list; later ~ lines remove from
    it and later plain lines add to it."""
    assert filters and not filters[0].startswith("~"), "expected an allow list first"
    allowed: set[str] = set()
    for value in filters:
        names = set().union(*(syscall_set(n) for n in value.lstrip("~").split()))
        allowed = allowed - names if value.startswith("~") else allowed | names
    return allowed


def traced_run(config: Path, subscriber: Callable[[], zenoh.Session], trace: Path) -> list[str]:
    """Run the daemon under strace until a `subscriber()` session has 5 poses, SIGTERM it, and
    return the trace lines; the daemon must exit 0."""
    with daemon(config, wrapper=["strace", "-f", "-qq", "-o", str(trace)]) as running:
        poses = Poses()
        session = subscriber()
        try:
            sub = session.declare_subscriber("robots/*/lidarloc/pose", poses)
            poses.wait(5, running, within_s=60.0)
            sub.undeclare()
        finally:
            session.close()
        # SIGTERM goes to the daemon, strace's child; strace then exits with the daemon's status.
        tracer = running.proc.pid
        children = Path(f"/proc/{tracer}/task/{tracer}/children").read_text().split()
        os.kill(int(children[0]), signal.SIGTERM)
        assert running.proc.wait(timeout=30) == 0, running.output()[-3000:]
    return trace.read_text().splitlines()


def check_sandbox(lines: list[str]) -> None:
    """The traced system calls, socket families, memory protections, /proc reads, device opens
    and file writes all fit lidarloc.service."""
    svc = parse_unit((DEPLOY / "lidarloc.service").read_text())["Service"]
    allowed = allowed_syscalls(svc["SystemCallFilter"])
    families = set(" ".join(svc["RestrictAddressFamilies"]).split())
    # The estimator's compiled kernels (numba) need executable pages made at run time: the unit
    # relaxes MemoryDenyWriteExecute for them, and keeps their cache in its CacheDirectory.
    compiled = svc["MemoryDenyWriteExecute"] == ["no"]
    if compiled:
        env = dict(e.split("=", 1) for e in " ".join(svc["Environment"]).split())
        cache_dirs = [f"/var/cache/{d}/" for d in " ".join(svc["CacheDirectory"]).split()]
        assert any(env["NUMBA_CACHE_DIR"].startswith(d) for d in cache_dirs), env
    else:
        assert svc["MemoryDenyWriteExecute"] == ["yes"]
    text = "\n".join(lines)

    used = {m[1] for line in lines if (m := CALL.match(line))}
    assert used, "strace recorded nothing"
    assert sorted(used - allowed) == []
    used_families = set(re.findall(r"\bsocket\((AF_[A-Z0-9]+)", text))
    assert used_families <= families, sorted(used_families - families)
    wx = [
        line
        for line in lines
        if re.search(r"\b(mmap|mprotect|pkey_mprotect)\(.*PROT_EXEC", line)
        and ("PROT_WRITE" in line or "mprotect(" in line)
    ]
    assert compiled or wx == []
    # ProcSubset=pid and ProtectProc=invisible leave only the process's own /proc entries. One
    # read outside them is glibc's: malloc opens /proc/sys/vm/overcommit_memory when it makes a
    # new arena (more threads allocating at once, as under load); under the unit the open fails
    # and malloc keeps its default, so it is allowed by its exact path.
    proc_paths = set(re.findall(r'\bopen(?:at)?\([^"]*"/proc/([^"]+)"', text))
    proc_paths.discard("sys/vm/overcommit_memory")
    # libffi (under llvmlite, the compiled kernels' LLVM) looks in /proc/mounts for a place to map
    # its trampolines; refused, it maps them anonymously, which MemoryDenyWriteExecute=no allows.
    # LLVM also reads /proc/cpuinfo (counting cores); hidden, it falls back (x86 asks cpuid for
    # the CPU it compiles for, so the kernels' cache, written under the unit, stays consistent).
    if compiled:
        proc_paths -= {"mounts", "cpuinfo"}
    proc_entries = {path.split("/")[0] for path in proc_paths}
    assert {
        e for e in proc_entries if e not in ("self", "thread-self") and not e.isdigit()
    } == set()
    # ProtectSystem=strict: it writes only to devices, its private /tmp and its own directories.
    written = {
        m[1]
        for line in lines
        if re.search(r"O_WRONLY|O_RDWR|O_CREAT", line)
        and (m := re.search(r'\bopen(?:at)?\([^"]*"([^"]+)"', line))
    }
    writable = ("/dev/", "/tmp/", "/run/lidarloc/", "/var/lib/lidarloc/", "/var/cache/lidarloc/")
    assert sorted(p for p in written if not p.startswith(writable)) == []
    # DevicePolicy=closed: the standard pseudo devices and the DeviceAllow= ones, nothing else.
    opened = set(re.findall(r'\bopen(?:at)?\([^"]*"(/dev/[^"]+)"', text))
    devices = re.compile(
        r"/dev/(null|zero|full|random|urandom|ptmx|pts/\d+|lidar|ttyUSB\d+|ttyACM\d+|shm/.*)$"
    )
    assert sorted(d for d in opened if not devices.match(d)) == []


def test_loopback_daemon_stays_inside_the_units_sandbox(tmp_path: Path, port: int) -> None:
    """The daemon on loopback: only allowed system calls, socket families, devices and writes,
    no writable+executable memory, only its own /proc entries."""
    config = tmp_path / "lidarloc.toml"
    config.write_text(
        f'[lidar]\nmodel = "sim"\n[zenoh]\nlisten = ["tcp/127.0.0.1:{port}"]\n'
        '[log]\nformat = "json"\n'
    )
    client_cfg = {
        "mode": "client",
        "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    check_sandbox(traced_run(config, lambda: _connect(client_cfg), tmp_path / "strace.txt"))


def test_fleet_daemon_stays_inside_the_units_sandbox(tmp_path: Path, pki: Pki, port: int) -> None:
    """The same on the fleet profile (TLS to the router, access control), as a robot runs it."""
    router = zenoh.open(router_config(DEPLOY / "zenoh" / "fleet-router.json5", port, pki))
    try:
        config = fleet_robot_config(tmp_path, port, pki)

        def monitor() -> zenoh.Session:
            return zenoh.open(client_config(port, pki.ca, pki.leaves["fleet-monitor"]))

        check_sandbox(traced_run(config, monitor, tmp_path / "strace.txt"))
    finally:
        router.close()


def _connect(cfg: dict[str, object]) -> zenoh.Session:
    """A loopback client of the daemon, retried while the daemon (slowed by strace) starts."""
    deadline = time.monotonic() + 60.0
    while True:
        try:
            return zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))
        except zenoh.ZError:
            assert time.monotonic() < deadline, "the daemon never listened"
            time.sleep(0.2)
