"""The fleet profile's access control lets the opt-in `scan` key through like the others: a
robot's scans reach a monitor through the router (the ACL's robots/*/lidarloc/** rules cover
them, so no rule names them), and a robot still cannot publish scans as another robot."""

from __future__ import annotations

from deploy_fleet import ROBOT
from test_deploy_fleet_acl import Fleet, fleet, publish_until

from protocol import Codec, robot_keys
from protocol.messages import Scan, pack_f32

__all__ = ["fleet"]  # the fixture, shared with the ACL tests

SCAN = Scan(
    robot=ROBOT,
    seq=1,
    stamp_ns=1,
    angles_rad=pack_f32([0.0, -0.5]),
    ranges_m=pack_f32([1.5, 0.0]),
    range_max_m=12.0,
)


def test_a_robots_scans_reach_a_monitor_and_spoofs_do_not(fleet: Fleet) -> None:
    codec = Codec()
    got: list[tuple[str, bytes]] = []
    sub = fleet.monitor.declare_subscriber(
        "robots/*/lidarloc/**", lambda s: got.append((str(s.key_expr), s.payload.to_bytes()))
    )
    own = fleet.robot.session.declare_publisher(robot_keys(ROBOT).scan)
    spoof = fleet.robot.session.declare_publisher(robot_keys("z250-02").scan)
    payload = codec.encode(SCAN)

    def both() -> None:
        spoof.put(payload)  # first, so that it would arrive before the genuine one
        own.put(payload)

    publish_until(both, lambda: len(got) >= 3)
    assert {key for key, _ in got} == {robot_keys(ROBOT).scan}
    assert codec.decode(got[0][1]) == SCAN
    sub.undeclare()  # type: ignore[no-untyped-call]
    for publisher in (own, spoof):
        publisher.undeclare()  # type: ignore[no-untyped-call]
