"""The wall clock steps under a running daemon (NTP, `date -s`): the published stamps move once
per step, the step is logged once and counted in `status`, and no pose moves.

The daemon's wall clock is stepped through its test hook (`daemon/hooks.py`): the system's
clock plus an offset read from a file, which the test rewrites. Everything else is the real
daemon on its simulated lidar, over Zenoh.
"""

from __future__ import annotations

import itertools
import math
import time
from pathlib import Path

from _support import Collector, DaemonProcess, client_session, daemon_config, poll, query
from support import free_port

from protocol import Pose, Status, robot_keys

HOUR_S = 3600.0


def test_a_stepped_wall_clock_moves_the_stamps_once_and_no_pose(tmp_path: Path) -> None:
    robot, port = "clock-01", free_port()
    offset = tmp_path / "wall-offset-s"
    offset.write_text("0")
    # No odometry: the simulated base lives on the unstepped clock of this process, and its
    # samples would (rightly) be refused as an hour off after the step.
    config = daemon_config(robot, port, extra='[odometry]\nsource = "none"')
    env = {"LIDARLOC_TEST_HOOKS": "1", "LIDARLOC_TEST_WALL_OFFSET_FILE": str(offset)}
    daemon = DaemonProcess(tmp_path, "clock", config, env)
    session = None
    try:
        session = client_session(f"tcp/127.0.0.1:{port}")
        seen = Collector(session, f"robots/{robot}/lidarloc/**")
        poll(lambda: len(seen.messages(Pose)) >= 10 or None, timeout_s=60.0)
        offset.write_text(str(HOUR_S))  # an hour forward (a wrong RTC corrected) ...
        # held past the drivers' device-clock filter's 3 s hold, which would otherwise hide a
        # step that reached the scans' stamps
        time.sleep(4.5)
        offset.write_text("0")  # ... and back
        time.sleep(1.5)
        keys = robot_keys(robot)
        ((ok, status),) = query(session, keys.status)
        seen.close()
    finally:
        if session is not None:
            session.close()
        code = daemon.stop()
    assert code == 0, daemon.logs()[-3000:]
    assert ok and isinstance(status, Status)
    assert status.clock_steps == 2 and math.isclose(status.clock_step_s, -HOUR_S, abs_tol=0.5)
    assert daemon.logs().count("wall_clock_stepped") == 2

    poses = sorted(seen.messages(Pose), key=lambda p: p.seq)
    assert len(poses) >= 30
    steps_s = [(b.stamp_ns - a.stamp_ns) * 1e-9 for a, b in itertools.pairwise(poses)]
    jumps = [s for s in steps_s if abs(s) > 100.0]
    assert len(jumps) == 2, jumps  # one stamp jump per step ...
    assert math.isclose(jumps[0], HOUR_S, abs_tol=0.5)
    assert math.isclose(jumps[1], -HOUR_S, abs_tol=0.5)
    assert all(0.0 < s < 1.0 for s in steps_s if abs(s) <= 100.0), steps_s  # ... scan periods else
    # ... and no pose jump: the robot moves as it did, by at most its speed per scan.
    for a, b in itertools.pairwise(poses):
        assert not b.discontinuity
        assert math.hypot(b.x - a.x, b.y - a.y) <= 0.3 * (b.seq - a.seq), (a, b)
    # the statuses published meanwhile carry the stepped wall clock too
    statuses = seen.messages(Status)
    assert any(abs(s.stamp_ns * 1e-9 - time.time() - HOUR_S) < 60.0 for s in statuses)
