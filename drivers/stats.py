"""Counters shared by the frame decoders and the drivers."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(slots=True)
class FrameStats:
    """What a decoder saw. Decoders never raise on bad bytes; they count here instead.

    Attributes:
        frames: frames decoded (for node streams: nodes; for capsules/packets: capsules/packets).
        bad_checksum: frames with a well-formed header whose checksum failed (dropped).
        resyncs: times the decoder lost framing and hunted for the next frame start.
        bytes_skipped: bytes discarded while hunting.
        rejected: frames with a good checksum but implausible content (dropped).
    """

    frames: int = 0
    bad_checksum: int = 0
    resyncs: int = 0
    bytes_skipped: int = 0
    rejected: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass(slots=True)
class DriverStats:
    """A driver's health counters (decoder counters plus transport and scan counts)."""

    frames: int = 0
    bad_checksum: int = 0
    resyncs: int = 0
    bytes_skipped: int = 0
    rejected: int = 0
    bytes_read: int = 0
    scans: int = 0
    scans_dropped: int = 0  # partial first revolutions, over-full or malformed sweeps
    opens: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)
