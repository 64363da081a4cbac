"""Hokuyo SCIP 2.0 (URG-04LX, UTM-30LX class): a pure codec for both sides.

A reply is the echoed command line, a status line (2 chars + checksum), data lines, and an
empty line, so every reply ends with `\\n\\n`. Line checksum: `(sum(line) & 0x3F) + 0x30`.
Values are 6-bit characters offset by 0x30: 2 chars (GS/MS), 3 chars (GD/MD) for ranges,
4 chars for the ms timestamp; data lines hold ≤ 64 characters and values straddle lines.
Steps are counter-clockwise: angle = (step − AFRT) · 2π / ARES.
Byte facts: /work/shared/notes/protocols.md §4 (SCIP 2.0 specification, urg_c, hokuyolx).
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from drivers.stats import FrameStats

LINE_CHARS = 64
TIMESTAMP_WRAP_MS = 1 << 24
SCAN_COMMANDS = ("MD", "MS", "GD", "GS")

U8Array = npt.NDArray[np.uint8]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

# The echo of every command we know; the decoder uses it to find a reply start after garbage.
_ECHO = re.compile(
    rb"(?:[MG][DS]\d{10}(?:\d{3})?|VV|PP|II|BM|QT|RS|RT|SCIP2\.0|TM[0-2]|SS\d{6}|CR\d{2}|HS[01])"
    rb"(?:;[ -~]{0,16})?$"
)


def checksum(line: bytes) -> int:
    """The SCIP line checksum character (as an int) of `line` (without its LF)."""
    return (sum(line) & 0x3F) + 0x30


def encode_line(content: bytes) -> bytes:
    """`content` + checksum + LF."""
    return content + bytes((checksum(content),)) + b"\n"


def encode_values(values: npt.ArrayLike, width: int) -> bytes:
    """Encode non-negative integers in `width` 6-bit characters each (offset 0x30)."""
    v = np.asarray(values, np.int64).ravel()
    if v.size and (v.min() < 0 or v.max() >= 1 << (6 * width)):
        raise ValueError(f"values must be in [0, {1 << (6 * width)}) for width {width}")
    shifts = 6 * np.arange(width - 1, -1, -1)
    chars = ((v[:, None] >> shifts) & 0x3F) + 0x30
    return chars.astype(np.uint8).tobytes()


def decode_values(chars: U8Array | bytes, width: int) -> IntArray:
    """Inverse of `encode_values` (the length must be a multiple of `width`; every character a
    SCIP one, 0x30..0x6F, as every decoded payload's are). Each character's 6 bits lie apart,
    so `(c0 << 12) | (c1 << 6) | c2` is `c0·4096 + c1·64 + c2`: one matrix product."""
    a = np.frombuffer(chars, np.uint8) if isinstance(chars, bytes) else chars
    values: IntArray = np.matmul((a - np.uint8(0x30)).reshape(-1, width), _weights(width))
    return values


@functools.lru_cache(maxsize=8)
def _weights(width: int) -> IntArray:
    weights = np.left_shift(1, 6 * np.arange(width - 1, -1, -1, dtype=np.int64))
    weights.flags.writeable = False
    return weights


def _decode_timestamp(chars: bytes) -> int:
    """`decode_values(chars, 4)[0]` of 4 SCIP characters, on plain ints."""
    value = 0
    for char in chars:
        value = (value << 6) | (char - 0x30)
    return value


def encode_data_block(payload: bytes) -> bytes:
    """Split encoded values into ≤ 64-char lines, each with its checksum and LF."""
    return b"".join(
        encode_line(payload[i : i + LINE_CHARS]) for i in range(0, len(payload), LINE_CHARS)
    )


# ---------------------------------------------------------------- host-side commands


def encode_command(command: str) -> bytes:
    """A plain command line: `VV`, `PP`, `II`, `BM`, `QT`, `RS`, `SCIP2.0`."""
    return command.encode("ascii") + b"\n"


def scan_params(
    kind: str, start_step: int, end_step: int, cluster: int = 1, interval: int = 0, count: int = 0
) -> str:
    """The echo text of a GD/GS (`kind` G*) or MD/MS (M*) command without its LF."""
    if kind not in SCAN_COMMANDS:
        raise ValueError(f"not a scan command: {kind}")
    if not (0 <= start_step <= end_step <= 9999 and 0 <= cluster <= 99):
        raise ValueError("bad step range or cluster")
    text = f"{kind}{start_step:04d}{end_step:04d}{cluster:02d}"
    if kind[0] == "M":
        if not (0 <= interval <= 9 and 0 <= count <= 99):
            raise ValueError("bad interval or count")
        text += f"{interval:01d}{count:02d}"
    return text


def encode_scan_command(
    kind: str, start_step: int, end_step: int, cluster: int = 1, interval: int = 0, count: int = 0
) -> bytes:
    """GD/GS single scan or MD/MS continuous scanning (`count` 0 = until QT)."""
    return scan_params(kind, start_step, end_step, cluster, interval, count).encode() + b"\n"


# ---------------------------------------------------------------- device-side replies


def encode_status(status: str) -> bytes:
    return encode_line(status.encode("ascii"))


def encode_reply(echo: str, status: str, info: dict[str, str] | None = None) -> bytes:
    """A reply without scan data; `info` items become `LABEL:value;sum` lines (VV/PP/II)."""
    out = [echo.encode("ascii") + b"\n", encode_status(status)]
    for label, value in (info or {}).items():
        content = f"{label}:{value}".encode("ascii")
        out.append(content + b";" + bytes((checksum(content),)) + b"\n")
    out.append(b"\n")
    return b"".join(out)


def encode_scan_reply(echo: str, status: str, timestamp_ms: int, ranges_mm: npt.ArrayLike) -> bytes:
    """A GD/GS/MD/MS data reply: echo, status, timestamp (4 chars), range lines, empty line."""
    width = 2 if echo[1] == "S" else 3
    stamp = encode_line(encode_values([timestamp_ms % TIMESTAMP_WRAP_MS], 4))
    data = encode_data_block(encode_values(ranges_mm, width))
    return echo.encode("ascii") + b"\n" + encode_status(status) + stamp + data + b"\n"


# ---------------------------------------------------------------- host-side decoder


@dataclass(frozen=True, slots=True)
class ScipReply:
    """A reply without scan data (VV, PP, II, BM, QT, an MD acknowledgement, …)."""

    echo: str
    status: str
    info: dict[str, str] = field(default_factory=dict)

    @property
    def command(self) -> str:
        return _command_of(self.echo)


@dataclass(frozen=True, slots=True, eq=False)
class ScipScan:
    """One scan: the ranges of steps start_step..end_step in clusters, as the device sent them.

    `ranges_mm` values below DMIN are error codes (0 = no echo / too far, …), not distances;
    values lost to a bad data line are 0 and False in `good`.
    """

    echo: str
    status: str
    timestamp_ms: int
    start_step: int
    end_step: int
    cluster: int
    remaining: int  # MD/MS: scans still to come (0 with count 0 = unlimited); GD/GS: 0
    ranges_mm: IntArray
    good: BoolArray  # False where a value's characters lay (even partly) on a bad data line
    bad_lines: int = 0  # data lines that failed their checksum (or could not be placed)

    @property
    def command(self) -> str:
        return self.echo[:2]


Frame = ScipReply | ScipScan


def _command_of(echo: str) -> str:
    if echo.startswith("SCIP"):
        return "SCIP2.0"
    return echo[:2]


class ScipDecoder:
    """Device bytes → SCIP replies. Never raises on bad bytes.

    Replies are cut at empty lines. Inside a block, the reply starts at the first line that ends
    with a known command echo and is followed by a well-formed status line, so garbage glued
    before a reply costs nothing but the garbage. A scan (~3.4 kB for 1081 beams) keeps what its
    good data lines carry: the values with a character on a bad line are marked lost, each bad
    line counts in `stats.bad_checksum`. A scan is dropped when its echo, status or timestamp is
    broken, or when fewer than `min_good_fraction` of its values survive. Info replies (VV, PP,
    II) are small and all-or-nothing.

    Args:
        min_good_fraction: the share of a scan's values that must survive for it to be kept.
    """

    def __init__(self, min_good_fraction: float = 0.25) -> None:
        if not 0.0 <= min_good_fraction <= 1.0:
            raise ValueError(f"min_good_fraction must be in [0, 1], got {min_good_fraction}")
        self.min_good_fraction = min_good_fraction
        self.stats = FrameStats()
        self._buf = bytearray()

    def reset(self) -> None:
        self._buf.clear()

    def feed(self, data: bytes) -> list[Frame]:
        self._buf += data
        out: list[Frame] = []
        pos = 0
        buf = self._buf
        while True:
            end = buf.find(b"\n\n", pos)
            if end < 0:
                break
            block = bytes(buf[pos:end]).replace(b"\r", b"")
            frame = self._parse_block(block)
            if frame is not None:
                out.append(frame)
            pos = end + 2
        del buf[:pos]
        if len(buf) > 1 << 16:  # no reply is this long: drop garbage that never ends
            self.stats.bytes_skipped += len(buf)
            self.stats.resyncs += 1
            buf.clear()
        return out

    def _parse_block(self, block: bytes) -> Frame | None:
        head = block.split(b"\n", 2)
        col = _reply_column(head[0], head[1]) if len(head) == 3 else None
        if col is not None:
            # The usual block: the reply from its first line on. Its data lines go to the
            # decoder as they are, not split into lines and joined again.
            line_no, echo_line, status_line = 0, head[0], head[1]
            rest: bytes | None = head[2]
            skipped = col
        else:
            lines = block.split(b"\n")
            start = self._find_reply(lines)
            if start is None:
                self.stats.bytes_skipped += len(block) + 2
                self.stats.resyncs += 1
                return None
            line_no, col = start
            skipped = sum(len(x) + 1 for x in lines[:line_no]) + col
            echo_line, status_line = lines[line_no], lines[line_no + 1]
            rest = b"\n".join(lines[line_no + 2 :]) if len(lines) > line_no + 2 else None
        if skipped:
            self.stats.bytes_skipped += skipped
            self.stats.resyncs += 1
        echo = echo_line[col:].decode("ascii")
        status = status_line[:2].decode("ascii", "replace")
        command = _command_of(echo)
        if command in SCAN_COMMANDS and status in ("00", "99") and rest is not None:
            return self._parse_scan(echo, status, rest)
        info: dict[str, str] = {}
        for line in [] if rest is None else rest.split(b"\n"):
            # LABEL:value;sum, checksum over LABEL:value (without ';')
            if len(line) < 3 or line[-2:-1] != b";" or checksum(line[:-2]) != line[-1]:
                self.stats.bad_checksum += 1
                return None
            label, _, value = line[:-2].decode("ascii", "replace").partition(":")
            info[label] = value
        self.stats.frames += 1
        return ScipReply(echo, status, info)

    def _find_reply(self, lines: list[bytes]) -> tuple[int, int] | None:
        """(line, column) of the echo that starts the reply in this block, or None."""
        for i in range(len(lines) - 1):
            col = _reply_column(lines[i], lines[i + 1])
            if col is not None:
                return i, col
        return None

    def _parse_scan(self, echo: str, status: str, body: bytes) -> ScipScan | None:
        """The scan of a reply whose lines after the status are `body` (joined by LFs)."""
        try:
            start_step, end_step, cluster = int(echo[2:6]), int(echo[6:10]), int(echo[10:12])
            remaining = int(echo[13:15]) if echo[0] == "M" and len(echo) >= 15 else 0
        except ValueError:
            self.stats.rejected += 1
            return None
        width = 2 if echo[1] == "S" else 3
        cluster_n = max(cluster, 1)
        expected = -(-(end_step - start_step + 1) // cluster_n)
        if expected <= 0:
            self.stats.rejected += 1
            return None
        decoded = _decode_lines(body + b"\n", expected * width)
        if decoded is None:
            self.stats.rejected += 1
            return None
        payload, char_ok, bad_lines = decoded
        ranges_mm = decode_values(payload[4:], width)
        if char_ok is None:  # undamaged
            good = np.ones(expected, bool)
        else:
            self.stats.bad_checksum += bad_lines
            if not bool(char_ok[:4].all()):
                return None  # without its time a scan cannot be placed: it is lost whole
            good = np.asarray(char_ok[4:].reshape(-1, width).all(axis=1))
            if int(good.sum()) < self.min_good_fraction * expected:
                return None
            ranges_mm[~good] = 0  # SCIP's "no echo": safe for a reader that ignores `good`
        self.stats.frames += 1
        return ScipScan(
            echo=echo,
            status=status,
            timestamp_ms=_decode_timestamp(payload[:4].tobytes()),
            start_step=start_step,
            end_step=end_step,
            cluster=cluster_n,
            remaining=remaining,
            ranges_mm=ranges_mm,
            good=good,
            bad_lines=bad_lines,
        )


def _reply_column(line: bytes, status: bytes) -> int | None:
    """Where in `line` a reply's echo starts when `status` is its status line, or None."""
    if len(status) != 3 or checksum(status[:2]) != status[2]:
        # a status line without checksum exists only on the SCIP 1.1 switch; require it
        return None
    match = _ECHO.search(line)
    return None if match is None else match.start()


def _lines_ok(text: U8Array, starts: IntArray, ends: IntArray) -> BoolArray:
    """Per line of `text` (from `starts` to its LF at `ends`): checksum and characters good."""
    sums = np.add.reduceat(text, starts, dtype=np.int64) - 0x0A - text[ends - 1]
    # A flipped bit 6 or 7 keeps the 6-bit sum, but leaves 0x30..0x6F: count such characters
    # (uint8 wrap-around puts everything outside above 0x3F; each line's LF is one of them).
    outside = np.add.reduceat((text - np.uint8(0x30)) > 0x3F, starts, dtype=np.int64) - 1
    ok: BoolArray = (
        (ends - starts >= 2) & (((sums & 0x3F) + 0x30) == text[ends - 1]) & (outside == 0)
    )
    return ok


@functools.lru_cache(maxsize=16)
def _layout(n_chars: int) -> tuple[IntArray, IntArray]:
    """(line lengths without LF, payload offset of each line) of a scan's body: the 4-char
    timestamp line, then `n_chars` characters in lines of 64, each + its checksum."""
    n_full, rest = divmod(n_chars, LINE_CHARS)
    lengths = np.full(1 + n_full + (1 if rest else 0), LINE_CHARS + 1, np.int64)
    lengths[0] = 5
    if rest:
        lengths[-1] = rest + 1
    offsets = np.cumsum(lengths - 1) - (lengths - 1)
    lengths.flags.writeable = offsets.flags.writeable = False
    return lengths, offsets


@dataclass(frozen=True, slots=True, eq=False)
class _Clean:
    """Where everything lies in an undamaged scan body of a given size (see `_clean_payload`)."""

    size: int  # bytes of the body, every line's LF included
    lines: int  # its lines: the timestamp's, then the data lines
    lf_stride: bytes  # what `body[5 : stride_end : 66]` is: the LFs of all lines but a short last
    stride_end: int
    payload: IntArray  # the body's index of each payload character (timestamp, then data)
    sum_starts: IntArray  # each line's first character in the payload
    checksums: IntArray  # the body's index of each line's checksum character


# Every byte a line may hold: SCIP's characters (0x30..0x6F, as `_lines_ok`) and its LF.
_LINE_BYTES = bytes(range(0x30, 0x70)) + b"\n"


@functools.lru_cache(maxsize=16)
def _clean_layout(n_chars: int) -> _Clean:
    lengths, offsets = _layout(n_chars)
    ends = np.cumsum(lengths + 1) - 1  # each line's LF
    starts = ends - lengths
    content = lengths - 1
    payload = np.concatenate([np.arange(a, a + n) for a, n in zip(starts, content, strict=True)])
    n_strided = int(np.sum(lengths == LINE_CHARS + 1)) + 1  # the 5-char timestamp line first
    stride_end = 5 + (LINE_CHARS + 2) * (n_strided - 1) + 1
    for array in (payload, offsets, ends):
        array.flags.writeable = False
    return _Clean(
        size=int(ends[-1]) + 1,
        lines=int(lengths.shape[0]),
        lf_stride=b"\n" * n_strided,
        stride_end=stride_end,
        payload=payload,
        sum_starts=offsets,
        checksums=np.asarray(ends - 1),
    )


def _clean_payload(body: bytes, n_chars: int) -> U8Array | None:
    """The payload of an undamaged scan `body`, or None when anything is off (then the general
    `_decode_lines` decides). Exactly its undamaged case: every line in place with its length,
    every character a SCIP one, every checksum right; but with byte operations (C speed) and a
    handful of numpy calls on cached indices instead of finding and measuring each line."""
    clean = _clean_layout(n_chars)
    if (
        len(body) != clean.size
        or body.count(b"\n") != clean.lines
        or body[5 : clean.stride_end : LINE_CHARS + 2] != clean.lf_stride
        or body[-1:] != b"\n"
        or body.translate(None, _LINE_BYTES)
    ):
        return None
    text = np.frombuffer(body, np.uint8)
    payload = text[clean.payload]
    sums = np.add.reduceat(payload, clean.sum_starts, dtype=np.int64)
    if not bool((((sums & 0x3F) + 0x30) == text[clean.checksums]).all()):
        return None
    result: U8Array = payload
    return result


def _decode_lines(body: bytes, n_chars: int) -> tuple[U8Array, BoolArray | None, int] | None:
    """The timestamp and `n_chars` data characters of a scan's `body` (its lines, each + LF).

    Returns (payload, char_ok, bad_lines): the 4 timestamp characters then the data; those of
    lines that failed their checksum (or could not be placed) are 0x30 in `payload` and False
    in `char_ok` (None when all are good); `bad_lines` counts the expected lines lost. None
    when the lines cannot be this reply: their total length is off by more than one byte (the
    echo, which has no checksum, was garbled; the reply was cut short by a forged empty line
    or ran into the next one).

    A line's place in the reply follows from its position: every data line holds 64 characters
    + checksum but the last. Substituted bytes keep every line in place; a byte inserted or
    dropped, or an LF created or destroyed, misplaces the line it is in, so lines are matched
    against the expected layout from the start and from the end; what neither places is lost.
    """
    clean = _clean_payload(body, n_chars)
    if clean is not None:
        return clean, None, 0  # the usual case: an undamaged reply
    exp_len, exp_off = _layout(n_chars)
    if abs(len(body) - int(exp_len.sum()) - exp_len.shape[0]) > 1:
        return None
    text = np.frombuffer(body, np.uint8)
    ends = np.flatnonzero(text == 0x0A)
    starts = np.empty_like(ends)
    starts[0] = 0
    starts[1:] = ends[:-1] + 1
    line_ok = _lines_ok(text, starts, ends)
    obs_len = ends - starts
    n_obs, n_exp = obs_len.shape[0], exp_len.shape[0]
    m = min(n_obs, n_exp)
    same = obs_len[:m] == exp_len[:m]
    n_front = m if bool(same.all()) else int(np.argmin(same))
    same_b = obs_len[::-1][: m - n_front] == exp_len[::-1][: m - n_front]
    n_back = m - n_front if bool(same_b.all()) else int(np.argmin(same_b))
    obs_idx = np.concatenate([np.arange(n_front), np.arange(n_obs - n_back, n_obs)])
    exp_idx = np.concatenate([np.arange(n_front), np.arange(n_exp - n_back, n_exp)])
    ok = line_ok[obs_idx]
    obs_idx, exp_idx = obs_idx[ok], exp_idx[ok]
    content = exp_len[exp_idx] - 1
    within = np.arange(int(content.sum())) - np.repeat(np.cumsum(content) - content, content)
    src = np.repeat(starts[obs_idx], content) + within
    dst = np.repeat(exp_off[exp_idx], content) + within
    payload = np.full(4 + n_chars, 0x30, np.uint8)
    char_ok = np.zeros(4 + n_chars, bool)
    payload[dst] = text[src]
    lost = n_exp - int(exp_idx.shape[0])
    if lost == 0:
        return payload, None, 0  # every line placed and good (what `_clean_payload` takes)
    char_ok[dst] = True
    return payload, char_ok, lost


# ---------------------------------------------------------------- device-side command parsing


@dataclass(frozen=True, slots=True)
class ScipCommand:
    """A host command as the device parses it (`text` without the line ending)."""

    text: str

    @property
    def name(self) -> str:
        return _command_of(self.text)


class CommandDecoder:
    """Device side: splits the host's bytes into command lines (LF, CR or CRLF)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = FrameStats()

    def feed(self, data: bytes) -> list[ScipCommand]:
        self._buf += data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
        *lines, rest = self._buf.split(b"\n")
        self._buf = bytearray(rest[-256:])
        out = []
        for line in lines:
            if line:
                self.stats.frames += 1
                out.append(ScipCommand(line.decode("ascii", "replace")))
        return out
