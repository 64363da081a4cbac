"""Binary PGM (`P5`) images: the map_server's grey-level map image.

Header `P5`, width, height and the largest value, separated by whitespace (comments from `#` to
the end of a line allowed), one whitespace byte, then the rows top first: one byte per pixel,
or two big-endian bytes when the largest value exceeds 255.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from maps.errors import MapError

# What a PNG starts with: named in the error, since map_server maps often come as PNG.
_PNG_MAGIC = b"\x89PNG"


def read_pgm(path: Path) -> tuple[np.ndarray, int]:
    """The image (rows, cols), row 0 at the top, and its largest value.

    Raises:
        MapError: missing, unreadable or not a binary PGM.
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MapError(f"{path}: cannot read the map image: {exc.strerror or exc}") from None
    if data.startswith(_PNG_MAGIC):
        raise MapError(f"{path}: PNG map images are not supported; convert it to PGM (P5)")
    if not data.startswith(b"P5"):
        raise MapError(f"{path}: not a binary PGM image (P5)")
    fields: list[int] = []
    pos = 2
    while len(fields) < 3:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if pos < len(data) and data[pos : pos + 1] == b"#":
            end = data.find(b"\n", pos)
            pos = len(data) if end < 0 else end + 1
            continue
        start = pos
        while pos < len(data) and data[pos : pos + 1].isdigit():
            pos += 1
        if start == pos:
            raise MapError(f"{path}: malformed PGM header")
        fields.append(int(data[start:pos]))
    if pos >= len(data) or not data[pos : pos + 1].isspace():
        raise MapError(f"{path}: malformed PGM header")
    pos += 1
    width, height, maxval = fields
    if width <= 0 or height <= 0 or not 0 < maxval < 65536:
        raise MapError(f"{path}: PGM size {width}×{height} or largest value {maxval} is invalid")
    dtype = np.dtype(np.uint8) if maxval < 256 else np.dtype(">u2")
    need = width * height * dtype.itemsize
    if len(data) - pos < need:
        raise MapError(f"{path}: PGM image truncated ({len(data) - pos} of {need} pixel bytes)")
    pixels = np.frombuffer(data, dtype=dtype, count=width * height, offset=pos)
    return pixels.reshape(height, width).astype(np.int64), maxval


def write_pgm(path: Path, image: np.ndarray) -> None:
    """Write an (rows, cols) uint8 image, row 0 at the top."""
    rows, cols = image.shape
    path.write_bytes(
        f"P5\n{cols} {rows}\n255\n".encode() + np.ascontiguousarray(image, np.uint8).tobytes()
    )
