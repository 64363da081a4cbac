"""Record a lidar's raw bytes to a capture file: `python -m drivers.record`.

    python -m drivers.record --model rplidar --port /dev/ttyUSB0 --seconds 30 \\
        --note site="bay 3" --note mount="front, 0.3 m up" a1-bay3.cap

Runs the model's driver (so the device is started exactly as the daemon starts it), writes every
byte read and written to the capture (format: `drivers.capture`), and prints one summary line.
Replay it with `lidarloc sim --replay FILE`.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

from drivers.driver import MODELS, make_driver
from drivers.errors import DeviceError, DriverConfigError


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m drivers.record", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--model", choices=MODELS, required=True)
    parser.add_argument("--port", required=True, help="device path or pyserial URL")
    parser.add_argument("--baud", type=int, help="line speed (default: the model's)")
    parser.add_argument("--seconds", type=float, default=10.0, help="how long to record")
    parser.add_argument("--scan-mode", help="rplidar: standard | express | dense")
    parser.add_argument(
        "--note", action="append", default=[], metavar="KEY=VALUE", help="provenance header item"
    )
    parser.add_argument("output", help="the capture file to write")
    args = parser.parse_args(argv)
    notes = {}
    for item in args.note:
        key, sep, value = item.partition("=")
        if not sep or not key:
            parser.error(f"--note {item!r}: expected KEY=VALUE")
        notes[key.strip()] = value
    options: dict[str, object] = {"capture_path": args.output, "capture_notes": notes}
    if args.scan_mode:
        options["scan_mode"] = args.scan_mode
    try:
        drv = make_driver(args.model, args.port, args.baud, **options)
        scans = 0
        with drv:
            deadline = time.monotonic() + args.seconds
            while time.monotonic() < deadline:
                scans += len(drv.read_scans())
            stats = drv.stats
    except DriverConfigError as exc:
        print(f"record: {exc}", file=sys.stderr)
        return 78
    except DeviceError as exc:
        print(f"record: {exc}", file=sys.stderr)
        return 1
    print(
        f"recorded {args.output}: {scans} scans, {stats.bytes_read} bytes, "
        f"{stats.bad_checksum} bad checksums, {stats.resyncs} resyncs",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
