"""The monitor's web side (aiohttp): the static page, a JSON snapshot and the WebSocket push.

Routes:
  * `GET /` and `GET /static/{file}`: the page (files of this package's `static/`);
  * `GET /api/fleet`: every robot as one JSON document (for curl, scripts and tests);
  * `GET /ws`: the push channel. The server sends JSON text frames: first
    `{"type": "hello", ...}` with every robot (trails in full, maps), then
    `{"type": "update", ...}` with only the robots that changed, each at most every
    PUSH_PERIOD_S, each carrying only the trail points that browser has not had yet, and an
    empty update every HEARTBEAT_S. Each browser has its own loop reading the latest-only fleet
    table, so a slow one skips states and never slows the others nor the Zenoh side.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from importlib import resources
from typing import Any, Protocol

import msgspec
from aiohttp import WSMsgType, web

from daemon.monitor.fleet import FleetState

PUSH_PERIOD_S = 0.1  # ≤ 10 updates per second per robot per browser
POLL_S = 0.02  # how often each browser's loop looks for changes
HEARTBEAT_S = 1.0  # an update even with nothing new: the page shows the Zenoh link is up
STATIC_FILES = {
    "index.html": "text/html",
    "monitor.js": "text/javascript",
    "monitor.css": "text/css",
}

_encode = msgspec.json.Encoder().encode


class LinkState(Protocol):
    """What the page is told about the Zenoh side (ZenohFeed is one)."""

    @property
    def connected(self) -> bool: ...

    endpoints: list[str]
    last_error: str


FLEET_KEY = web.AppKey("fleet", FleetState)
LINK_KEY = web.AppKey("link", LinkState)


def _static(name: str) -> bytes:
    return resources.files("daemon.monitor").joinpath("static", name).read_bytes()


def _link(app: web.Application) -> dict[str, Any]:
    link = app[LINK_KEY]
    return {"connected": link.connected, "connect": link.endpoints, "error": link.last_error}


async def index(request: web.Request) -> web.Response:
    return web.Response(body=_static("index.html"), content_type="text/html", charset="utf-8")


async def static_file(request: web.Request) -> web.Response:
    name = request.match_info["name"]
    if name not in STATIC_FILES:
        raise web.HTTPNotFound()
    return web.Response(body=_static(name), content_type=STATIC_FILES[name], charset="utf-8")


async def fleet_json(request: web.Request) -> web.Response:
    fleet = request.app[FLEET_KEY]
    now_s = time.monotonic()
    robots = [fleet.snapshot(r, 0, now_s, map_since=-1)[0] for r in fleet.robots()]
    body = _encode({"zenoh": _link(request.app), "robots": robots})
    return web.Response(body=body, content_type="application/json")


async def _push(ws: web.WebSocketResponse, app: web.Application) -> None:
    """One browser's loop: the robots that changed since it last heard, at its own pace.

    It looks every POLL_S (cheap: one version compare per robot) and sends a robot that changed
    at once unless it was sent less than PUSH_PERIOD_S ago, so an update is late by POLL_S at
    best and PUSH_PERIOD_S at worst, and no robot is sent more than 1 / PUSH_PERIOD_S a second.
    """
    fleet = app[FLEET_KEY]
    seen: dict[str, int] = {}
    cursors: dict[str, int] = {}
    maps: dict[str, int] = {}
    sent_s: dict[str, float] = {}
    kind = "hello"
    last_sent_s = 0.0
    while not ws.closed:
        now_s = time.monotonic()
        robots = []
        for robot in fleet.changed(seen):
            if now_s - sent_s.get(robot, -PUSH_PERIOD_S) < PUSH_PERIOD_S:
                continue  # sent just now: the next look takes the latest state
            snap, seen[robot], cursors[robot] = fleet.snapshot(
                robot, cursors.get(robot, 0), now_s, maps.get(robot, -1)
            )
            maps[robot] = snap["map_version"]
            sent_s[robot] = now_s
            robots.append(snap)
        if kind == "hello" or robots or now_s - last_sent_s >= HEARTBEAT_S:
            message = {
                "type": kind,
                "server_ms": time.time_ns() // 1_000_000,
                "zenoh": _link(app),
                "robots": robots,
            }
            await ws.send_str(_encode(message).decode())
            kind, last_sent_s = "update", now_s
        await asyncio.sleep(POLL_S)


async def websocket(request: web.Request) -> web.WebSocketResponse:
    ws = web.WebSocketResponse(heartbeat=10.0)
    await ws.prepare(request)
    pusher = asyncio.create_task(_push(ws, request.app))
    try:
        # The page sends nothing; reading is what notices the browser closing the channel.
        async for msg in ws:
            if msg.type == WSMsgType.ERROR:
                break
    finally:
        pusher.cancel()
        # The browser may go while a frame is on its way.
        with contextlib.suppress(asyncio.CancelledError, ConnectionError):
            await pusher
    return ws


def make_app(fleet: FleetState, link: LinkState) -> web.Application:
    """The aiohttp application serving `fleet`; `link` describes the Zenoh side."""
    app = web.Application()
    app[FLEET_KEY] = fleet
    app[LINK_KEY] = link
    app.router.add_get("/", index)
    app.router.add_get("/static/{name}", static_file)
    app.router.add_get("/api/fleet", fleet_json)
    app.router.add_get("/ws", websocket)
    return app


__all__ = ["HEARTBEAT_S", "PUSH_PERIOD_S", "LinkState", "make_app"]
