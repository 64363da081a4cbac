"""Bad input, property-tested: configuration files and set_pose payloads.

Configurations: random text, random TOML documents mixing known and unknown sections and keys
with values of every type; `parse_config` returns a Config or raises `ConfigError` with one line,
never anything else; a sample of bad files through the CLI exits 78 with one stderr line.

set_pose: random bytes, JSON objects with wrong types, NaN, inf, huge and tiny numbers, extra and
missing fields, oversized and non-UTF-8 payloads, on both wires. In-process, the decoder accepts
only finite in-bounds requests; against the running daemon, every bad one gets exactly one error
reply and the pose stream shows no jump (state unchanged).
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import msgspec
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from reliability_support import ROOT, Rig, poll, query, status_now

from daemon.config import Config, ConfigError, parse_config
from protocol import Codec, CodecError, ErrorReply, Pose
from protocol.messages import MAX_POSITION_M, MAX_THETA_RAD

# --- configuration -------------------------------------------------------------------------------

SECTIONS = {
    "robot": ["id"],
    "lidar": ["model", "port", "baud", "mount"],
    "sim": [
        "model",
        "rate_hz",
        "beams",
        "seed",
        "people",
        "link",
        "scenario",
        "odometry",
        "odometry_rate_hz",
    ],
    "estimator": ["mode", "max_speed_mps", "max_yaw_rate_rps"],
    "odometry": [
        "source",
        "key",
        "stale_s",
        "max_clock_offset_s",
        "sigma_m_per_m",
        "sigma_rad_per_rad",
        "sigma_rad_per_m",
        "sigma_m_per_rad",
        "floor_m",
        "floor_rad",
    ],
    "zenoh": ["mode", "listen", "connect", "config_file", "encoding"],
    "log": ["level", "format"],
    "daemon": [
        "status_period_s",
        "backoff_min_s",
        "backoff_max_s",
        "stall_s",
        "gap_s",
        "reopen_after_s",
    ],
}

scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.sampled_from(
        [
            "sim",
            "rplidar",
            "peer",
            "client",
            "json",
            "robust",
            "paper",
            "info",
            "zenoh",
            "none",
            "auto",
        ]
    ),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=3),
        st.dictionaries(st.sampled_from(["x", "y", "yaw", "z"]), inner, max_size=3),
    ),
    max_leaves=6,
)


def toml_value(value: Any) -> str:
    """A TOML literal for a Python value (floats including nan and inf, inline tables)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return msgspec.json.encode(value).decode()
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + " }"


@st.composite
def toml_documents(draw: st.DrawFn) -> str:
    """TOML with known and unknown sections and keys, values of any type."""
    lines = []
    names = draw(st.lists(st.sampled_from([*SECTIONS, "extra", "Robot"]), max_size=4, unique=True))
    for section in names:
        lines.append(f"[{section}]")
        known = SECTIONS.get(section, [])
        keys = draw(st.lists(st.sampled_from([*known, "typo", "id_"]), max_size=4, unique=True))
        for key in keys:
            lines.append(f"{key} = {toml_value(draw(values))}")
    return "\n".join(lines) + "\n"


def assert_config_or_one_line_error(text: str | bytes) -> None:
    try:
        config = parse_config(text, "test.toml")
    except ConfigError as exc:
        message = str(exc)
        assert message.startswith("test.toml: ") and "\n" not in message and len(message) < 600
        return
    assert isinstance(config, Config)
    mount = config.lidar.mount
    assert all(math.isfinite(v) for v in (mount.x, mount.y, mount.yaw))
    assert config.daemon.backoff_min_s <= config.daemon.backoff_max_s


class TestConfigFiles:
    @settings(max_examples=300, deadline=None)
    @given(st.text(max_size=300))
    def test_random_text(self, text: str) -> None:
        """Any text is a Config or a one-line ConfigError."""
        assert_config_or_one_line_error(text)

    @settings(max_examples=100, deadline=None)
    @given(st.binary(max_size=200))
    def test_random_bytes_including_non_utf8(self, data: bytes) -> None:
        """Any bytes, valid UTF-8 or not, are a Config or a one-line ConfigError."""
        assert_config_or_one_line_error(data)

    @settings(max_examples=400, deadline=None)
    @given(toml_documents())
    def test_wrong_types_and_unknown_keys(self, text: str) -> None:
        """Well-formed TOML, wrong types or unknown keys: a one-line ConfigError, never a crash."""
        assert_config_or_one_line_error(text)

    @settings(max_examples=50, deadline=None)
    @given(
        st.sampled_from(sorted(SECTIONS)),
        st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12),
    )
    def test_every_unknown_key_is_rejected(self, section: str, key: str) -> None:
        """A key a section does not have is refused, naming it."""
        assume(key not in SECTIONS[section])
        with pytest.raises(ConfigError, match=key):
            parse_config(f"[{section}]\n{key} = 1\n", "test.toml")


BAD_FILES = {
    "unknown-key": b'[lidar]\nmodell = "rplidar"\n',
    "wrong-type": b'[lidar]\nbaud = "fast"\n',
    "syntax": b"[lidar\nmodel = \n",
    "robot-id": b'[robot]\nid = "a/b"\n',
    "nan-mount": b"[lidar]\nmount = { x = nan }\n",
    "non-utf8": b'[robot]\nid = "\xff\xfe"\n',
    "backoff": b"[daemon]\nbackoff_min_s = 3.0\nbackoff_max_s = 1.0\n",
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_cli_exits_78_with_one_line(tmp_path: Path, name: str) -> None:
    """`lidarloc run --config BAD` exits 78 and prints exactly one line, no traceback."""
    path = tmp_path / f"{name}.toml"
    path.write_bytes(BAD_FILES[name])
    out = subprocess.run(
        [sys.executable, "-m", "daemon", "run", "--config", str(path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 78, out.stderr
    assert out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lidarloc: "), out.stderr
    assert "Traceback" not in out.stderr


# --- set_pose payloads ---------------------------------------------------------------------------

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from([1e308, -1e308, 5e-324, MAX_POSITION_M * 1.01, MAX_THETA_RAD * 1.01]),
)
field_values = st.one_of(
    numbers, st.text(max_size=5), st.none(), st.booleans(), st.lists(numbers, max_size=2)
)


@st.composite
def set_pose_objects(draw: st.DrawFn) -> dict[str, Any]:
    """Objects shaped like a request, usually with something wrong."""
    obj: dict[str, Any] = {}
    for key in ("x", "y", "theta"):
        if draw(st.integers(0, 9)) > 0:  # sometimes missing
            obj[key] = draw(field_values)
    if draw(st.booleans()):
        obj[draw(st.sampled_from(["kind", "schema", "z", "X", "extra"]))] = draw(field_values)
    return obj


def encode_object(obj: dict[str, Any], wire: str) -> bytes:
    if wire == "json":
        # msgspec writes nan/inf as null; write them as the tokens a careless client would send
        text = msgspec.json.encode(
            {
                k: (str(v) if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in obj.items()
            }
        ).decode()
        for token in ("nan", "inf", "-inf"):
            text = text.replace(
                f'"{token}"', {"nan": "NaN", "inf": "Infinity", "-inf": "-Infinity"}[token]
            )
        return text.encode()
    return msgspec.msgpack.encode(msgpack_safe(obj))


def msgpack_safe(value: Any) -> Any:
    """MessagePack integers stop at 64 bits: a bigger one goes as a float, as clients send it."""
    if isinstance(value, dict):
        return {k: msgpack_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [msgpack_safe(v) for v in value]
    if isinstance(value, int) and not isinstance(value, bool) and not -(2**63) <= value < 2**64:
        return float(value)
    return value


def oversized(n_bytes: int) -> bytes:
    """A well-formed request padded to `n_bytes`."""
    return b'{"x": 1, "y": 2, "theta": 0, "pad": "' + b"a" * n_bytes + b'"}'


payloads = st.one_of(
    st.tuples(st.binary(max_size=64), st.sampled_from(["json", "msgpack"])),
    st.tuples(st.text(max_size=64).map(str.encode), st.just("json")),
    st.builds(
        lambda o, w: (encode_object(o, w), w),
        set_pose_objects(),
        st.sampled_from(["json", "msgpack"]),
    ),
    st.tuples(st.integers(5_000, 1 << 20).map(oversized), st.just("json")),
    st.tuples(
        st.integers(1, 5000).map(lambda n: b"\xff" * n), st.sampled_from(["json", "msgpack"])
    ),
)
MIME = {"json": "application/json", "msgpack": "application/msgpack"}


class TestSetPoseDecoding:
    @settings(max_examples=1000, deadline=None)
    @given(payloads)
    def test_only_finite_bounded_requests_decode(self, payload: tuple[bytes, str]) -> None:
        """A payload decodes only to finite, bounded x, y, theta; otherwise CodecError."""
        data, wire = payload
        try:
            request = Codec().decode_set_pose(data, MIME[wire])
        except CodecError as exc:
            assert str(exc)
            return
        for value in (request.x, request.y, request.theta):
            assert isinstance(value, float | int) and math.isfinite(value)
        assert abs(request.x) <= MAX_POSITION_M and abs(request.y) <= MAX_POSITION_M
        assert abs(request.theta) <= MAX_THETA_RAD


def is_valid(data: bytes, wire: str) -> bool:
    try:
        Codec().decode_set_pose(data, MIME[wire])
    except CodecError:
        return False
    return True


class TestSetPoseAgainstTheDaemon:
    @settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(payload=payloads)
    def test_bad_payload_gets_an_error_reply(self, rig: Rig, payload: tuple[bytes, str]) -> None:
        """Each bad payload: exactly one error reply (ErrorReply), on either wire."""
        data, wire = payload
        assume(not is_valid(data, wire))
        replies = []
        for reply in rig.client.get(
            rig.keys.set_pose, payload=data, encoding=MIME[wire], timeout=5.0
        ):
            sample = reply.ok if reply.ok is not None else reply.err
            assert sample is not None
            replies.append(
                (
                    reply.ok is not None,
                    Codec().decode(sample.payload.to_bytes(), str(sample.encoding)),
                )
            )
        assert len(replies) == 1
        ok, message = replies[0]
        assert not ok and isinstance(message, ErrorReply) and message.error

    def test_state_unchanged_after_the_bad_payloads(self, rig: Rig) -> None:
        """After all of them the daemon is ok and no pose jumped (a set_pose flags one)."""
        poll(lambda: rig.watch.poses(time.monotonic() - 0.5), timeout_s=5.0)
        poses = [p.message for p in rig.watch.poses()]
        assert poses and not any(isinstance(p, Pose) and p.discontinuity for p in poses)
        assert status_now(rig.client, rig.keys.status).state == "ok"
        ((ok, pose),) = query(rig.client, rig.keys.pose)
        assert ok and isinstance(pose, Pose) and math.dist((pose.x, pose.y), (0.0, 0.0)) < 50.0
        assert not rig.watch.bad
