"""`lidarloc monitor` without a browser: the real monitor process, real Zenoh, a WebSocket client.

The robot here is a FakeRobot (a Zenoh peer publishing what a daemon would), so each test
controls exactly what is said and when: the browser tests run against real daemons.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from _monitor import FakeRobot, MonitorProcess
from harness import ROOT, free_port, poll

aiohttp = pytest.importorskip("aiohttp", reason="the monitor extra (aiohttp) is not installed")


async def _collect(
    url: str, until: Callable[[list[dict[str, Any]]], bool], timeout_s: float
) -> list[dict[str, Any]]:
    """Every message of the push channel, from the hello on, until `until(messages)` holds."""
    messages: list[dict[str, Any]] = []
    async with aiohttp.ClientSession() as http, http.ws_connect(url + "ws") as ws:
        deadline = time.monotonic() + timeout_s
        while not until(messages):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AssertionError(f"not met within {timeout_s} s; last: {messages[-1:]}")
            try:
                msg = await ws.receive(timeout=remaining)
            except TimeoutError:
                raise AssertionError(
                    f"not met within {timeout_s} s; last: {messages[-1:]}"
                ) from None
            assert msg.type == aiohttp.WSMsgType.TEXT, msg
            messages.append(json.loads(msg.data))
    return messages


def collect(
    url: str, until: Callable[[list[dict[str, Any]]], bool], timeout_s: float = 10.0
) -> list[dict[str, Any]]:
    return asyncio.run(_collect(url, until, timeout_s))


def seen_alive(monitor: MonitorProcess, robot: FakeRobot) -> None:
    """Declare the robot's token and wait until the monitor has it: its subscriptions, declared
    before its liveliness subscriber, are in place from then on."""
    robot.declare_alive()
    poll(lambda: (monitor.robot(robot.robot) or {}).get("alive") is True, timeout_s=10.0)


def latest(messages: list[dict[str, Any]], robot: str) -> dict[str, Any] | None:
    """The newest snapshot of `robot` in the pushed messages."""
    for message in reversed(messages):
        for snap in message["robots"]:
            if snap["robot"] == robot:
                return snap
    return None


@pytest.fixture(scope="module")
def peer() -> Any:
    """One listening Zenoh peer for the module; each test speaks as its own robot on it."""
    port = free_port()
    first = FakeRobot("t0", port)
    yield first
    first.session.close()


@pytest.fixture(scope="module")
def monitor(tmp_path_factory: pytest.TempPathFactory, peer: FakeRobot) -> Any:
    """One monitor for the module (it takes seconds to start on a loaded machine)."""
    mon = MonitorProcess(tmp_path_factory.mktemp("monitor"), peer.endpoint)
    yield mon
    assert mon.stop() == 0, mon.logs()


_ROBOT_IDS = iter(range(1, 1000))


@pytest.fixture
def robot(peer: FakeRobot) -> Any:
    fake = FakeRobot(f"t{next(_ROBOT_IDS)}", int(peer.endpoint.rsplit(":", 1)[1]), peer.session)
    yield fake
    fake.close()


def test_push_channel_delivers_a_robots_pose_corners_and_status(
    robot: FakeRobot, monitor: MonitorProcess
) -> None:
    """A robot with a token appears in the hello or an update, with its pose, its corners on
    the pose of the same scan, its status, and its trail."""
    seen_alive(monitor, robot)
    robot.status(state="degraded", scan_rate_hz=7.5)
    robot.seq = 3
    robot.pose(1.0, 2.0, 0.5)
    robot.corners([(1.0, 0.0, True), (0.0, 2.0, False)])

    def complete(messages: list[dict[str, Any]]) -> bool:
        snap = latest(messages, robot.robot)
        return bool(snap and snap["alive"] and snap["pose"] and snap["corners"] and snap["status"])

    messages = collect(monitor.url, complete)
    assert messages[0]["type"] == "hello"
    assert messages[-1]["zenoh"]["connected"] is True
    snap = latest(messages, robot.robot)
    assert snap is not None
    assert (snap["pose"]["x"], snap["pose"]["y"], snap["pose"]["seq"]) == (1.0, 2.0, 3)
    assert snap["status"]["state"] == "degraded" and snap["status"]["scan_rate_hz"] == 7.5
    assert snap["corners"]["exact"] is True and snap["corners"]["pose"]["seq"] == 3
    assert snap["corners"]["points"] == [[1.0, 0.0, True], [0.0, 2.0, False]]
    trail = [
        p
        for m in messages
        for s in m["robots"]
        if s["robot"] == robot.robot
        for p in s["trail"]["points"]
    ]
    assert trail == [[1.0, 2.0, 0]]
    # This robot serves no map: its first snapshot says none, later ones leave the map out.
    snaps = [s for m in messages for s in m["robots"] if s["robot"] == robot.robot]
    assert snaps[0]["map"] is None and all(s.get("map") is None for s in snaps)


def test_the_scans_lines_and_points_reach_the_page_on_their_own_scans_pose(
    robot: FakeRobot, monitor: MonitorProcess
) -> None:
    """Lines come with every corners message; points only with a few a second: a message
    without points leaves the last scan's points on the page, drawn from that scan's pose."""
    seen_alive(monitor, robot)
    robot.seq = 7
    robot.pose(1.0, 0.0, 0.0)
    robot.corners([], lines=[(0.5, -1.0, 0.5, 1.0)], scan=[(0.5, -1.0), (0.5, 0.0), (0.5, 1.0)])
    robot.seq = 8
    robot.pose(2.0, 0.0, 0.0)
    robot.corners([], lines=[(1.5, -1.0, 1.5, 1.0)])

    def both(messages: list[dict[str, Any]]) -> bool:
        snap = latest(messages, robot.robot)
        return bool(snap and snap["corners"] and snap["corners"]["seq"] == 8 and snap["scan"])

    snap = latest(collect(monitor.url, both), robot.robot)
    assert snap is not None
    assert snap["corners"]["lines"] == [[1.5, -1.0, 1.5, 1.0]]
    assert snap["corners"]["pose"]["seq"] == 8
    assert snap["scan"]["points"] == [[0.5, -1.0], [0.5, 0.0], [0.5, 1.0]]
    assert snap["scan"]["pose"]["seq"] == 7 and snap["scan"]["pose"]["x"] == 1.0


def test_robot_whose_token_goes_is_kept_as_gone(robot: FakeRobot, monitor: MonitorProcess) -> None:
    """Token loss turns the robot to gone with the time it went; it is not dropped; a token
    back makes it alive again."""
    seen_alive(monitor, robot)
    robot.pose(0.5, 0.0)
    poll(lambda: (monitor.robot(robot.robot) or {}).get("pose"), timeout_s=5.0)
    before_ms = time.time_ns() // 1_000_000
    robot.drop_alive()
    gone = poll(
        lambda: (r := monitor.robot(robot.robot)) and r["alive"] is False and r, timeout_s=5.0
    )
    assert before_ms - 1000 <= gone["gone_at_ms"] <= time.time_ns() // 1_000_000
    assert gone["pose"]["x"] == 0.5  # what it last said is still shown
    messages = collect(monitor.url, lambda m: bool(m))
    assert latest(messages, robot.robot)["alive"] is False  # a new browser sees it gone too
    robot.declare_alive()
    poll(lambda: (monitor.robot(robot.robot) or {}).get("alive") is True, timeout_s=5.0)


def test_pushes_are_throttled_and_end_on_the_latest_pose(
    robot: FakeRobot, monitor: MonitorProcess
) -> None:
    """Poses at several hundred per second reach a browser as at most ~10 updates a second,
    the last one carrying the last pose, and the trail arrives whole (in order, no gaps)."""
    seen_alive(monitor, robot)
    robot.pose(0.0, 0.0)
    collect(monitor.url, lambda m: bool(latest(m, robot.robot)), timeout_s=10.0)
    n = 600

    async def flood_and_watch() -> list[dict[str, Any]]:
        messages: list[dict[str, Any]] = []
        async with aiohttp.ClientSession() as http, http.ws_connect(monitor.url + "ws") as ws:
            messages.append(json.loads((await ws.receive(timeout=5.0)).data))  # the hello
            started = time.monotonic()
            for i in range(1, n + 1):
                robot.seq = i
                robot.pose(i * 0.05, 0.0)  # 5 cm apart: every pose is a trail point
                if i % 50 == 0:
                    await asyncio.sleep(0.05)
            while time.monotonic() - started < 30.0:
                msg = await ws.receive(timeout=10.0)
                messages.append(json.loads(msg.data))
                snap = latest(messages[-1:], robot.robot)
                if snap and snap["pose"]["seq"] == n:
                    break
            messages.append({"elapsed_s": time.monotonic() - started, "robots": []})
        return messages

    messages = asyncio.run(flood_and_watch())
    elapsed_s = messages.pop()["elapsed_s"]
    updates = [s for m in messages[1:] for s in m["robots"] if s["robot"] == robot.robot]
    assert updates[-1]["pose"]["seq"] == n
    # 10 Hz, with slack for the loop's own time; without a throttle there would be ~600.
    assert len(updates) <= 12 * elapsed_s + 3, (len(updates), elapsed_s)
    hello_trail = [
        p[0]
        for s in messages[0]["robots"]
        if s["robot"] == robot.robot
        for p in s["trail"]["points"]
    ]
    xs = hello_trail + [p[0] for s in updates for p in s["trail"]["points"]]
    assert xs == pytest.approx([0.0] + [i * 0.05 for i in range(1, n + 1)])


def test_bad_messages_are_counted_and_no_nan_reaches_the_page(
    robot: FakeRobot, monitor: MonitorProcess
) -> None:
    """Garbage and a MessagePack pose holding NaN are refused (counted), the good pose stays."""
    import msgspec

    seen_alive(monitor, robot)
    robot.pose(1.5, 0.0)
    poll(lambda: (monitor.robot(robot.robot) or {}).get("pose"), timeout_s=10.0)
    robot.put(robot.keys.pose, b"{not json")
    nan_pose = msgspec.msgpack.encode(
        {
            "kind": "pose",
            "robot": robot.robot,
            "seq": 9,
            "stamp_ns": 1,
            "x": float("nan"),
            "y": 0.0,
            "theta": 0.0,
        }
    )
    robot.put(robot.keys.pose, nan_pose, encoding="application/msgpack")
    snap = poll(
        lambda: (r := monitor.robot(robot.robot)) and r["rejected"] >= 2 and r, timeout_s=5.0
    )
    assert snap["pose"]["x"] == 1.5
    raw = json.dumps(monitor.fleet())
    assert "NaN" not in raw and "null" not in json.dumps(snap["pose"])


def test_a_served_map_is_drawn_data(robot: FakeRobot, monitor: MonitorProcess) -> None:
    """A robot answering robots/{robot}/lidarloc/map gets its map outline and lines pushed."""
    meta = {
        "resolution": 0.05,
        "width": 400,
        "height": 200,
        "origin": [-5.0, -2.0, 0.0],
        "lines": [[0.0, 0.0, 3.0, 0.0], {"x1": 3.0, "y1": 0.0, "x2": 3.0, "y2": "bad"}],
        "corners": [{"x": 3.0, "y": 0.0}],
        "name": "hall",
    }

    def answer(query: Any) -> None:
        query.reply(query.key_expr, json.dumps(meta).encode(), encoding="application/json")

    queryable = robot.session.declare_queryable(f"robots/{robot.robot}/lidarloc/map", answer)
    robot.declare_alive()
    snap = poll(lambda: (r := monitor.robot(robot.robot)) and r["map"] and r, timeout_s=10.0)
    assert snap["map"]["bounds"] == {"x": -5.0, "y": -2.0, "width_m": 20.0, "height_m": 10.0}
    assert snap["map"]["lines"] == [[0.0, 0.0, 3.0, 0.0]]  # the malformed one is dropped
    assert snap["map"]["corners"] == [[3.0, 0.0]] and snap["map"]["name"] == "hall"
    queryable.undeclare()


def test_monitor_started_before_any_daemon_waits_for_it(tmp_path: Path) -> None:
    """The page is served at once, says Zenoh is not reached yet, and fills once it is; when
    the daemon goes, the link shows down and the robot gone."""
    port = free_port()
    mon = MonitorProcess(tmp_path, f"tcp/127.0.0.1:{port}")
    try:
        assert mon.fleet()["zenoh"]["connected"] is False
        fake = FakeRobot("late", port)
        try:
            fake.declare_alive()
            poll(lambda: (mon.robot("late") or {}).get("alive") is True, timeout_s=10.0)
            assert mon.fleet()["zenoh"]["connected"] is True
        finally:
            fake.close()
        poll(lambda: mon.fleet()["zenoh"]["connected"] is False, timeout_s=5.0)
        assert (mon.robot("late") or {}).get("alive") is False
    finally:
        assert mon.stop() == 0


def test_page_and_its_files_are_served_with_nothing_from_elsewhere(
    robot: FakeRobot, monitor: MonitorProcess
) -> None:
    """/, the script and the style are served by the monitor; none names another host."""
    import urllib.error
    import urllib.request

    bodies = {}
    for path in ("", "static/monitor.js", "static/monitor.css"):
        with urllib.request.urlopen(monitor.url + path, timeout=5.0) as reply:
            assert reply.status == 200
            bodies[path] = reply.read().decode()
    assert "/static/monitor.js" in bodies[""] and "/static/monitor.css" in bodies[""]
    for text in bodies.values():
        assert "http://" not in text and "https://" not in text and "//cdn" not in text
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(monitor.url + "static/../command.py", timeout=5.0)
    assert err.value.code == 404


def run_monitor(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "daemon", "monitor", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )


@pytest.mark.parametrize(
    "args",
    [
        ["--listen", "0.0.0.0:8080"],
        ["--listen", "192.168.1.10:8080"],
        ["--listen", "warehouse.example:8080"],
        ["--listen", "127.0.0.1"],
        ["--listen", "127.0.0.1:99999"],
        ["--listen", "127.0.0.1:http"],
        ["--connect", "foo"],
        ["--connect", "tcp/127.0.0.1:notaport"],
        ["--connect", "tcp/127.0.0.1"],
        ["--connect", "xyz/127.0.0.1:7447"],
        ["--allow-remote", "--listen", "not-an-ip:8080"],
    ],
    ids=" ".join,
)
def test_bad_options_exit_78_with_one_line(args: list[str]) -> None:
    result = run_monitor(*args)
    assert result.returncode == 78, result
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lidarloc monitor: "), result.stderr
    assert "Traceback" not in result.stderr


def test_busy_listen_port_is_one_line_and_exit_1(tmp_path: Path) -> None:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        result = run_monitor("--listen", f"127.0.0.1:{port}")
    assert result.returncode == 1, result
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and f"cannot listen on 127.0.0.1:{port}" in lines[0], result.stderr


def test_missing_extra_is_one_line_naming_it() -> None:
    """Without aiohttp, the command names the extra to install instead of a traceback."""
    code = (
        "import sys; sys.modules['aiohttp'] = None\n"
        "from daemon.cli import main\n"
        "sys.exit(main(['monitor', '--listen', '127.0.0.1:0']))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=30
    )
    assert result.returncode == 78, result
    assert result.stderr.strip() == (
        "lidarloc monitor: needs the 'monitor' extra: pip install 'lidarloc[monitor]'"
    )
