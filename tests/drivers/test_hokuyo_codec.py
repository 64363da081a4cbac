"""Hokuyo SCIP 2.0 codec: checksums, character encodings, every reply kind, resync."""

from __future__ import annotations

import numpy as np
import pytest

from drivers import hokuyo as h


class TestScipPrimitives:
    @pytest.mark.parametrize(("line", "char"), [(b"00", "P"), (b"99", "b"), (b"0E", "e")])
    def test_status_checksums(self, line: bytes, char: str) -> None:
        """VERIFIED: 00 → P and 99 → b ((sum & 0x3F) + 0x30)."""
        assert chr(h.checksum(line)) == char

    @pytest.mark.parametrize(
        ("width", "value", "chars"),
        [
            (3, 1000, b"0?X"),  # 1000 mm, as in the verified GD reply
            (2, 4095, b"oo"),  # the largest 12-bit value
            (4, 1000, b"00?X"),  # the verified reply's timestamp
            (3, 0, b"000"),
        ],
    )
    def test_character_encoding(self, width: int, value: int, chars: bytes) -> None:
        """Values are 6-bit characters offset by 0x30, most significant first."""
        assert h.encode_values([value], width) == chars
        assert h.decode_values(chars, width).tolist() == [value]

    def test_values_straddle_lines(self) -> None:
        """64 characters per line: 3-char values cross line ends and still decode."""
        values = np.arange(100) * 97
        block = h.encode_data_block(h.encode_values(values, 3))
        lines = block.split(b"\n")[:-1]
        assert [len(x) for x in lines] == [65, 65, 65, 65, 45]
        joined = b"".join(x[:-1] for x in lines)
        assert h.decode_values(joined, 3).tolist() == values.tolist()


class TestScipReplies:
    def test_verified_gd_reply(self) -> None:
        """GD0044072501 with every range 1000 mm: the verified synthetic reply."""
        wire = h.encode_scan_reply("GD0044072501", "00", 1000, np.full(682, 1000))
        assert wire.startswith(b"GD0044072501\n00P\n00?Xg\n0?X0?X0?X")
        assert wire.endswith(b"0?XS\n\n")
        (scan,) = h.ScipDecoder().feed(wire)
        assert isinstance(scan, h.ScipScan)
        assert (scan.start_step, scan.end_step, scan.cluster, scan.timestamp_ms) == (
            44,
            725,
            1,
            1000,
        )
        assert scan.ranges_mm.tolist() == [1000] * 682

    def test_md_stream_echo_counts_down(self) -> None:
        """MD scans echo the command with the remaining count, status 99."""
        dec = h.ScipDecoder()
        ack = h.encode_reply(h.scan_params("MD", 0, 1080, 1, 0, 2), "00")
        scans = [
            h.encode_scan_reply(
                h.scan_params("MD", 0, 1080, 1, 0, left), "99", 5 + left, np.arange(1081)
            )
            for left in (1, 0)
        ]
        out = dec.feed(ack + b"".join(scans))
        assert isinstance(out[0], h.ScipReply) and out[0].status == "00"
        assert [(s.remaining, s.status, s.ranges_mm[-1]) for s in out[1:]] == [
            (1, "99", 1080),
            (0, "99", 1080),
        ]

    def test_gs_two_char_and_cluster(self) -> None:
        """GS uses 2-char values; a cluster of 3 over 10 steps gives 4 values."""
        wire = h.encode_scan_reply("GS0000000903", "00", 0, [100, 200, 300, 4095])
        (scan,) = h.ScipDecoder().feed(wire)
        assert scan.ranges_mm.tolist() == [100, 200, 300, 4095] and scan.cluster == 3

    @pytest.mark.parametrize("command", ["VV", "PP", "II"])
    def test_info_replies(self, command: str) -> None:
        """Info lines are LABEL:value;sum with the sum over LABEL:value only."""
        info = {"MODL": "UTM-30LX", "DMIN": "23", "FIRM": "1.18.03(04/Mar./2010)"}
        wire = h.encode_reply(command, "00", info)
        assert b"DMIN:23;" + bytes([h.checksum(b"DMIN:23")]) + b"\n" in wire
        assert h.ScipDecoder().feed(wire) == [h.ScipReply(command, "00", info)]

    @pytest.mark.parametrize(
        ("command", "status"),
        [("BM", "00"), ("BM", "02"), ("QT", "00"), ("RS", "00"), ("SCIP2.0", "00")],
    )
    def test_status_only_replies(self, command: str, status: str) -> None:
        """BM, QT, RS and SCIP2.0 answer with echo + status + empty line."""
        (reply,) = h.ScipDecoder().feed(h.encode_reply(command, status))
        assert (reply.command, reply.status) == (command, status)

    def test_bad_line_checksum_drops_reply(self) -> None:
        """One bad data character drops that scan only."""
        good = h.encode_scan_reply("GD0000009901", "00", 7, np.arange(100))
        bad = bytearray(good)
        bad[30] = ord("0") if bad[30] != ord("0") else ord("1")
        dec = h.ScipDecoder()
        out = dec.feed(bytes(bad) + good)
        assert len(out) == 1 and dec.stats.bad_checksum == 1

    def test_garbage_glued_before_reply(self) -> None:
        """Garbage on the echo's own line is skipped; the reply decodes."""
        dec = h.ScipDecoder()
        (reply,) = dec.feed(b"\x07zz\nGarbMD0000108001000\n00P\n\n")
        assert reply.echo == "MD0000108001000" and dec.stats.resyncs == 1

    def test_host_commands(self) -> None:
        """Host-side scan commands carry 4-digit steps, 2-digit cluster, interval and count."""
        assert h.encode_scan_command("MD", 0, 1080, 1, 0, 0) == b"MD0000108001000\n"
        assert h.encode_scan_command("GD", 44, 725, 1) == b"GD0044072501\n"
        dec = h.CommandDecoder()
        assert [c.text for c in dec.feed(b"VV\r\nPP\rMD00")] == ["VV", "PP"]
        assert [c.name for c in dec.feed(b"00108001000\n")] == ["MD"]
