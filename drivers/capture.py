"""Raw serial captures: record a device's bytes with timestamps, read them back.

File format (version 1), gpsfake-style:

    LIDARLOC-CAPTURE 1\\n              magic and version
    model: rplidar\\n                  header lines, "key: value", UTF-8; model and baud are
    baud: 115200\\n                    required, date (ISO 8601 UTC) is written by the recorder,
    date: 2026-12-13T07:00:00Z\\n      any other keys are free provenance notes (site, firmware,
    notes: A1M8 on the test cart\\n    what is odd about this capture, …)
    \\n                                an empty line ends the header
    records…                          binary, until end of file

Each record is `<q t_ns><B direction><I length>` (little-endian, 13 bytes) followed by `length`
bytes: t_ns is the host's Unix time in ns when the bytes were read or written; direction 0 is
device → host (what the driver read), 1 is host → device (what it wrote).

`RecordingTransport` wraps any transport and records what passes (like pyserial's `spy://`).
Replay a capture through a pty with `drivers.fake.replay.ReplayDevice`.
"""

from __future__ import annotations

import datetime as dt
import os
import struct
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from drivers.errors import DriverConfigError
from drivers.resource import OpenClose
from drivers.transport import Transport

MAGIC = b"LIDARLOC-CAPTURE 1\n"
RX = 0  # device → host
TX = 1  # host → device
_RECORD = struct.Struct("<qBI")


class CaptureFormatError(DriverConfigError):
    """The file is not a lidarloc capture, or it is truncated inside its header."""


@dataclass(frozen=True, slots=True)
class Record:
    t_ns: int
    direction: int
    data: bytes


@dataclass(frozen=True, slots=True)
class Capture:
    """A capture in memory: header items and records in file order."""

    header: dict[str, str]
    records: list[Record] = field(default_factory=list)

    @property
    def model(self) -> str:
        return self.header["model"]

    @property
    def baud(self) -> int:
        return int(self.header["baud"])

    def rx_bytes(self) -> bytes:
        """Everything the device sent, concatenated."""
        return b"".join(r.data for r in self.records if r.direction == RX)


class CaptureWriter(OpenClose):
    """Writes a capture file; a context manager. The header is written on open.

    Args:
        path: the file to create (overwritten).
        model: the driver model (rplidar, ld06, hokuyo).
        baud: the line speed.
        notes: free provenance items (written as "key: value" header lines).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        model: str,
        baud: int,
        notes: Mapping[str, str] | None = None,
    ) -> None:
        self.path = Path(path)
        self.header = {"model": model, "baud": str(baud)}
        self.header["date"] = dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
        for key, value in (notes or {}).items():
            if not key or ":" in key or "\n" in key or "\n" in value:
                raise DriverConfigError(f"capture note {key!r}: keys and values are single lines")
            self.header[key] = value
        self._file: BinaryIO | None = None

    def open(self) -> None:
        if self._file is not None:
            return
        self._file = self.path.open("wb")
        text = "".join(f"{k}: {v}\n" for k, v in self.header.items())
        self._file.write(MAGIC + text.encode("utf-8") + b"\n")

    def write(self, direction: int, data: bytes, t_ns: int | None = None) -> None:
        if self._file is None:
            raise ValueError("capture writer is not open")
        if data:
            stamp = time.time_ns() if t_ns is None else t_ns
            self._file.write(_RECORD.pack(stamp, direction, len(data)) + data)

    def close(self) -> None:
        f, self._file = self._file, None
        if f is not None:
            f.close()


def iter_records(f: BinaryIO) -> Iterator[Record]:
    """Records from `f` positioned after the header; a truncated last record is ignored."""
    while True:
        head = f.read(_RECORD.size)
        if len(head) < _RECORD.size:
            return
        t_ns, direction, length = _RECORD.unpack(head)
        data = f.read(length)
        if len(data) < length:
            return
        yield Record(t_ns, direction, data)


def read_header(f: BinaryIO) -> dict[str, str]:
    if f.readline() != MAGIC:
        raise CaptureFormatError("not a lidarloc capture (bad magic line)")
    header: dict[str, str] = {}
    while True:
        line = f.readline()
        if not line:
            raise CaptureFormatError("capture header does not end with an empty line")
        if line == b"\n":
            break
        key, sep, value = line.decode("utf-8", "replace").rstrip("\n").partition(": ")
        if not sep:
            raise CaptureFormatError(f"bad capture header line {line!r}")
        header[key] = value
    for key in ("model", "baud"):
        if key not in header:
            raise CaptureFormatError(f"capture header lacks {key!r}")
    if not header["baud"].isdigit():
        raise CaptureFormatError(f"capture baud {header['baud']!r} is not a number")
    return header


def read_capture(path: str | os.PathLike[str]) -> Capture:
    """Load a whole capture file."""
    with Path(path).open("rb") as f:
        header = read_header(f)
        return Capture(header, list(iter_records(f)))


class RecordingTransport:
    """A transport that records every byte read (RX) and written (TX) to a `CaptureWriter`."""

    def __init__(self, inner: Transport, writer: CaptureWriter) -> None:
        self.inner = inner
        self.writer = writer

    @property
    def is_open(self) -> bool:
        return self.inner.is_open

    def open(self) -> None:
        self.writer.open()
        self.inner.open()

    def close(self) -> None:
        self.inner.close()
        self.writer.close()

    def read(self, max_bytes: int) -> bytes:
        data = self.inner.read(max_bytes)
        self.writer.write(RX, data)
        return data

    def read_available(self, max_bytes: int) -> bytes:
        data = self.inner.read_available(max_bytes)
        self.writer.write(RX, data)
        return data

    def write(self, data: bytes) -> None:
        self.writer.write(TX, data)
        self.inner.write(data)

    def reset_input(self) -> None:
        self.inner.reset_input()

    def set_dtr(self, level: bool) -> bool:
        return self.inner.set_dtr(level)
