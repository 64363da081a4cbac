"""What the daemon and soak benchmarks need of the daemon subprocess: a port, its memory and CPU
from /proc, and a clean stop."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
from collections.abc import Sequence
from pathlib import Path


def free_port() -> int:
    """A TCP port free on loopback right now (for the benchmark's Zenoh endpoint)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


DAEMON_UP_S = 60.0  # the longest a daemon may take to listen, its kernels loaded from the cache


def warm_kernels() -> None:
    """Compile (or load) the estimator's kernels in this process before any daemon starts.

    A cold numba cache compiles for ~40 s of CPU in the first process that uses it (minutes on a
    loaded machine), which would land in a daemon's start-up and past its deadline to come up;
    the daemons, with the same environment, then load the cache. Says so when it compiled.
    """
    import sys

    from estimator import kernels

    took_s = kernels.warm_up()
    if took_s > 5.0:
        print(f"compiled the estimator's kernels in {took_s:.0f} s (cached)", file=sys.stderr)


def dies_with_us(argv: Sequence[str]) -> list[str]:
    """`argv` run so that the kernel sends it SIGTERM when this benchmark dies.

    A benchmark killed outright (SIGKILL, an OOM, a closed terminal) never reaches the `finally`
    that stops its daemons: an orphaned soak daemon once held a pty for hours, and new ptys reuse
    its number. `setpriv --pdeathsig` (util-linux, on every Debian) arms the parent-death signal
    and execs the command, so the pid is the command's; without setpriv, `argv` as it is.
    """
    setpriv = shutil.which("setpriv")
    return [setpriv, "--pdeathsig", "TERM", "--", *argv] if setpriv else list(argv)


def cpu_s(pid: int) -> float:
    """User + system CPU seconds the process has used."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def memory_mb(pid: int) -> tuple[float, float]:
    """(resident, peak resident) memory of the process, MB."""
    values = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, rest = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            values[key] = int(rest.split()[0]) / 1024.0
    return values.get("VmRSS", 0.0), values.get("VmHWM", 0.0)


def stop(proc: subprocess.Popen[bytes], timeout_s: float = 5.0) -> None:
    """SIGTERM, as systemd stops it; SIGKILL if it has not exited within `timeout_s`."""
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout_s)
