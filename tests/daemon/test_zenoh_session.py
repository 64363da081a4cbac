"""The Zenoh session: loopback defaults, the operator's JSON5 merged over, never the defaults."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import zenoh
from _support import poll

from daemon.config import ConfigError, ZenohConfig
from daemon.zenoh_session import (
    SessionError,
    open_session,
    read_json5,
    session_config,
    session_dict,
)


class TestDefaults:
    def test_loopback_only_and_no_scouting(self) -> None:
        """The default session listens on 127.0.0.1 only with multicast and gossip off."""
        merged = session_dict(ZenohConfig())
        assert merged["listen"]["endpoints"] == ["tcp/127.0.0.1:7447"]
        assert merged["scouting"] == {"multicast": {"enabled": False}, "gossip": {"enabled": False}}
        config = session_config(ZenohConfig())
        assert json.loads(config.get_json("scouting/multicast/enabled")) is False
        assert json.loads(config.get_json("scouting/gossip/enabled")) is False
        assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]


class TestOperatorFile:
    def test_operator_json5_wins_and_keeps_safe_defaults(self, tmp_path: Path) -> None:
        """Keys the operator sets win; keys left out keep the loopback defaults."""
        path = tmp_path / "fleet.json5"
        path.write_text(
            """// a fleet client
            {
              mode: 'client',
              connect: { endpoints: ["tcp/127.0.0.1:17447",], },  /* trailing commas */
              transport: { link: { tx: { lease: 5000 } } },
            }"""
        )
        merged = session_dict(ZenohConfig(config_file=str(path)))
        assert merged["mode"] == "client"
        assert merged["connect"]["endpoints"] == ["tcp/127.0.0.1:17447"]
        assert merged["scouting"]["multicast"]["enabled"] is False
        assert merged["transport"]["shared_memory"]["enabled"] is False
        assert merged["transport"]["link"]["tx"]["lease"] == 5000
        config = session_config(ZenohConfig(config_file=str(path)))
        assert json.loads(config.get_json("mode")) == "client"

    @pytest.mark.parametrize("text", ["{ mode: 'peer'", "[1, 2]", "{ mode: 'banana' }"])
    def test_bad_operator_files_are_config_errors(self, tmp_path: Path, text: str) -> None:
        """Unparsable JSON5, a non-object, or a value Zenoh refuses give a ConfigError."""
        path = tmp_path / "z.json5"
        path.write_text(text)
        with pytest.raises(ConfigError):
            session_config(ZenohConfig(config_file=str(path)))

    def test_missing_operator_file(self, tmp_path: Path) -> None:
        """A config_file that does not exist is a ConfigError naming it."""
        with pytest.raises(ConfigError, match=r"absent\.json5"):
            session_config(ZenohConfig(config_file=str(tmp_path / "absent.json5")))


class TestNamedFiles:
    @pytest.mark.parametrize(
        "text",
        [
            "{ transport: { link: { tls: { root_ca_certificate: 'MISSING' } } } }",
            "{ transport: { link: { tls: { connect_private_key: 'MISSING' } } } }",
            "{ transport: { auth: { usrpwd: { dictionary_file: 'MISSING' } } } }",
            "{ connect: { endpoints: ['tls/127.0.0.1:1#root_ca_certificate_file=MISSING'] } }",
        ],
    )
    def test_a_missing_named_file_is_a_config_error(self, tmp_path: Path, text: str) -> None:
        """A file the JSON5 names (a TLS certificate or key, a password dictionary, an
        endpoint's certificate) that does not exist is a one-line ConfigError naming it."""
        missing = tmp_path / "nowhere" / "robot.pem"
        path = tmp_path / "z.json5"
        path.write_text(text.replace("MISSING", str(missing)))
        with pytest.raises(ConfigError, match=r"nowhere/robot\.pem does not exist") as info:
            session_config(ZenohConfig(config_file=str(path)))
        assert "\n" not in str(info.value)

    def test_present_files_pass(self, tmp_path: Path) -> None:
        """The same keys naming files that exist are accepted (Zenoh reads them later)."""
        pem = tmp_path / "ca.pem"
        pem.write_text("not read here\n")
        path = tmp_path / "z.json5"
        path.write_text(
            f"{{ transport: {{ link: {{ tls: {{ root_ca_certificate: '{pem}' }} }} }} }}"
        )
        session_config(ZenohConfig(config_file=str(path)))


class TestJson5:
    def test_json5_features(self) -> None:
        """Comments, unquoted keys, single quotes, trailing commas and '+' become strict JSON."""
        text = "{a: 1, /* c */ 'b': 'it\\'s', c: [+1, 2,], // x\n d: {e: true,},}"
        expected = {"a": 1, "b": "it's", "c": [1, 2], "d": {"e": True}}
        assert read_json5(text) == expected

    def test_slashes_inside_strings_are_not_comments(self) -> None:
        """Endpoints contain '//' and '/*'; inside strings they stay text."""
        text = '{ e: ["tcp/127.0.0.1:7447", "a/*b", "x//y"] }'
        assert read_json5(text) == {"e": ["tcp/127.0.0.1:7447", "a/*b", "x//y"]}


class TestOpen:
    def test_busy_port_is_a_session_error(self, port: int) -> None:
        """A listen port already taken gives a SessionError (a restart may help), not a crash."""
        zc = ZenohConfig(listen=[f"tcp/127.0.0.1:{port}"])
        first = open_session(zc)
        try:
            with pytest.raises(SessionError, match="cannot open") as info:
                open_session(zc)
            # Zenoh's message ends in Rust source paths (".../tcp.rs:61."): not for operators.
            assert "Address already in use" in str(info.value)
            assert ".rs:" not in str(info.value) and "/.cargo/" not in str(info.value)
        finally:
            first.close()

    def test_two_sessions_talk_on_loopback(self, port: int) -> None:
        """A peer from our defaults and a client connecting to it exchange a sample."""
        peer = open_session(ZenohConfig(listen=[f"tcp/127.0.0.1:{port}"]))
        client = open_session(
            ZenohConfig(mode="client", listen=[], connect=[f"tcp/127.0.0.1:{port}"])
        )
        try:
            sub = client.declare_subscriber("t/k", zenoh.handlers.FifoChannel(8))

            def put_and_receive() -> zenoh.Sample | None:
                peer.put("t/k", b"hello")  # repeated: the first puts may precede the route
                return sub.try_recv()

            sample = poll(put_and_receive, timeout_s=5.0)
            assert sample.payload.to_bytes() == b"hello"
        finally:
            client.close()
            peer.close()
