"""Bad wheel odometry against the running daemon: payloads of every wrong kind, clock jumps, and a
base publishing at 1 Hz or at 1 kHz.

The daemon reads a fake RPLIDAR with `[odometry] source = "zenoh"`; a good base (the simulated
robot's wheel odometry, `daemon.sim_odometry`) publishes from this process, and the tests add a
second publisher of garbage on the same key or change the base's clock and rate. Whatever comes
in: no crash, the counters move, `status.odometry` says what happened, poses keep coming at scan
rate, and no NaN is ever published (the rig's `Watch` checks every payload).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import msgspec
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reliability_support import Figures, Rig, poll, running_rig, status_now

from daemon.sim_odometry import SimOdometry
from protocol import Pose, Status

ROBOT = "relodo"


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    extra = '[odometry]\nsource = "zenoh"\n'
    with running_rig(tmp_path_factory.mktemp("odometry"), ROBOT, extra=extra) as rig:
        yield rig


class Base:
    """The simulated base publishing on the rig's odometry key at `rate_hz`."""

    def __init__(self, rig: Rig, rate_hz: float = 50.0, *, offset_s: float = 0.0) -> None:
        self.publisher = rig.client.declare_publisher(
            rig.keys.base_odom,
            encoding=zenoh.Encoding.APPLICATION_JSON,
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,  # count every sample sent
        )
        self.sim = SimOdometry(rig.fake, self.publisher.put, rate_hz=rate_hz)
        self.sim.stamp_offset_s = offset_s
        self.sim.start()

    def close(self) -> None:
        self.sim.stop()
        self.publisher.undeclare()


def odometry_of(rig: Rig) -> Status:
    return status_now(rig.client, rig.keys.status)


def poses_keep_coming(rig: Rig, seconds: float) -> list[Pose]:
    """The poses of the next `seconds`; at least 80 % of the 10 Hz scan rate, all finite."""
    since = time.monotonic()
    time.sleep(seconds)
    poses = [r.message for r in rig.watch.poses(since)]
    assert len(poses) >= 0.8 * 10.0 * seconds, f"{len(poses)} poses in {seconds} s"
    for pose in poses:
        assert isinstance(pose, Pose)
        assert all(math.isfinite(v) for v in (pose.x, pose.y, pose.theta, *pose.covariance))
    return [p for p in poses if isinstance(p, Pose)]


# --- payloads of every wrong kind ----------------------------------------------------------------

NOW_NS = time.time_ns()
numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e300, -1e300, 1e8, math.nan, math.inf]),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
)
int64 = st.integers(min_value=-(2**63), max_value=2**63 - 1)  # what MessagePack can carry
wrong = st.one_of(st.none(), st.booleans(), st.text(max_size=4), st.lists(int64, max_size=3))
stamps = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**63 - 1),  # negative and absurd
    st.integers(min_value=NOW_NS - 10**10, max_value=NOW_NS + 10**10),  # within 10 s of now
    st.just(NOW_NS),  # the same stamp, again and again: duplicates
    st.floats(allow_nan=True),
    wrong,
)
objects = st.fixed_dictionaries(
    {},
    optional={
        "stamp_ns": stamps,
        "x": st.one_of(numbers, wrong),
        "y": st.one_of(numbers, wrong),
        "theta": st.one_of(numbers, wrong),
        "vx": st.one_of(numbers, wrong),
        "covariance": st.one_of(st.lists(numbers, max_size=10), wrong),
        "kind": st.text(max_size=6),
    },
)


def encoded(obj: dict[str, object], wire: str) -> bytes:
    if wire == "msgpack":
        return msgspec.msgpack.encode(obj)
    # msgspec writes NaN as null; write the tokens a careless base would send instead
    return msgspec.json.encode(obj).replace(b"null", b"NaN")


payloads = st.one_of(
    st.tuples(st.binary(max_size=80), st.sampled_from(["", "application/json", "text/plain"])),
    st.builds(
        lambda o, w: (encoded(o, w), f"application/{w}"),
        objects,
        st.sampled_from(["json", "msgpack"]),
    ),
    st.builds(lambda o: (encoded(o, "msgpack"), ""), objects),  # untyped MessagePack
)


class TestWrongPayloads:
    @settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(batch=st.lists(payloads, min_size=1, max_size=10))
    def test_any_payload_is_counted_never_fatal(
        self, rig: Rig, batch: list[tuple[bytes, str]]
    ) -> None:
        """Garbage, wrong types, missing fields, NaN and inf, huge numbers, negative and absurd
        stamps, duplicates: each is received and counted; the daemon never stops."""
        publisher = rig.client.declare_publisher(rig.keys.base_odom)
        for data, encoding in batch:
            publisher.put(data, encoding=zenoh.Encoding(encoding) if encoding else None)
        publisher.undeclare()
        assert rig.daemon.alive()

    def test_after_the_storm_with_a_good_base(self, rig: Rig, figures: Figures) -> None:
        """All the bad payloads were counted (mostly as malformed), then a good base fuses while
        garbage keeps arriving alongside it, and poses keep coming."""
        before = odometry_of(rig).odometry
        assert before.received >= 150
        assert before.dropped_by_reason.get("malformed", 0) >= 50
        assert before.accepted + before.dropped == before.received
        base = Base(rig)
        garbage = rig.client.declare_publisher(rig.keys.base_odom)
        try:
            poll(lambda: odometry_of(rig).odometry.state == "ok", timeout_s=5.0)
            fused0 = odometry_of(rig).odometry.fused
            for i in range(60):
                garbage.put(b'{"stamp_ns": 1, "x": "one"}' if i % 2 else b"\x00\xff")
                time.sleep(0.02)
            poses_keep_coming(rig, 1.0)
            after = odometry_of(rig).odometry
            assert after.state == "ok" and after.fused > fused0
            assert after.dropped_by_reason["malformed"] >= before.dropped_by_reason["malformed"]
            figures.add("odometry storm", "bad samples counted (dropped)", after.dropped, "")
        finally:
            garbage.undeclare()
            base.close()
        assert rig.daemon.alive()


class TestClocks:
    def test_base_clock_jumps_back_and_forward(self, rig: Rig, figures: Figures) -> None:
        """Back by 1.5 s: the track restarts and fusion goes on. Forward by 10 s: the samples are
        too far from this host's clock to align, dropped as clock_offset, status turns stale and
        poses keep coming. Back to the right time: ok again."""
        base = Base(rig)
        try:
            poll(lambda: odometry_of(rig).odometry.state == "ok", timeout_s=5.0)
            restarts0 = odometry_of(rig).odometry.restarts
            base.sim.stamp_offset_s = -1.5
            poll(lambda: odometry_of(rig).odometry.restarts > restarts0, timeout_s=3.0)
            base.sim.stamp_offset_s = 0.0  # and forward again by 1.5 s: a gap, not an error
            fused = odometry_of(rig).odometry.fused
            poll(lambda: odometry_of(rig).odometry.fused > fused + 3, timeout_s=5.0)

            base.sim.stamp_offset_s = 10.0
            jumped = time.monotonic()
            poll(lambda: odometry_of(rig).odometry.state == "stale", timeout_s=3.0)
            figures.add("odometry clock +10 s", "to stale", time.monotonic() - jumped)
            poses_keep_coming(rig, 1.0)
            odometry = odometry_of(rig).odometry
            assert odometry.dropped_by_reason.get("clock_offset", 0) > 10

            base.sim.stamp_offset_s = 0.0
            poll(lambda: odometry_of(rig).odometry.state == "ok", timeout_s=3.0)
        finally:
            base.close()


class TestRates:
    def test_a_1_hz_base_is_never_interpolated_across(self, rig: Rig) -> None:
        """Samples a second apart are farther apart than max_gap_s: the odometry cannot cover
        the scans, so nothing is fused from it; it is reported (stale between samples) and the
        lidar carries the poses."""
        base = Base(rig, rate_hz=1.0)
        try:
            before = odometry_of(rig).odometry
            poses = poses_keep_coming(rig, 2.5)
            after = odometry_of(rig).odometry
            assert after.received > before.received
            assert after.state in ("ok", "stale")
            assert all(p.source != "fused" for p in poses[-10:])
        finally:
            base.close()

    def test_a_1_khz_base_is_taken_in_stride(self, rig: Rig, figures: Figures) -> None:
        """A thousand samples a second: received and fused, poses still at scan rate."""
        base = Base(rig, rate_hz=1000.0)
        try:
            poll(lambda: odometry_of(rig).odometry.state == "ok", timeout_s=5.0)
            before = odometry_of(rig).odometry
            t0 = time.monotonic()
            poses_keep_coming(rig, 2.0)
            after = odometry_of(rig).odometry
            rate = (after.received - before.received) / (time.monotonic() - t0)
            figures.add("odometry 1 kHz base", "samples received per second", rate, "Hz")
            assert rate > 300.0  # a loaded 2-core box; the base sends 1000/s
            assert after.fused > before.fused + 10
            assert after.state == "ok"
        finally:
            base.close()
