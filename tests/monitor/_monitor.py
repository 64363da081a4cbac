"""Helpers for the monitor tests: the monitor as a subprocess, a fake robot on real Zenoh."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import urllib.request
from pathlib import Path
from typing import Any

import zenoh
from harness import ROOT, poll

from daemon.zenoh_session import loopback_defaults
from protocol import Codec, Corner, Corners, Pose, Status, robot_keys
from protocol.messages import Segment

CODEC = Codec()


class MonitorProcess:
    """`python -m daemon monitor --listen 127.0.0.1:0 --connect ...`; its URL from its stderr."""

    def __init__(self, tmp_path: Path, *connect: str, name: str = "monitor") -> None:
        self.log_path = tmp_path / f"{name}.log"
        self._log = self.log_path.open("wb")
        args = [sys.executable, "-m", "daemon", "monitor", "--listen", "127.0.0.1:0"]
        for endpoint in connect:
            args += ["--connect", endpoint]
        self.proc = subprocess.Popen(
            args,
            cwd=ROOT,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        self.url = poll(self._url, timeout_s=20.0, interval_s=0.05)

    def _url(self) -> str | None:
        if self.proc.poll() is not None:
            raise AssertionError(f"monitor exited {self.proc.returncode}: {self.logs()}")
        found = re.search(r"http://127\.0\.0\.1:\d+/", self.logs())
        return found.group(0) if found else None

    def logs(self) -> str:
        return self.log_path.read_text(errors="replace")

    def fleet(self) -> dict[str, Any]:
        """GET /api/fleet."""
        with urllib.request.urlopen(self.url + "api/fleet", timeout=5.0) as reply:
            return dict(json.load(reply))

    def robot(self, robot: str) -> dict[str, Any] | None:
        return next((r for r in self.fleet()["robots"] if r["robot"] == robot), None)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self._log.close()
        return int(self.proc.returncode)


class FakeRobot:
    """A Zenoh peer listening on loopback that speaks as a lidarloc daemon would: a liveliness
    token, poses, corners and status, each sent when the test says so."""

    def __init__(self, robot: str, port: int, session: zenoh.Session | None = None) -> None:
        self.robot = robot
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.keys = robot_keys(robot)
        config = json.dumps(loopback_defaults("peer", listen=[self.endpoint]))
        self._own_session = session is None
        self.session = session or zenoh.open(zenoh.Config.from_json5(config))
        self.token: zenoh.LivelinessToken | None = None
        self.seq = 0

    def declare_alive(self) -> None:
        self.token = self.session.liveliness().declare_token(self.keys.alive)

    def drop_alive(self) -> None:
        assert self.token is not None
        self.token.undeclare()
        self.token = None

    def put(self, key: str, payload: bytes, encoding: str = "application/json") -> None:
        self.session.put(key, payload, encoding=zenoh.Encoding(encoding))

    def pose(self, x: float, y: float, theta: float = 0.0, **fields: Any) -> Pose:
        pose = Pose(robot=self.robot, seq=self.seq, stamp_ns=1, x=x, y=y, theta=theta, **fields)
        self.put(self.keys.pose, CODEC.encode(pose))
        return pose

    def corners(
        self,
        points: list[tuple[float, float, bool]],
        lines: list[tuple[float, float, float, float]] | None = None,
        scan: list[tuple[float, float]] | None = None,
    ) -> None:
        message = Corners(
            robot=self.robot,
            seq=self.seq,
            stamp_ns=1,
            corners=[Corner(x=x, y=y, angle=1.0, matched=m) for x, y, m in points],
            lines=[Segment(x1=a, y1=b, x2=c, y2=d) for a, b, c, d in lines or []],
            points=list(scan or []),
        )
        self.put(self.keys.corners, CODEC.encode(message))

    def status(self, state: str = "ok", scan_rate_hz: float = 10.0) -> None:
        message = Status(robot=self.robot, stamp_ns=1, state=state, scan_rate_hz=scan_rate_hz)  # type: ignore[arg-type]
        self.put(self.keys.status, CODEC.encode(message))

    def close(self) -> None:
        """Close the session if it is the robot's own, else drop the robot's token."""
        if self._own_session:
            self.session.close()
        elif self.token is not None:
            self.drop_alive()
