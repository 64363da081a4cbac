"""The monitor's latest-only fleet table and its option checks, without Zenoh or HTTP."""

from __future__ import annotations

import math

import pytest

from daemon.monitor import fleet as fleet_module
from daemon.monitor.command import OptionError, is_loopback, parse_connect, parse_listen
from daemon.monitor.fleet import FleetState, map_view
from protocol import Corner, Corners, Pose, Status


def pose(seq: int, x: float, y: float = 0.0, **fields: object) -> Pose:
    return Pose(robot="r", seq=seq, stamp_ns=1, x=x, y=y, theta=0.0, **fields)  # type: ignore[arg-type]


def test_snapshot_carries_only_trail_points_the_reader_has_not_had() -> None:
    state = FleetState()
    for i in range(5):
        state.on_pose("r", pose(i, i * 0.1), now_s=float(i))
    snap, version, cursor = state.snapshot("r", 0, now_s=5.0)
    assert [p[0] for p in snap["trail"]["points"]] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert state.changed({"r": version}) == []
    state.on_pose("r", pose(5, 0.5), now_s=5.0)
    state.on_pose("r", pose(6, 0.505), now_s=5.1)  # 5 mm: not a new trail point
    assert state.changed({"r": version}) == ["r"]
    snap, _, cursor = state.snapshot("r", cursor, now_s=5.1)
    assert snap["trail"]["points"] == [[0.5, 0.0, 0]] and snap["trail"]["reset"] is False
    assert snap["pose"]["seq"] == 6 and snap["pose"]["x"] == 0.505


def test_a_reader_far_behind_gets_what_the_ring_still_holds(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(fleet_module, "TRAIL_MAX_POINTS", 4)
    state = FleetState()
    for i in range(10):
        state.on_pose("r", pose(i, float(i)), now_s=float(i))
    snap, _, cursor = state.snapshot("r", 2, now_s=10.0)
    assert snap["trail"]["reset"] is True and snap["trail"]["from"] == 6
    assert [p[0] for p in snap["trail"]["points"]] == [6.0, 7.0, 8.0, 9.0]
    assert cursor == 10


def test_discontinuity_and_frame_change_start_a_new_trail_segment() -> None:
    state = FleetState()
    state.on_pose("r", pose(0, 0.0), 0.0)
    state.on_pose("r", pose(1, 1.0), 0.1)
    state.on_pose("r", pose(2, 5.0, discontinuity=True), 0.2)
    state.on_pose("r", pose(3, 5.0, frame="map"), 0.3)  # same place, new frame: a point anyway
    points = state.snapshot("r", 0, 0.3)[0]["trail"]["points"]
    assert points == [[0.0, 0.0, 0], [1.0, 0.0, 0], [5.0, 0.0, 1], [5.0, 0.0, 2]]


def test_corners_are_placed_on_the_pose_of_their_own_scan() -> None:
    state = FleetState()
    state.on_pose("r", pose(7, 1.0), 0.0)
    state.on_pose("r", pose(8, 2.0), 0.1)
    state.on_corners(
        "r", Corners(robot="r", seq=7, stamp_ns=1, corners=[Corner(x=1, y=0, angle=1)]), 0.1
    )
    corners = state.snapshot("r", 0, 0.1)[0]["corners"]
    assert corners["exact"] is True and corners["pose"]["x"] == 1.0
    state.on_corners("r", Corners(robot="r", seq=99, stamp_ns=1), 0.2)
    corners = state.snapshot("r", 0, 0.2)[0]["corners"]
    assert corners["exact"] is False and corners["pose"]["seq"] == 8  # the latest, flagged


def test_laser_frame_items_are_drawn_from_the_laser_on_its_mount() -> None:
    state = FleetState()
    state.on_pose("r", Pose(robot="r", seq=3, stamp_ns=1, x=1.0, y=2.0, theta=math.pi / 2), 0.0)
    corners = Corners(robot="r", seq=3, stamp_ns=1, points=[(1.0, 0.0)])
    state.on_corners("r", corners, 0.0)
    snap = state.snapshot("r", 0, 0.0)[0]
    assert snap["corners"]["pose"]["x"] == 1.0  # no status yet: the robot's own pose
    # a laser 0.3 m ahead of the robot's centre, turned by 90°
    mount = (0.3, 0.0, math.pi / 2)
    state.on_status("r", Status(robot="r", stamp_ns=1, state="ok", laser_mount=mount), 0.1)
    snap = state.snapshot("r", 0, 0.1)[0]
    for drawn in (snap["corners"]["pose"], snap["scan"]["pose"]):
        # the robot faces +y: 0.3 m ahead is (1.0, 2.3), and the laser faces −x
        assert (drawn["x"], drawn["y"]) == pytest.approx((1.0, 2.3))
        assert drawn["theta"] == pytest.approx(math.pi)
    assert snap["pose"]["x"] == 1.0 and snap["pose"]["y"] == 2.0  # the robot itself unmoved


def test_non_finite_messages_are_rejected_and_counted() -> None:
    state = FleetState()
    assert state.on_pose("r", pose(0, 1.0), 0.0)
    assert not state.on_pose("r", pose(1, math.nan), 0.1)
    assert not state.on_status(
        "r", Status(robot="r", stamp_ns=1, state="ok", scan_rate_hz=math.inf), 0.1
    )
    snap = state.snapshot("r", 0, 0.2)[0]
    assert snap["rejected"] == 2 and snap["pose"]["x"] == 1.0 and snap["status"] is None


def test_liveliness_alive_gone_and_back() -> None:
    state = FleetState()
    state.on_pose("r", pose(0, 0.0), 0.0)
    assert state.snapshot("r", 0, 0.0)[0]["alive"] is None  # data before any token
    state.on_alive("r", True, 1.0, wall_ms=1000)
    assert state.needs_map() == ["r"]
    state.on_alive("r", False, 2.0, wall_ms=2000)
    state.on_alive("r", False, 3.0, wall_ms=3000)  # a second DELETE keeps the first time
    snap = state.snapshot("r", 0, now_s=4.0)[0]
    assert (snap["alive"], snap["gone_at_ms"], snap["gone_age_s"]) == (False, 2000, 2.0)
    assert snap["age_s"] == 4.0 and state.needs_map() == []
    state.on_alive("r", True, 5.0, wall_ms=5000)
    snap = state.snapshot("r", 0, now_s=5.0)[0]
    assert (snap["alive"], snap["gone_at_ms"], snap["alive_since_ms"]) == (True, None, 5000)


def test_pose_rate_is_measured_over_the_recent_window() -> None:
    state = FleetState()
    for i in range(41):
        state.on_pose("r", pose(i, 0.0), now_s=i * 0.1)  # 10 Hz for 4 s
    assert state.snapshot("r", 0, now_s=4.0)[0]["pose_rate_hz"] == pytest.approx(10.0)
    assert state.snapshot("r", 0, now_s=10.0)[0]["pose_rate_hz"] == 0.0  # silent since


def test_map_view_keeps_what_it_recognises() -> None:
    view = map_view(
        {
            "resolution": 0.1,
            "width": 100,
            "height": 50,
            "origin": [1.0, 2.0, 0.0],
            "lines": [[0, 0, 1, 1], [0, "x", 1, 1], [0, 0, 1, float("nan")]],
            "keyframes": [[0.0, 0.0, 0.1], {"x": 1.0, "y": 1.0}],
        }
    )
    assert view["bounds"] == {"x": 1.0, "y": 2.0, "width_m": 10.0, "height_m": 5.0}
    assert view["lines"] == [[0.0, 0.0, 1.0, 1.0]]
    assert view["keyframes"] == [[0.0, 0.0], [1.0, 1.0]]
    assert map_view({"origin": "nowhere"}) == {
        "frame": "map",
        "lines": [],
        "corners": [],
        "keyframes": [],
        "name": "",
    }


@pytest.mark.parametrize("host", ["127.0.0.1", "127.8.9.10", "::1", "localhost"])
def test_loopback_hosts(host: str) -> None:
    assert is_loopback(host)


def test_listen_values() -> None:
    assert parse_listen("127.0.0.1:8080", allow_remote=False) == ("127.0.0.1", 8080)
    assert parse_listen("[::1]:0", allow_remote=False) == ("::1", 0)
    assert parse_listen("0.0.0.0:8080", allow_remote=True) == ("0.0.0.0", 8080)
    with pytest.raises(OptionError, match="--allow-remote"):
        parse_listen("0.0.0.0:8080", allow_remote=False)
    with pytest.raises(OptionError, match="HOST:PORT"):
        parse_listen("::1:8080", allow_remote=False)


def test_connect_values() -> None:
    for good in (
        "tcp/127.0.0.1:7447",
        "tls/router.fleet:7447#root_ca_certificate_file=/ca.pem",
        "tcp/[::1]:7447",
        "unixsock-stream//tmp/zenoh.sock",
    ):
        assert parse_connect(good) == good
    for bad in ("127.0.0.1:7447", "tcp/", "tcp/127.0.0.1:0", "tcp/:7447"):
        with pytest.raises(OptionError):
            parse_connect(bad)
