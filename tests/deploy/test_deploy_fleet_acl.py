"""The fleet profile's access control, run for real on loopback.

A Python Zenoh session in router mode stands in for zenohd with deploy/zenoh/fleet-router.json5
(only its listen endpoint and certificate paths are replaced), and a robot session uses
deploy/zenoh/fleet-client.json5 the same way. Certificates come from the `pki` fixture; identity is
the certificate's CN, over mutual TLS.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import pytest
import zenoh
from deploy_fleet import (
    ALIVE,
    BASE_ODOM,
    POSE,
    REQUEST,
    ROBOT,
    SET_POSE,
    STATUS,
    client_config,
    replies,
    robot_config,
    router_config,
)
from deploy_support import DEPLOY, Pki


@dataclass
class Robot:
    """A stand-in for lidarloc's Zenoh side: the queryables and publications of DESIGN.md."""

    session: zenoh.Session
    set_pose_calls: list[bytes] = field(default_factory=list)
    odometry: list[bytes] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _keep: list[object] = field(default_factory=list)

    def __post_init__(self) -> None:
        s = self.session
        self._keep += [
            s.declare_subscriber(BASE_ODOM, self._on_odometry),
            s.declare_queryable(SET_POSE, self._on_set_pose),
            s.declare_queryable(POSE, self._answer(POSE, b'{"kind":"pose"}')),
            s.declare_queryable(STATUS, self._answer(STATUS, b'{"kind":"status"}')),
            s.liveliness().declare_token(ALIVE),
        ]
        self.pose = s.declare_publisher(POSE)

    def _on_set_pose(self, query: zenoh.Query) -> None:
        with query:
            with self._lock:
                self.set_pose_calls.append(query.payload.to_bytes() if query.payload else b"")
            query.reply(SET_POSE, b'{"ok":true}')

    def _on_odometry(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.odometry.append(sample.payload.to_bytes())

    def received_odometry(self) -> list[bytes]:
        with self._lock:
            return list(self.odometry)

    def _answer(self, key: str, payload: bytes) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            with query:
                query.reply(key, payload)

        return on_query


@dataclass
class Fleet:
    router: zenoh.Session
    robot: Robot
    manager: zenoh.Session
    monitor: zenoh.Session
    port: int


def _close_all(sessions: list[zenoh.Session]) -> None:
    for session in reversed(sessions):
        session.close()


@pytest.fixture
def fleet(pki: Pki, port: int) -> Iterator[Fleet]:
    """Router with the fleet ACL, a robot, the fleet manager and a monitor, all on loopback TLS."""
    opened: list[zenoh.Session] = []
    try:
        opened.append(zenoh.open(router_config(DEPLOY / "zenoh" / "fleet-router.json5", port, pki)))
        opened.append(zenoh.open(robot_config(port, pki)))
        robot = Robot(opened[-1])
        opened.append(zenoh.open(client_config(port, pki.ca, pki.leaves["fleet-manager"])))
        opened.append(zenoh.open(client_config(port, pki.ca, pki.leaves["fleet-monitor"])))
        yield Fleet(opened[0], robot, opened[2], opened[3], port)
    finally:
        _close_all(opened)


def publish_until(
    publish: Callable[[], None], received: Callable[[], bool], within_s: float = 5.0
) -> None:
    """Publish every 20 ms until `received()` holds: subscriptions take a moment to propagate."""
    deadline = time.monotonic() + within_s
    while not received():
        assert time.monotonic() < deadline, "nothing arrived before the deadline"
        publish()
        time.sleep(0.02)


def test_manager_may_set_pose(fleet: Fleet) -> None:
    """The fleet manager's set_pose reaches the robot's queryable and its reply comes back."""
    assert replies(fleet.manager, SET_POSE, REQUEST) == [b'{"ok":true}']
    assert fleet.robot.set_pose_calls == [REQUEST]


def test_manager_may_not_set_every_robot_at_once(fleet: Fleet) -> None:
    """A glob set_pose, which would move every robot to one pose, is refused even to the manager."""
    assert replies(fleet.manager, SET_POSE, REQUEST) == [b'{"ok":true}']  # reachable at all
    assert replies(fleet.manager, "robots/*/lidarloc/cmd/set_pose", REQUEST) == []
    assert fleet.robot.set_pose_calls == [REQUEST]


@pytest.mark.parametrize(
    "key", [SET_POSE, "robots/*/lidarloc/cmd/set_pose", "robots/*/lidarloc/cmd/**", "robots/**"]
)
def test_monitor_may_not_set_pose(fleet: Fleet, key: str) -> None:
    """A monitor's set_pose, direct or by a glob, gets no reply and never reaches the robot."""
    # First show that the robot's set_pose is reachable at all, so the refusal below is the ACL's.
    assert replies(fleet.manager, SET_POSE, REQUEST) == [b'{"ok":true}']
    assert replies(fleet.monitor, key, REQUEST) == []
    assert fleet.robot.set_pose_calls == [REQUEST]


def test_monitor_reads_pose_status_and_liveliness(fleet: Fleet) -> None:
    """A refused monitor still subscribes to poses, sees liveliness, and may get pose and status."""
    got: list[str] = []
    sub = fleet.monitor.declare_subscriber(
        "robots/*/lidarloc/**", lambda s: got.append(str(s.key_expr))
    )
    publish_until(lambda: fleet.robot.pose.put(b'{"kind":"pose"}'), lambda: len(got) >= 3)
    assert set(got) == {POSE}
    alive = [
        str(r.ok.key_expr)
        for r in fleet.monitor.liveliness().get("robots/*/lidarloc/alive", timeout=2.0)
        if r.ok
    ]
    assert alive == [ALIVE]
    assert replies(fleet.monitor, POSE) == [b'{"kind":"pose"}']
    assert replies(fleet.monitor, STATUS) == [b'{"kind":"status"}']
    sub.undeclare()


def test_robot_cannot_publish_as_another_robot(fleet: Fleet) -> None:
    """The router drops a robot's publication under another robot's id, and passes its own."""
    got: list[str] = []
    sub = fleet.monitor.declare_subscriber(
        "robots/*/lidarloc/**", lambda s: got.append(str(s.key_expr))
    )
    spoof = fleet.robot.session.declare_publisher("robots/z250-02/lidarloc/pose")

    def both() -> None:
        spoof.put(b'{"kind":"pose"}')  # first, so that it would arrive before the genuine one
        fleet.robot.pose.put(b'{"kind":"pose"}')

    publish_until(both, lambda: len(got) >= 3)
    assert set(got) == {POSE}
    sub.undeclare()


ODOMETRY = b'{"stamp_ns": 1, "x": 0.0, "y": 0.0, "theta": 0.0}'


def test_the_robots_own_base_may_publish_odometry(fleet: Fleet, pki: Pki) -> None:
    """The base controller (CN z250-01-base) reaches the robot's odometry subscriber."""
    base = zenoh.open(client_config(fleet.port, pki.ca, pki.leaves["z250-01-base"]))
    try:
        publisher = base.declare_publisher(BASE_ODOM)
        publish_until(
            lambda: publisher.put(ODOMETRY), lambda: bool(fleet.robot.received_odometry())
        )
        assert set(fleet.robot.received_odometry()) == {ODOMETRY}
    finally:
        base.close()


@pytest.mark.parametrize("who", ["z250-02-base", "fleet-monitor", "fleet-manager"])
def test_a_foreign_sessions_odometry_is_refused(fleet: Fleet, pki: Pki, who: str) -> None:
    """Odometry moves the pose: another robot's base, a monitor or the fleet manager publishing
    on robots/z250-01/base/odom never reaches the robot, while its own base's samples do."""
    opened = [
        zenoh.open(client_config(fleet.port, pki.ca, pki.leaves["z250-01-base"])),
        zenoh.open(client_config(fleet.port, pki.ca, pki.leaves[who])),
    ]
    try:
        genuine = opened[0].declare_publisher(BASE_ODOM)
        foreign = opened[1].declare_publisher(BASE_ODOM)
        spoof = (
            b'{"stamp_ns": 2, "x": 50.0, "y": 0.0, "theta": 0.0, "from": "' + who.encode() + b'"}'
        )

        def both() -> None:
            foreign.put(spoof)  # first, so that it would arrive before the genuine one
            genuine.put(ODOMETRY)

        publish_until(both, lambda: len(fleet.robot.received_odometry()) >= 5)
        assert set(fleet.robot.received_odometry()) == {ODOMETRY}
    finally:
        _close_all(opened)


def test_a_base_cannot_publish_as_lidarloc(fleet: Fleet, pki: Pki) -> None:
    """The base's certificate grants its odometry key only: its pose under lidarloc/** is
    dropped by the router, the robot's own pose passes."""
    base = zenoh.open(client_config(fleet.port, pki.ca, pki.leaves["z250-01-base"]))
    got: list[bytes] = []
    sub = fleet.monitor.declare_subscriber(POSE, lambda s: got.append(s.payload.to_bytes()))
    try:
        spoof = base.declare_publisher(POSE)

        def both() -> None:
            spoof.put(b'{"kind":"pose","spoof":true}')
            fleet.robot.pose.put(b'{"kind":"pose"}')

        publish_until(both, lambda: len(got) >= 3)
        assert set(got) == {b'{"kind":"pose"}'}
    finally:
        sub.undeclare()
        base.close()


@pytest.mark.parametrize("who", ["stranger", "no certificate"])
def test_unknown_clients_get_no_session(fleet: Fleet, pki: Pki, who: str) -> None:
    """A certificate from another CA (even with the manager's CN), or none at all, is refused."""
    me = pki.stranger if who == "stranger" else None
    with pytest.raises(zenoh.ZError):
        zenoh.open(client_config(fleet.port, pki.ca, me)).close()
    assert fleet.robot.set_pose_calls == []


def test_robot_acl_is_a_second_fence(pki: Pki, port: int) -> None:
    """Behind a router without access control, the robot still answers only its own queries and
    publishes nothing outside robots/*/lidarloc/**."""
    router_cfg = router_config(DEPLOY / "zenoh" / "fleet-router.json5", port, pki)
    router_cfg.insert_json5("access_control/enabled", "false")
    opened: list[zenoh.Session] = []
    try:
        opened.append(zenoh.open(router_cfg))
        opened.append(zenoh.open(robot_config(port, pki)))
        robot = Robot(opened[-1])
        debug_calls: list[str] = []

        def on_debug(query: zenoh.Query) -> None:
            with query:
                debug_calls.append(str(query.key_expr))
                query.reply(f"robots/{ROBOT}/lidarloc/debug", b"{}")

        debug = robot.session.declare_queryable(f"robots/{ROBOT}/lidarloc/debug", on_debug)
        opened.append(zenoh.open(client_config(port, pki.ca, pki.leaves["fleet-monitor"])))
        monitor = opened[-1]
        got: list[str] = []
        subs = [
            monitor.declare_subscriber(k, lambda s: got.append(str(s.key_expr)))
            for k in ("robots/*/lidarloc/**", "elsewhere/**")
        ]
        stray = robot.session.declare_publisher("elsewhere/robot/data")

        def both() -> None:
            stray.put(b"{}")
            robot.pose.put(b"{}")

        publish_until(both, lambda: len(got) >= 3)
        assert set(got) == {POSE}
        assert replies(monitor, f"robots/{ROBOT}/lidarloc/debug") == []
        assert debug_calls == []
        assert replies(monitor, POSE) == [b'{"kind":"pose"}']
        # The robot fence is not the access check: without the router's ACL a monitor may set_pose.
        assert replies(monitor, SET_POSE, REQUEST) == [b'{"ok":true}']
        for sub in subs:
            sub.undeclare()
        debug.undeclare()
    finally:
        _close_all(opened)


def poses_reach_a_monitor(robot: Robot, port: int, pki: Pki) -> None:
    """Start the fleet router, and see a monitor receive the robot's poses; then stop both."""
    router = zenoh.open(router_config(DEPLOY / "zenoh" / "fleet-router.json5", port, pki))
    try:
        monitor = zenoh.open(client_config(port, pki.ca, pki.leaves["fleet-monitor"]))
        try:
            got: list[str] = []
            sub = monitor.declare_subscriber(POSE, lambda s: got.append(str(s.key_expr)))
            publish_until(lambda: robot.pose.put(b"{}"), lambda: len(got) >= 1, within_s=15.0)
            sub.undeclare()
        finally:
            monitor.close()
    finally:
        router.close()


def test_robot_starts_before_the_router_and_survives_its_restart(pki: Pki, port: int) -> None:
    """With fleet-client.json5 the robot's session opens while the router is down, connects when
    it comes up, and reconnects after the router restarts: poses reach a monitor both times."""
    session = zenoh.open(robot_config(port, pki))  # no router yet: this must not fail
    try:
        robot = Robot(session)
        poses_reach_a_monitor(robot, port, pki)
        poses_reach_a_monitor(robot, port, pki)  # a restarted router
    finally:
        session.close()
