"""`lidarloc bench startup [--runs N] [--json]`: from `lidarloc run` to its first pose.

Starts the daemon on its embedded default (the simulated lidar, a Zenoh peer on a free loopback
port) N times, and measures from the process's start to (1) its Zenoh listener accepting a
client and (2) the first pose at a subscriber. The kernels are compiled (or loaded) here first,
so every run starts on a warm cache, as a robot's daemon does after its first start; the cold
compile is a one-off (`docs/speed.md`). Prints median and max of each; the target is a first
pose within 2 s on a warm cache.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from daemon.benchmarks.process import DAEMON_UP_S, dies_with_us, free_port, stop, warm_kernels

TARGET_S = 2.0


def one_start(tmp: Path) -> tuple[float, float]:
    """(seconds to the listener, seconds to the first pose) of one daemon start."""
    import zenoh

    from daemon.zenoh_session import loopback_defaults

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    config = tmp / "startup.toml"
    config.write_text(
        f'[robot]\nid = "startup"\n[zenoh]\nlisten = ["{endpoint}"]\n[log]\nlevel = "warning"\n'
    )
    client = zenoh.Config.from_json5(json.dumps(loopback_defaults("client", connect=[endpoint])))
    started = time.monotonic()
    proc = subprocess.Popen(
        dies_with_us([sys.executable, "-m", "daemon", "run", "--config", str(config)]),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    session = None
    try:
        while session is None:
            try:
                session = zenoh.open(client)
            except zenoh.ZError:
                if time.monotonic() - started > DAEMON_UP_S or proc.poll() is not None:
                    raise RuntimeError("the daemon did not come up") from None
                time.sleep(0.01)
        listening_s = time.monotonic() - started
        sub = session.declare_subscriber(
            "robots/startup/lidarloc/pose", zenoh.handlers.FifoChannel(16)
        )
        sample = sub.recv()
        first_pose_s = time.monotonic() - started
        assert sample is not None
        sub.undeclare()  # type: ignore[no-untyped-call]
        return listening_s, first_pose_s
    finally:
        if session is not None:
            session.close()  # type: ignore[no-untyped-call]
        stop(proc)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="lidarloc bench startup", description=__doc__)
    parser.add_argument("--runs", type=int, default=5, help="daemon starts (default 5)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("need --runs ≥ 1")
    warm_kernels()
    with tempfile.TemporaryDirectory(prefix="lidarloc-startup-") as tmp:
        runs = [one_start(Path(tmp)) for _ in range(args.runs)]
    listening = [r[0] for r in runs]
    first = [r[1] for r in runs]
    figures = {
        "runs": args.runs,
        "listening_s": {"median": statistics.median(listening), "max": max(listening)},
        "first_pose_s": {"median": statistics.median(first), "max": max(first)},
        "target_s": TARGET_S,
    }
    if args.json:
        print(json.dumps(figures))
        return 0
    print(f"lidarloc run → first pose, warm kernel cache, {args.runs} starts:")
    for name, values in (("listener up", listening), ("first pose", first)):
        print(f"  {name:<12}  median {statistics.median(values):.2f} s, max {max(values):.2f} s")
    print(f"  (target: first pose within {TARGET_S:.0f} s)")
    return 0
