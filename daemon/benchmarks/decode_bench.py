"""`lidarloc bench decode`: frame decoding throughput per lidar family, and the reader's CPU.

Part 1 decodes a synthetic stream of each family in serial-sized chunks on one thread and
prints samples/s for the decoder alone and for decoder + scan assembly (what the reader thread
does), with the ratio to that family's fastest real device (RPLIDAR S2 32 k samples/s, LD06
4.5 k/s, UTM-30LX 43 k/s).
Part 2 follows each fake device at its real rate through a pty with the real driver and prints
the reader thread's CPU share (`time.thread_time()` over wall time); the dense-capsule row runs
the fake RPLIDAR at the S2's 32 k samples/s.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

REAL_RATE = {"rplidar": 32_000.0, "ld06": 4_500.0, "hokuyo": 43_000.0}


def _streams(rng: np.random.Generator) -> list[tuple[str, str, bytes, int, Callable[[], object]]]:
    """(name, family, bytes, samples, decoder factory) for each stream kind."""
    from drivers import hokuyo, ld06
    from drivers import rplidar as rp

    out: list[tuple[str, str, bytes, int, Callable[[], object]]] = []

    def rp_decoder(ans_type: int, size: int) -> Callable[[], object]:
        def make() -> object:
            dec = rp.RplidarDecoder()
            dec.feed(rp.encode_descriptor(size, 1, ans_type))
            return dec

        return make

    n = 400_000
    angles = np.mod(np.arange(n) * (360.0 / 800), 360.0)
    nodes = rp.encode_nodes(
        angles, rng.integers(150, 12000, n), np.full(n, 47), np.mod(np.arange(n), 800) == 0
    )
    out.append(("rplidar standard", "rplidar", nodes, n, rp_decoder(0x81, 5)))
    k = 12_500
    starts = np.mod(np.arange(k) * 32 * (360.0 / 800), 360.0)
    express = rp.encode_express_capsules(starts, rng.integers(150, 12000, (k, 32)))
    out.append(("rplidar express", "rplidar", express, k * 32, rp_decoder(0x82, 84)))
    starts = np.mod(np.arange(k) * 40 * (360.0 / 800), 360.0)
    dense = rp.encode_dense_capsules(starts, rng.integers(150, 30000, (k, 40)))
    out.append(("rplidar dense", "rplidar", dense, k * 40, rp_decoder(0x85, 84)))
    k = 30_000
    starts = np.mod(np.arange(k) * 9.6, 360.0)
    packets = ld06.encode_packets(
        np.full(k, 3600),
        starts,
        starts + 8.8,
        rng.integers(20, 12000, (k, 12)),
        rng.integers(0, 255, (k, 12)),
        np.arange(k),
    )
    out.append(("ld06", "ld06", packets, k * 12, ld06.Ld06Decoder))
    scans = 300
    echo = hokuyo.scan_params("MD", 0, 1080, 1, 0, 0)
    md = b"".join(
        hokuyo.encode_scan_reply(echo, "99", i, rng.integers(23, 30000, 1081)) for i in range(scans)
    )
    out.append(("hokuyo MD", "hokuyo", md, scans * 1081, hokuyo.ScipDecoder))
    return out


def _assembler_for(family: str) -> Callable[[list[object]], int]:
    """A function pushing decoded frames through the family's scan assembly; returns scans."""
    from drivers.assembly import SweepAssembler
    from drivers.hokuyo import ScipScan
    from drivers.hokuyo_driver import HokuyoDriver
    from drivers.ld06 import Points
    from drivers.rplidar import Measurements

    if family == "hokuyo":
        drv = HokuyoDriver("/dev/null")
        drv._params = {
            "ARES": 1440,
            "AFRT": 540,
            "DMIN": 23,
            "DMAX": 30000,
            "AMIN": 0,
            "AMAX": 1080,
            "SCAN": 2400,
        }
        drv._step_s = 60.0 / (2400 * 1440)

        def hokuyo_push(frames: list[object]) -> int:
            return len([drv._to_scan(f, 0) for f in frames if isinstance(f, ScipScan)])

        return hokuyo_push
    asm = SweepAssembler(
        boundary="flag" if family == "rplidar" else "wrap",
        min_range_m=0.1,
        max_range_m=30.0,
        nominal_period_s=0.1,
    )

    def push(frames: list[object]) -> int:
        count = 0
        for f in frames:
            if isinstance(f, Measurements):
                count += len(
                    asm.push(f.angle_deg, f.distance_mm, f.quality.astype(float), 0, start=f.start)
                )
            elif isinstance(f, Points):
                count += len(asm.push(f.angle_deg, f.distance_mm, f.intensity, 0, period_s=0.1))
        return count

    return push


def _throughput(chunk: int, repeat: int) -> None:
    rng = np.random.default_rng(0)
    print(f"decode throughput, one thread, {chunk}-byte reads (best of {repeat})")
    print(f"{'stream':18} {'decode':>14} {'+ assembly':>14} {'real max':>10} {'ratio':>8}")
    for name, family, data, samples, make in _streams(rng):
        best_dec = best_all = float("inf")
        for _ in range(repeat):
            dec = make()
            t0 = time.perf_counter()
            frames = []
            for i in range(0, len(data), chunk):
                frames += dec.feed(data[i : i + chunk])  # type: ignore[attr-defined]
            t1 = time.perf_counter()
            _assembler_for(family)(frames)
            t2 = time.perf_counter()
            best_dec, best_all = min(best_dec, t1 - t0), min(best_all, t2 - t0)
        rate_dec, rate_all = samples / best_dec, samples / best_all
        real = REAL_RATE[family]
        print(
            f"{name:18} {rate_dec / 1e6:10.2f} M/s {rate_all / 1e6:10.2f} M/s "
            f"{real / 1e3:8.1f} k {rate_all / real:7.0f}×"
        )


def _follow(model: str, seconds: float, options: dict[str, Any], time_scale: float = 1.0) -> None:
    from drivers.driver import make_driver
    from drivers.fake import make_fake

    result: dict[str, float] = {}
    with make_fake(model, time_scale=time_scale) as dev:
        drv = make_driver(model, dev.path, **options)

        def reader() -> None:
            with drv:
                scans = 0
                cpu0, wall0 = time.thread_time(), time.perf_counter()
                while time.perf_counter() - wall0 < seconds:
                    scans += len(drv.read_scans())
                result.update(
                    cpu=time.thread_time() - cpu0, wall=time.perf_counter() - wall0, scans=scans
                )

        t = threading.Thread(target=reader)
        t.start()
        t.join()
        rate = dev.simulator.sensor.samples_per_s * time_scale
    label = f"{model} {options.get('scan_mode', '')}".strip()
    print(
        f"{label:18} {rate / 1e3:6.1f} k samples/s  "
        f"{result['scans'] / result['wall']:5.1f} scans/s  "
        f"reader CPU {100 * result['cpu'] / result['wall']:5.2f} % of one core"
    )


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="lidarloc bench decode", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--chunk", type=int, default=4096, help="bytes per read (default 4096)")
    parser.add_argument("--repeat", type=int, default=3, help="repetitions; the best is reported")
    parser.add_argument(
        "--follow-s", type=float, default=5.0, help="seconds to follow each fake device"
    )
    parser.add_argument("--no-follow", action="store_true", help="skip the reader CPU part")
    args = parser.parse_args(argv)
    _throughput(args.chunk, args.repeat)
    if not args.no_follow:
        print(
            f"\nreader thread following a fake device at the real rate ({args.follow_s:g} s each)"
        )
        s2_scale = REAL_RATE["rplidar"] / 3600.0  # the simulated A1-class head runs 3.6 k/s
        for model, options, scale in (
            ("rplidar", {"scan_mode": "standard"}, 1.0),
            ("rplidar", {"scan_mode": "express"}, 1.0),
            ("rplidar", {"scan_mode": "dense"}, s2_scale),
            ("ld06", {}, 1.0),
            ("hokuyo", {}, 1.0),
        ):
            _follow(model, args.follow_s, options, scale)
    return 0
