"""`lidarloc bench scan-message`: the `scan` message's size and cost, packed against listed.

For a RPLIDAR-like scan (360 beams with intensities) and a Hokuyo-like one (1 081 beams), on
both wires, this prints the bytes of one message and the time to build and encode it (what the
daemon's worker pays per scan sent, validation included) and to decode it (what a subscriber
pays), for the layout the protocol uses — packed float32 little-endian `bytes` — and for the
alternative it was chosen over: lists of numbers (float64, as msgspec writes them, and rounded
to mm and 10 µrad, as a careful sender would). The listed form is a plain Struct of this
module, not a lidarloc message.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import timeit
from collections.abc import Callable
from typing import Any

import msgspec
import numpy as np

from protocol.codec import Codec

CASES = {"rplidar-360": (360, True), "hokuyo-1081": (1081, False)}


class ListedScan(msgspec.Struct, frozen=True, kw_only=True, tag="scan"):
    """The same content with number lists: the layout not chosen."""

    robot: str
    seq: int
    stamp_ns: int
    frame: str = "laser"
    angles_rad: list[float]
    ranges_m: list[float]
    intensities: list[float] = msgspec.field(default_factory=list)
    range_max_m: float = 0.0


def _scan(beams: int, intensities: bool, seed: int = 0) -> Any:
    from estimator.scan import Scan

    rng = np.random.default_rng(seed)
    angles = np.angle(np.exp(-1j * np.radians(np.arange(beams) * 360.0 / beams)))
    ranges = rng.uniform(0.2, 25.0, beams)
    ranges[rng.random(beams) < 0.12] = math.inf  # no return
    inten = rng.integers(0, 64, beams).astype(np.float64) if intensities else None
    return Scan.from_ranges(
        1_700_000_000_000_000_000, angles, ranges, intensities=inten, max_range_m=25.0
    )


def _best_us(fn: Callable[[], object], number: int) -> float:
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def measure(case: str, number: int) -> list[dict[str, object]]:
    from daemon.worker import scan_message

    beams, with_intensities = CASES[case]
    scan = _scan(beams, with_intensities)
    ranges = np.where(scan.valid, scan.ranges_m, 0.0)
    inten = [] if scan.intensities is None else scan.intensities.tolist()

    def packed() -> Any:
        return scan_message("bench", 1, scan.stamp_ns, scan)

    def listed() -> Any:
        return ListedScan(
            robot="bench",
            seq=1,
            stamp_ns=scan.stamp_ns,
            angles_rad=scan.angles_rad.tolist(),
            ranges_m=ranges.tolist(),
            intensities=inten,
            range_max_m=25.0,
        )

    def rounded() -> Any:
        return ListedScan(
            robot="bench",
            seq=1,
            stamp_ns=scan.stamp_ns,
            angles_rad=np.round(scan.angles_rad, 5).tolist(),
            ranges_m=np.round(ranges, 3).tolist(),
            intensities=inten,
            range_max_m=25.0,
        )

    rows: list[dict[str, object]] = []
    layouts: list[tuple[str, Callable[[], Any]]] = [
        ("packed f32", packed),
        ("list f64", listed),
        ("list rounded", rounded),
    ]
    for wire in ("json", "msgpack"):
        codec = Codec("json" if wire == "json" else "msgpack")
        for layout, build in layouts:
            data = codec.encode(build())
            if layout == "packed f32":
                decode = functools.partial(codec.decode, data, codec.encoding)
            else:
                typed = (msgspec.json if wire == "json" else msgspec.msgpack).Decoder(ListedScan)
                decode = functools.partial(typed.decode, data)

            def build_encode(b: Callable[[], Any] = build, c: Codec = codec) -> bytes:
                return c.encode(b())

            rows.append(
                {
                    "case": case,
                    "wire": wire,
                    "layout": layout,
                    "bytes": len(data),
                    "build_encode_us": round(_best_us(build_encode, number), 1),
                    "decode_us": round(_best_us(decode, number), 1),
                }
            )
    return rows


def main(argv: list[str]) -> int:
    doc = (__doc__ or "").splitlines()[0]
    parser = argparse.ArgumentParser(prog="lidarloc bench scan-message", description=doc)
    parser.add_argument("--number", type=int, default=300, help="calls per timing (best of 5)")
    parser.add_argument("--json", action="store_true", help="print one JSON object per row")
    args = parser.parse_args(argv)
    for case in CASES:
        for row in measure(case, args.number):
            if args.json:
                print(json.dumps(row), flush=True)
            else:
                print(
                    f"{row['case']:12s} {row['wire']:8s} {row['layout']:13s} "
                    f"{row['bytes']:7d} B   build+encode {row['build_encode_us']:7.1f} µs   "
                    f"decode {row['decode_us']:7.1f} µs",
                    flush=True,
                )
    return 0
