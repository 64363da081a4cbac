"""`lidarloc monitor` in a real browser: headless Debian chromium driven by Playwright, two real
daemons on loopback meeting the monitor through a router (as on a fleet).

zenohd is not installable here; a Python session in router mode stands in for it. Skips where
chromium or Playwright is missing. With LIDARLOC_SCREENSHOTS=1 the screenshot is written to
docs/img/monitor.png (the README's picture), else into the test's tmp folder.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
from _monitor import FakeRobot, MonitorProcess
from harness import ROOT, DaemonProcess, free_port, poll

from daemon.zenoh_session import loopback_defaults

CHROMIUM = Path("/usr/bin/chromium")
sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
pytestmark = pytest.mark.skipif(
    not (CHROMIUM.exists() or shutil.which("chromium")),
    reason="no chromium: install Debian's package (apt-get install -y chromium)",
)
# Debian's chromium as root needs --no-sandbox; the rest keeps it quiet and light on 2 cores.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"]
LIVELINESS_S = 10.0  # Zenoh's default lease: a dead peer's token goes within it at the latest


def daemon_toml(robot: str, router: str, seed: int) -> str:
    return (
        f'[robot]\nid = "{robot}"\n[lidar]\nmodel = "sim"\n'
        f'[zenoh]\nmode = "client"\nlisten = []\nconnect = ["{router}"]\n'
        f'[log]\nformat = "json"\nlevel = "info"\n[sim]\nseed = {seed}\n'
        "[daemon]\npoints_hz = 2.0\n"  # the page draws the scans' points too
    )


@pytest.fixture
def fleet(tmp_path: Path) -> Any:
    """A router, two daemons (r1, r2) that are its clients, and a monitor connected to it."""
    router_endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(
        zenoh.Config.from_json5(json.dumps(loopback_defaults("router", listen=[router_endpoint])))
    )
    daemons = {
        robot: DaemonProcess(tmp_path, robot, daemon_toml(robot, router_endpoint, i))
        for i, robot in enumerate(("r1", "r2"), start=1)
    }
    monitor = MonitorProcess(tmp_path, router_endpoint)
    try:
        yield monitor, daemons
    finally:
        for daemon in daemons.values():
            daemon.stop()
        monitor.stop()
        router.close()


def card_state(page: Any) -> dict[str, dict[str, str]]:
    """What each robot card shows: its state, its pose fields, its badge."""
    return dict(
        page.evaluate(
            """() => Object.fromEntries([...document.querySelectorAll('section.robot')].map(
                c => [c.dataset.robot, {state: c.dataset.state, seq: c.dataset.seq,
                      x: c.dataset.x, y: c.dataset.y,
                      badge: c.querySelector('.badge').textContent,
                      status: c.querySelector('.f-state').textContent}]))"""
        )
    )


@pytest.mark.slow  # ~15 s: two daemons start, then a kill and the liveliness loss
def test_fleet_page_shows_both_robots_moving_then_one_gone(
    fleet: tuple[MonitorProcess, dict[str, DaemonProcess]], tmp_path: Path
) -> None:
    monitor, daemons = fleet

    def publishing(robot: str) -> bool:
        snap = monitor.robot(robot)
        return bool(snap and snap["alive"] and snap["pose"] and snap["pose"]["seq"] > 5)

    # Daemons take a few seconds to start (imports, the simulated lidar): wait for both to be
    # publishing, so that the 3 s below measures the page, not the daemons' start.
    poll(lambda: publishing("r1") and publishing("r2"), timeout_s=60.0, interval_s=0.2)

    errors: list[str] = []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 960, "height": 640})
            page.on("pageerror", lambda exc: errors.append(f"pageerror: {exc}"))
            page.on(
                "console",
                lambda msg: errors.append(f"console: {msg.text}") if msg.type == "error" else None,
            )
            page.goto(monitor.url)
            page.wait_for_function(
                "document.querySelectorAll('section.robot[data-state=alive]').length === 2",
                timeout=3000,
            )
            assert page.locator("#link").get_attribute("data-state") == "up"
            first = card_state(page)
            assert set(first) == {"r1", "r2"}
            assert all(c["status"] == "ok" for c in first.values()), first

            # Poses move: each card's sequence number grows and its position changes.
            page.wait_for_function(
                """(first) => [...document.querySelectorAll('section.robot')].every(c =>
                    Number(c.dataset.seq) > Number(first[c.dataset.robot].seq) + 5 &&
                    (c.dataset.x !== first[c.dataset.robot].x ||
                     c.dataset.y !== first[c.dataset.robot].y))""",
                arg=first,
                timeout=10000,  # ~1 s at 10 Hz; generous for a loaded machine
            )
            time.sleep(2.0)  # a little more trail for the picture

            daemons["r1"].signal(signal.SIGKILL)
            killed_s = time.monotonic()
            page.wait_for_function(
                "document.querySelector('section.robot[data-robot=r1]').dataset.state === 'gone'",
                timeout=LIVELINESS_S * 1000,
            )
            gone_after_s = time.monotonic() - killed_s
            after = card_state(page)
            assert after["r1"]["badge"].startswith("gone at"), after
            assert after["r2"]["state"] == "alive", after
            seq_r2 = int(after["r2"]["seq"])
            page.wait_for_function(
                f"Number(document.querySelector('section.robot[data-robot=r2]').dataset.seq)"
                f" > {seq_r2}",
                timeout=10000,
            )
            time.sleep(0.5)  # let the page draw the latest push before the picture

            shot = (
                ROOT / "docs" / "img" / "monitor.png"
                if os.environ.get("LIDARLOC_SCREENSHOTS") == "1"
                else tmp_path / "monitor.png"
            )
            shot.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(shot), full_page=True)
            # Both canvases drew something: not a blank (single-colour) canvas.
            colours = page.evaluate(
                """() => [...document.querySelectorAll('canvas')].map(cv => {
                    const d = cv.getContext('2d').getImageData(0, 0, cv.width, cv.height).data;
                    const seen = new Set();
                    for (let i = 0; i < d.length; i += 16)
                        seen.add(d[i] << 16 | d[i + 1] << 8 | d[i + 2]);
                    return seen.size; })"""
            )
        finally:
            browser.close()

    assert errors == []
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 10_000
    assert len(colours) == 2 and min(colours) > 3, colours
    assert gone_after_s < LIVELINESS_S
    assert daemons["r2"].alive()


@pytest.mark.slow  # chromium's start is most of it
def test_robot_serving_a_map_is_drawn_on_it(tmp_path: Path) -> None:
    """A robot answering robots/{robot}/lidarloc/map: the card names the map and counts its
    lines, the pose is shown in the map frame, and nothing fails in the page."""
    robot = FakeRobot("m1", free_port())
    meta = {
        "name": "hall",
        "resolution": 0.05,
        "width": 200,
        "height": 120,
        "origin": [-1.0, -1.0, 0.0],
        "lines": [[-1.0, -1.0, 9.0, -1.0], [9.0, -1.0, 9.0, 5.0]],
        "corners": [[9.0, -1.0]],
    }
    queryable = robot.session.declare_queryable(
        robot.keys.all.replace("**", "map"),
        lambda q: q.reply(q.key_expr, json.dumps(meta).encode(), encoding="application/json"),
    )
    monitor = MonitorProcess(tmp_path, robot.endpoint)
    errors: list[str] = []
    try:
        robot.declare_alive()
        poll(lambda: (monitor.robot("m1") or {}).get("map"), timeout_s=10.0)
        for i in range(5):
            robot.seq = i
            robot.pose(2.0 + i * 0.5, 1.0, 0.3, frame="map")
            robot.corners([(1.0, 0.5, True), (2.0, -1.0, False)])
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
            try:
                page = browser.new_page(viewport={"width": 480, "height": 640})
                page.on("pageerror", lambda exc: errors.append(f"pageerror: {exc}"))
                page.goto(monitor.url)
                page.wait_for_function(
                    "document.querySelector('section.robot[data-robot=m1]')?.dataset.seq === '4'",
                    timeout=5000,
                )
                card = page.locator("section.robot[data-robot=m1]")
                assert card.locator(".f-map").text_content() == "hall (map): 2 lines, 1 corners"
                assert "(map, #4)" in (card.locator(".f-pose").text_content() or "")
                page.screenshot(path=str(tmp_path / "map.png"))
            finally:
                browser.close()
    finally:
        queryable.undeclare()
        monitor.stop()
        robot.close()
    assert errors == []
