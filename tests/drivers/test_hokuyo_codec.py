"""Hokuyo SCIP 2.0 codec: checksums, character encodings, every reply kind, resync."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import hokuyo as h

# a UTM-30LX MD scan: 1081 3-char values, 3243 characters on 51 data lines (50 full + 43 chars)
MD_ECHO = "MD0000108001001"
BEAMS = 1081


def md_reply(ranges: np.ndarray, stamp_ms: int = 1234) -> bytes:
    return h.encode_scan_reply(MD_ECHO, "99", stamp_ms, ranges)


def data_line_span(wire: bytes, line: int) -> tuple[int, int]:
    """Wire offsets [start, end) of data line `line` (content and checksum, without its LF)."""
    head = wire.index(b"\n", wire.index(b"\n", wire.index(b"\n") + 1) + 1) + 1  # after stamp
    start = head + line * (h.LINE_CHARS + 2)
    return start, wire.index(b"\n", start)


def beams_on_lines(lines: set[int], width: int = 3, n: int = BEAMS) -> np.ndarray:
    """True for each value with at least one character on one of the data `lines`."""
    first = np.arange(n) * width // h.LINE_CHARS
    last = (np.arange(n) * width + width - 1) // h.LINE_CHARS
    return np.array([a in lines or b in lines for a, b in zip(first, last, strict=True)])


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
        md = [s for s in out[1:] if isinstance(s, h.ScipScan)]
        assert [(s.remaining, s.status, s.ranges_mm[-1]) for s in md] == [
            (1, "99", 1080),
            (0, "99", 1080),
        ]

    def test_gs_two_char_and_cluster(self) -> None:
        """GS uses 2-char values; a cluster of 3 over 10 steps gives 4 values."""
        wire = h.encode_scan_reply("GS0000000903", "00", 0, [100, 200, 300, 4095])
        (scan,) = h.ScipDecoder().feed(wire)
        assert isinstance(scan, h.ScipScan)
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


class TestDamagedScans:
    """A bad data line costs its beams only; a broken header, status or timestamp costs the scan."""

    ranges = (np.arange(BEAMS) * 37 + 500) % 30000

    def decode_one(self, wire: bytes) -> tuple[h.ScipDecoder, list[h.Frame]]:
        dec = h.ScipDecoder()
        return dec, dec.feed(wire + md_reply(self.ranges, 99))

    @pytest.mark.parametrize(
        ("line", "col", "bit"),
        [(0, 5, 0), (20, 63, 3), (21, 0, 6), (49, 64, 2), (50, 42, 7), (50, 43, 1)],
    )
    def test_flipped_bit_loses_the_beams_on_that_line(self, line: int, col: int, bit: int) -> None:
        """One flipped bit (in data, at a line end, in the checksum char; bits 6/7 keep the
        6-bit sum) invalidates exactly the values with a character on that line."""
        wire = bytearray(md_reply(self.ranges))
        start, end = data_line_span(bytes(wire), line)
        assert start + col < end + (col == h.LINE_CHARS)  # col 64 is the checksum character
        wire[start + col] ^= 1 << bit
        dec, (scan, clean) = self.decode_one(bytes(wire))
        assert isinstance(scan, h.ScipScan) and isinstance(clean, h.ScipScan)
        lost = beams_on_lines({line})
        # 64 chars per line touch 22 values (21⅓, and a straddling one at each end); the last
        # line's 43 characters touch 15
        assert lost.sum() == (15 if line == 50 else 22)
        np.testing.assert_array_equal(scan.good, ~lost)
        np.testing.assert_array_equal(scan.ranges_mm[~lost], self.ranges[~lost])
        assert (scan.ranges_mm[lost] == 0).all() and scan.bad_lines == 1
        assert dec.stats.bad_checksum == 1 and dec.stats.frames == 2
        assert clean.good.all() and clean.timestamp_ms == 99

    @pytest.mark.parametrize(
        ("edit", "lost_lines"),
        [("insert", {7}), ("delete", {7}), ("lf_to_char", {7, 8}), ("char_to_lf", {7})],
    )
    def test_misplacing_damage_loses_only_the_lines_it_touches(
        self, edit: str, lost_lines: set[int]
    ) -> None:
        """An inserted or dropped byte, or an LF destroyed or forged inside a line, shifts what
        follows; the lines after it are still placed (from the reply's end) and kept."""
        wire = bytearray(md_reply(self.ranges))
        start, end = data_line_span(bytes(wire), 7)
        if edit == "insert":
            wire.insert(start + 10, ord("5"))
        elif edit == "delete":
            del wire[start + 10]
        elif edit == "lf_to_char":
            wire[end] = ord("5")
        else:
            wire[start + 10] = 0x0A
        dec, (scan, _) = self.decode_one(bytes(wire))
        assert isinstance(scan, h.ScipScan)
        lost = beams_on_lines(lost_lines)
        np.testing.assert_array_equal(scan.good, ~lost)
        np.testing.assert_array_equal(scan.ranges_mm[~lost], self.ranges[~lost])
        assert scan.bad_lines == len(lost_lines) == dec.stats.bad_checksum

    @pytest.mark.parametrize("where", ["echo", "status", "timestamp"])
    def test_broken_header_drops_the_scan(self, where: str) -> None:
        """A damaged echo, status or timestamp line drops that scan; the next one decodes."""
        wire = bytearray(md_reply(self.ranges))
        offset = {"echo": 1, "status": len(MD_ECHO) + 1, "timestamp": len(MD_ECHO) + 6}[where]
        wire[offset] ^= 0x04  # "MH…" is no command echo
        dec, out = self.decode_one(bytes(wire))
        assert [f.timestamp_ms for f in out if isinstance(f, h.ScipScan)] == [99]
        assert dec.stats.bad_checksum + dec.stats.resyncs >= 1

    def test_too_little_surviving_drops_the_scan(self) -> None:
        """Fewer than `min_good_fraction` of the values intact: the scan is dropped, its bad
        lines counted."""
        wire = bytearray(md_reply(self.ranges))
        for line in range(40):  # 40 of 51 lines bad: ~20 % of the values survive
            start, _ = data_line_span(bytes(wire), line)
            wire[start] ^= 0x01
        dec = h.ScipDecoder(min_good_fraction=0.25)
        assert dec.feed(bytes(wire)) == [] and dec.stats.bad_checksum == 40
        (scan,) = h.ScipDecoder(min_good_fraction=0.1).feed(bytes(wire))
        assert isinstance(scan, h.ScipScan) and int(scan.good.sum()) == int(
            (~beams_on_lines(set(range(40)))).sum()
        )

    @pytest.mark.parametrize("damage", ["forged_empty_line", "lost_terminator", "echo_digit"])
    def test_inconsistent_length_drops_the_scan(self, damage: str) -> None:
        """A reply cut short by a forged empty line, run into the next one, or whose echo (which
        has no checksum) names other steps, is not this scan's layout: dropped, not misread."""
        wire = bytearray(md_reply(self.ranges))
        if damage == "forged_empty_line":
            start, _ = data_line_span(bytes(wire), 30)
            wire[start] = 0x0A  # "…\n\n": the reply seems to end after line 29
        elif damage == "lost_terminator":
            wire[-1] = ord("5")  # the empty line is gone: the next reply joins this block
        else:
            wire[8] = ord("0")  # end step 1080 → 1000: 80 values fewer than the lines carry
        dec, out = self.decode_one(bytes(wire))
        assert [f.timestamp_ms for f in out if isinstance(f, h.ScipScan)] == (
            [] if damage == "lost_terminator" else [99]
        )
        assert dec.stats.rejected + dec.stats.resyncs >= 1

    @settings(max_examples=80, deadline=None)
    @given(
        edits=st.lists(
            st.tuples(
                st.integers(-1, 50), st.integers(0, 65), st.integers(0, 2), st.integers(0, 255)
            ),
            unique_by=lambda e: e[0],
            max_size=12,
        )
    )
    def test_kept_values_are_always_the_sent_ones(
        self, edits: list[tuple[int, int, int, int]]
    ) -> None:
        """Whatever byte of a line (its LF too) is flipped, inserted or dropped, a kept value is
        the value sent. One edit per line (line −1: echo, status and timestamp): two errors on
        one line can cancel in SCIP's 6-bit sum, which no decoder can see."""
        wire = bytearray(md_reply(self.ranges))
        head = data_line_span(bytes(wire), 0)[0]
        positions = []
        for line, col, op, value in edits:
            if line < 0:
                pos = col % head
            else:
                start, end = data_line_span(bytes(wire), line)
                pos = start + col % (end - start + 1)
            positions.append((pos, op, value))
        for pos, op, value in sorted(positions, reverse=True):
            if op == 0:
                wire[pos] ^= 1 << (value % 8)
            elif op == 1:
                wire.insert(pos, value)
            else:
                del wire[pos]
        dec = h.ScipDecoder(min_good_fraction=0.0)
        for scan in dec.feed(bytes(wire) + md_reply(self.ranges, 99)):
            if isinstance(scan, h.ScipScan) and scan.ranges_mm.shape == self.ranges.shape:
                np.testing.assert_array_equal(scan.ranges_mm[scan.good], self.ranges[scan.good])
