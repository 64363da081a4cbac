"""The daemon's wheel-odometry input in-process: counting, staleness, clock checks and the
snapshot the worker fuses; the clocks are injected, so no test waits."""

from __future__ import annotations

import math

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from daemon.config import ConfigError, OdometryConfig, parse_config
from daemon.odometry import CLOCK_OFFSET, MALFORMED, OdometryInput
from estimator.types import Pose2

NOW_NS = 1_800_000_000_000_000_000


class Clocks:
    """A settable epoch clock and monotonic clock."""

    def __init__(self) -> None:
        self.epoch_ns = NOW_NS
        self.mono_s = 100.0

    def advance(self, seconds: float) -> None:
        self.epoch_ns += round(seconds * 1e9)
        self.mono_s += seconds


def make_input(clocks: Clocks, **config: float) -> OdometryInput:
    return OdometryInput(
        "robots/r1/base/odom",
        OdometryConfig(**config),  # type: ignore[arg-type]
        Pose2(0.1, 0.0, 0.0),
        max_speed_mps=6.0,
        max_yaw_rate_rps=8.0,
        clock_ns=lambda: clocks.epoch_ns,
        monotonic_s=lambda: clocks.mono_s,
    )


def sample(stamp_ns: int, x: float = 0.0, theta: float = 0.0) -> bytes:
    return msgspec.json.encode({"stamp_ns": stamp_ns, "x": x, "y": 0.0, "theta": theta})


def drive(odo: OdometryInput, clocks: Clocks, n: int, rate_hz: float = 50.0) -> None:
    """n samples of a robot at 1 m/s, one per period, the clocks advancing with them."""
    for _ in range(n):
        clocks.advance(1.0 / rate_hz)
        x = (clocks.epoch_ns - NOW_NS) * 1e-9
        assert odo.feed(sample(clocks.epoch_ns, x), "application/json") is None


class TestState:
    def test_none_until_a_sample_then_ok_then_stale(self) -> None:
        """none before any sample; ok while they arrive; stale after stale_s without one."""
        clocks = Clocks()
        odo = make_input(clocks, stale_s=0.5)
        assert odo.state == "none" and odo.snapshot() is None
        assert odo.status().age_s == -1.0
        drive(odo, clocks, 10)
        assert odo.state == "ok"
        track = odo.snapshot()
        assert track is not None and len(track) == 10
        clocks.advance(0.6)
        assert odo.state == "stale" and odo.snapshot() is None
        drive(odo, clocks, 1)
        assert odo.state == "ok"

    def test_garbage_does_not_keep_it_ok(self) -> None:
        """Only accepted samples count as the odometry being alive."""
        clocks = Clocks()
        odo = make_input(clocks, stale_s=0.5)
        drive(odo, clocks, 5)
        for _ in range(20):
            clocks.advance(0.05)
            assert odo.feed(b"garbage") == MALFORMED
        assert odo.state == "stale"
        status = odo.status()
        assert status.received == 25 and status.accepted == 5
        assert status.dropped == 20 and status.dropped_by_reason == {MALFORMED: 20}


class TestDrops:
    def test_every_reason_is_counted(self) -> None:
        """malformed, clock_offset, duplicate, out_of_order and absurd, each under its name."""
        clocks = Clocks()
        odo = make_input(clocks)
        drive(odo, clocks, 5)
        t = clocks.epoch_ns
        assert odo.feed(b"{}") == MALFORMED
        assert odo.feed(sample(t - round(5e9))) == CLOCK_OFFSET  # 5 s behind this host
        assert odo.feed(sample(t + round(5e9))) == CLOCK_OFFSET  # 5 s ahead
        assert odo.feed(sample(t, 0.1)) == "duplicate"
        assert odo.feed(sample(t - round(0.05e9), 0.05)) == "out_of_order"
        assert odo.feed(sample(t + round(0.02e9), 50.0)) == "absurd"  # 50 m in 20 ms
        status = odo.status()
        assert status.dropped_by_reason == {
            "absurd": 1,
            "clock_offset": 2,
            "duplicate": 1,
            "malformed": 1,
            "out_of_order": 1,
        }
        assert status.dropped == 6 and status.accepted == 5 and status.received == 11

    def test_a_clock_jump_back_restarts_the_track(self) -> None:
        """A base clock stepping back by more than a second (but still near ours) restarts the
        track; the samples after it are fused as before."""
        clocks = Clocks()
        odo = make_input(clocks)
        drive(odo, clocks, 10)
        jumped = clocks.epoch_ns - round(1.5e9)
        assert odo.feed(sample(jumped, 0.2)) is None
        assert odo.status().restarts == 1
        track = odo.snapshot()
        assert track is not None and len(track) == 1

    def test_a_stream_of_garbage_is_logged_once_per_episode(
        self, monkeypatch: pytest.MonkeyPatch
    ) -> None:
        """A thousand bad samples in a row write one warning; after 10 s of quiet, one more."""
        import daemon.odometry

        warnings: list[tuple[str, dict[str, object]]] = []

        class Recorder:
            def warning(self, event: str, **fields: object) -> None:
                warnings.append((event, fields))

        monkeypatch.setattr(daemon.odometry, "log", Recorder())
        clocks = Clocks()
        odo = make_input(clocks)
        for _ in range(1000):
            clocks.advance(0.001)
            odo.feed(b"garbage")
        assert [(e, f["reason"]) for e, f in warnings] == [("odometry_dropped", MALFORMED)]
        clocks.advance(11.0)
        odo.feed(b"garbage")
        assert len(warnings) == 2 and warnings[1][1]["total"] == 1001

    def test_the_worker_counts(self) -> None:
        clocks = Clocks()
        odo = make_input(clocks)
        odo.count(fused=True, lidar_rejected=False)
        odo.count(fused=True, lidar_rejected=True)
        assert (odo.status().fused, odo.status().lidar_rejected) == (2, 1)


payloads = st.one_of(
    st.binary(max_size=64),
    st.builds(
        lambda d: msgspec.json.encode(d),
        st.dictionaries(
            st.sampled_from(["stamp_ns", "x", "y", "theta", "vx", "wz", "covariance", "kind"]),
            st.one_of(
                st.none(),
                st.booleans(),
                st.integers(min_value=-(2**63), max_value=2**64),
                st.floats(allow_nan=False, allow_infinity=False),
                st.text(max_size=5),
                st.lists(st.floats(allow_nan=False, allow_infinity=False), max_size=10),
            ),
            max_size=8,
        ),
    ),
    st.builds(
        lambda d: msgspec.msgpack.encode(d),
        st.fixed_dictionaries(
            {
                "stamp_ns": st.integers(min_value=NOW_NS - 10**10, max_value=NOW_NS + 10**10),
                "x": st.floats(),
                "y": st.floats(),
                "theta": st.floats(),
            }
        ),
    ),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(payloads, max_size=20))
def test_any_payload_is_kept_or_counted_and_the_track_stays_finite(batch: list[bytes]) -> None:
    """Whatever arrives, feed never raises; every payload is counted once, as kept or dropped;
    everything the track holds is finite."""
    clocks = Clocks()
    odo = make_input(clocks)
    for data in batch:
        odo.feed(data, "")
        odo.feed(data, "application/msgpack")
        odo.feed(data, "application/json")
    status = odo.status()
    assert status.received == 3 * len(batch)
    assert status.accepted + status.dropped == status.received
    track = odo.snapshot()
    if track is not None:
        poses = track.samples()[1]
        assert all(math.isfinite(v) for v in poses.reshape(-1).tolist())


class TestConfig:
    @pytest.mark.parametrize(
        "text",
        [
            '[odometry]\nsource = "ros"',
            '[odometry]\nkey = "robots/*/base/odom"',
            '[odometry]\nkey = "robots//odom"',
            "[odometry]\nstale_s = 0",
            "[odometry]\nstale_s = nan",
            "[odometry]\nsigma_m_per_m = -0.1",
            "[odometry]\nfloor_rad = 0",
            "[odometry]\nmax_clock_offset_s = inf",
            "[odometry]\nunknown = 1",
            "[estimator]\nmax_speed_mps = 0",
            "[estimator]\nmax_yaw_rate_rps = -1",
            "[sim]\nodometry_rate_hz = 0",
            '[sim]\nscenario = "no such/thing"',
        ],
    )
    def test_bad_values_are_one_line_errors(self, text: str) -> None:
        with pytest.raises(ConfigError) as info:
            parse_config(text)
        assert "\n" not in str(info.value)

    def test_key_may_name_the_robot(self) -> None:
        from daemon.config import odometry_key

        config = parse_config('[robot]\nid = "r7"\n[odometry]\nkey = "fleet/{robot}/odom"')
        assert odometry_key(config) == "fleet/r7/odom"

    def test_auto_means_zenoh_only_for_the_embedded_sim(self) -> None:
        from daemon.config import odometry_source

        assert odometry_source(parse_config("")) == "zenoh"
        assert odometry_source(parse_config("[sim]\nodometry = false")) == "none"
        assert odometry_source(parse_config('[lidar]\nmodel = "rplidar"')) == "none"
        rplidar_zenoh = '[lidar]\nmodel = "rplidar"\n[odometry]\nsource = "zenoh"'
        assert odometry_source(parse_config(rplidar_zenoh)) == "zenoh"
        assert odometry_source(parse_config('[odometry]\nsource = "none"')) == "none"
