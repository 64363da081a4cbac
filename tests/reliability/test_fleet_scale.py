"""The fleet benchmark's short version: a few robots on one router, as `lidarloc bench fleet`.

The full run (`lidarloc bench fleet --robots 50 --seconds 20`, figures in docs/reliability.md)
is a benchmark; these run the same code with 5 robots (one a real daemon on a fake RPLIDAR) for
a couple of seconds and check the accounting: every pose a lightweight robot sent reaches the
monitor and the zenoh CLI, latency is measured from the pose's own stamp, a slow monitor does
not hold the others back, and after a router crash every robot's poses come back.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from harness import ROOT
from reliability_support import Figures

from daemon.benchmarks.fleet_bench import run_fleet

ROBOTS = 5
BENCH_FLEET = (sys.executable, "-m", "daemon", "bench", "fleet")
DELIVERY_BOUND_PCT = 99.0  # loopback loses nothing; the slack is for a machine under load


@pytest.mark.slow
def test_small_fleet_delivers_every_pose_even_with_a_slow_monitor(figures: Figures) -> None:
    """5 robots, 2 s: ≥ 99 % delivered to the monitor and the CLI while another monitor lags."""
    f = run_fleet(ROBOTS, 2.0, daemons=1, slow_monitor=True, slow_ms=50.0)

    assert f["robots"] == ROBOTS and f["daemons"] == 1 and f["lightweight"] == ROBOTS - 1
    # 4 lightweight robots at 10 Hz for 2 s (a publisher late under load sends fewer)
    assert 0.5 * 2.0 * 10 * (ROBOTS - 1) <= f["poses_sent"] <= 2.0 * 10 * (ROBOTS - 1)
    assert f["publish_errors"] == 0 and f["monitor_bad_payloads"] == 0
    assert f["delivery_pct"] >= DELIVERY_BOUND_PCT, f
    assert f["poses_received"] <= f["poses_sent"]
    assert 0.0 < f["latency_ms"]["p50"] <= f["latency_ms"]["p99"] < 2000.0
    # (the real daemon's first pose reached the monitor through the router before the window
    # opened, or run_fleet raises; in the window it may lag on a loaded machine)
    assert f["monitor_other_messages"].get("corners", 0) > 0
    assert f["monitor_other_messages"].get("status", 0) > 0
    assert f["zenoh_cli"]["delivery_pct"] >= DELIVERY_BOUND_PCT, f["zenoh_cli"]
    slow = f["slow_monitor"]
    assert 0 < slow["poses_received"] <= f["poses_sent"]
    figures.add("fleet 5 robots 2 s", "delivery to the monitor", f["delivery_pct"], "%")
    figures.add("fleet 5 robots 2 s", "pose latency p99", f["latency_ms"]["p99"], "ms")
    figures.add("fleet 5 robots 2 s", "slow monitor's delivery", slow["delivery_pct"], "%")


@pytest.mark.slow
def test_every_robot_comes_back_after_a_router_crash(figures: Figures) -> None:
    """The router killed 1.5 s into a 4 s run and restarted: all robots' poses come back."""
    f = run_fleet(ROBOTS, 4.0, daemons=0, restart_router_at_s=1.5, cli=False)

    restart = f["router_restart"]
    assert restart["robots_back"] == ROBOTS
    assert restart["back_after_s"]["max"] < 2.0  # the sessions retry from 0.1 s, at most 1 s apart
    assert f["poses_received"] < f["poses_sent"]  # those sent to a dead router are lost ...
    # ... but only those: at most the outage and the reconnection's worth, per robot
    outage_s = restart["down_s"] + restart["back_after_s"]["max"] + 0.2
    assert f["poses_sent"] - f["poses_received"] <= ROBOTS * 10 * outage_s + ROBOTS
    figures.add(
        "fleet router restart", "poses back after (max)", restart["back_after_s"]["max"], "s"
    )


@pytest.mark.slow
def test_fleet_command_prints_the_json_figures() -> None:
    """`lidarloc bench fleet --json`: one object with the figures the issue asks for."""
    out = subprocess.run(
        [*BENCH_FLEET, "--robots", "3", "--seconds", "1", "--daemons", "0", "--no-cli", "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    assert figures["robots"] == 3
    assert figures["poses_sent"] > 0 and 0 <= figures["poses_received"] <= figures["poses_sent"]
    assert set(figures["latency_ms"]) >= {"p50", "p99"}
    assert figures["router"]["cpu_pct_of_core"] >= 0.0


def test_fleet_command_refuses_a_restart_outside_the_window() -> None:
    out = subprocess.run(
        [*BENCH_FLEET, "--seconds", "2", "--restart-router-at", "5"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "restart-router-at" in out.stderr
