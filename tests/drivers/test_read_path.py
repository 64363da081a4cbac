"""The reader's cheaper path, against what it replaced: the serial port read from its descriptor
(on a real pty), the SCIP decoder's undamaged-reply path, the one-number unwrap, the median and
the range mask. Each must give exactly what the general code gives."""

from __future__ import annotations

import contextlib
import itertools
import os
import random
import time
from collections.abc import Iterator

import numpy as np
import pytest

from drivers import hokuyo as h
from drivers.assembly import valid_mask
from drivers.clock import WrapCounter
from drivers.errors import DeviceError
from drivers.numeric import median
from drivers.transport import SerialTransport


@pytest.fixture
def pty_port() -> Iterator[tuple[int, str]]:
    master, slave = os.openpty()
    path = os.ttyname(slave)
    os.close(slave)  # the transport opens it by path, like a device
    yield master, path
    with contextlib.suppress(OSError):  # a test may have closed it (an unplug)
        os.close(master)


class TestSerialDescriptorReads:
    def test_a_device_path_is_read_from_its_descriptor(self, pty_port: tuple[int, str]) -> None:
        """One read returns every byte that is there, and waits at most the timeout for one."""
        master, path = pty_port
        port = SerialTransport(path, 115200, timeout_s=0.05)
        port.open()
        try:
            assert port._fd is not None  # the direct path, not pyserial's read
            t0 = time.monotonic()
            assert port.read() == b""
            assert time.monotonic() - t0 >= 0.04
            assert port.read_available() == b""
            burst = bytes(range(256)) * 12  # 3 KiB, more than a SCIP scan
            os.write(master, burst)
            got = b""
            deadline = time.monotonic() + 2.0
            while len(got) < len(burst) and time.monotonic() < deadline:
                got += port.read()
            assert got == burst
            os.write(master, b"abc")
            time.sleep(0.05)
            assert port.read_available(2) == b"ab"
            assert port.read(10) == b"c"
        finally:
            port.close()

    def test_a_vanished_device_raises_device_error(self, pty_port: tuple[int, str]) -> None:
        """The pty's other end closing (an unplug) makes the next read raise DeviceError."""
        master, path = pty_port
        port = SerialTransport(path, 115200, timeout_s=0.2)
        port.open()
        try:
            os.close(master)
            with pytest.raises(DeviceError):
                for _ in range(5):
                    port.read()
        finally:
            port.close()

    def test_urls_keep_pyserials_reads(self) -> None:
        port = SerialTransport("loop://", 115200, timeout_s=0.05)
        port.open()
        try:
            assert port._fd is None
            port.write(b"hello")
            assert port.read() == b"hello"
            assert port.read() == b""
        finally:
            port.close()


def _general(body: bytes, n_chars: int) -> object:
    """`_decode_lines` without its undamaged-reply path."""
    fast, h._clean_payload = h._clean_payload, lambda body, n: None  # type: ignore[assignment]
    try:
        return h._decode_lines(body, n_chars)
    finally:
        h._clean_payload = fast


def _same(a: object, b: object) -> bool:
    if a is None or b is None:
        return a is None and b is None
    assert isinstance(a, tuple) and isinstance(b, tuple)
    (pa, oka, na), (pb, okb, nb) = a, b
    same_ok = (oka is None and okb is None) or (
        oka is not None and okb is not None and np.array_equal(oka, okb)
    )
    return bool(pa.dtype == pb.dtype and np.array_equal(pa, pb) and same_ok and na == nb)


class TestScipUndamagedPath:
    def test_agrees_with_the_general_decoder_on_clean_and_damaged_bodies(self) -> None:
        """Random sizes and widths; clean, one byte flipped, dropped, inserted or an LF added or
        removed: the payload, the lost characters and the lost lines are the general code's."""
        rng = np.random.default_rng(5)
        fast_taken = 0
        for trial in range(1500):
            n = int(rng.integers(1, 1200))
            width = int(rng.choice([2, 3]))
            values = rng.integers(0, 1 << (6 * width), n)
            echo = h.scan_params("MD" if width == 3 else "MS", 0, n - 1, 1, 0, 0)
            wire = h.encode_scan_reply(echo, "99", int(rng.integers(0, 1 << 24)), values)
            body = bytearray(b"\n".join(wire[:-2].split(b"\n")[2:]) + b"\n")
            at = int(rng.integers(len(body)))
            damage = trial % 6
            if damage == 1:
                body[at] ^= 1 << int(rng.integers(8))
            elif damage == 2:
                del body[at]
            elif damage == 3:
                body.insert(at, int(rng.integers(256)))
            elif damage == 4:
                body[at] = 0x0A
            elif damage == 5 and body.count(b"\n") > 1:
                body[body.index(b"\n")] = 0x30
            got = h._decode_lines(bytes(body), n * width)
            assert _same(got, _general(bytes(body), n * width)), trial
            fast_taken += h._clean_payload(bytes(body), n * width) is not None
        assert fast_taken >= 250  # every clean body, at least

    def test_a_flipped_high_bit_that_keeps_the_checksum_is_not_clean(self) -> None:
        """0x30 → 0xB0 keeps the 6-bit sum: the character check must reject it."""
        wire = h.encode_scan_reply("MD0000108001001", "99", 1, np.full(1081, 1000))
        body = bytearray(b"\n".join(wire[:-2].split(b"\n")[2:]) + b"\n")
        body[10] |= 0x80
        assert h._clean_payload(bytes(body), 3243) is None
        assert _same(h._decode_lines(bytes(body), 3243), _general(bytes(body), 3243))

    def test_value_decoding_of_scip_characters(self) -> None:
        """The matrix-product decode is the shift-and-OR of the 6-bit characters."""

        def shift_or(chars: np.ndarray, width: int) -> np.ndarray:
            c = (chars.astype(np.int64) - 0x30).reshape(-1, width)
            out = np.zeros(c.shape[0], np.int64)
            for col in range(width):
                out = (out << 6) | c[:, col]
            return out

        rng = np.random.default_rng(1)
        for width in (2, 3, 4):
            chars = rng.integers(0x30, 0x70, 999 * width).astype(np.uint8)
            assert np.array_equal(h.decode_values(chars, width), shift_or(chars, width))
            stamp = chars[:4]
            assert h._decode_timestamp(stamp.tobytes()) == int(shift_or(stamp, 4)[0])


class TestSmallNumerics:
    def test_one_number_unwrap_is_the_array_unwrap(self) -> None:
        rng = random.Random(3)
        for modulus in (2, 7, 30000, 1 << 24):
            one, many = WrapCounter(modulus), WrapCounter(modulus)
            for _ in range(3000):
                raw = rng.randrange(-3 * modulus, 3 * modulus)
                assert one.unwrap(raw) == int(many.unwrap_array(np.array([raw]))[0])

    def test_median_is_numpys(self) -> None:
        rng = np.random.default_rng(2)
        for trial in range(5000):
            x = rng.normal(size=int(rng.integers(1, 100))) * 100.0
            x = np.round(x) if trial % 3 == 0 else x  # ties
            if trial % 17 == 0:
                x[rng.integers(x.shape[0])] = np.nan
            assert np.array_equal(median(x), float(np.median(x)), equal_nan=True)
        assert np.isnan(median(np.zeros(0)))

    def test_range_mask_is_the_three_comparisons(self) -> None:
        rng = np.random.default_rng(4)
        specials = [0.0, -1.0, np.nan, np.inf, -np.inf, 1e-9, 0.02, 0.0199999, 30.0, 30.000001]
        for _ in range(1000):
            r = rng.choice(specials, size=100) * rng.choice([1.0, rng.random()])
            lo = float(rng.choice([0.0, -0.5, 1e-9, 0.02, 0.15, np.nan]))
            hi = float(rng.choice([30.0, 0.0, np.inf, 12.0]))
            assert np.array_equal(valid_mask(r, lo, hi), (r > 0.0) & (r >= lo) & (r <= hi))


def _reference_support_slope(ts: np.ndarray, a: np.ndarray, max_skew: float) -> float:
    """`drivers.clock._support_slope` as it was, on numpy scalars."""
    hull: list[int] = []
    for i in range(ts.shape[0]):
        while len(hull) >= 2:
            j, k = hull[-2], hull[-1]
            cross = (ts[k] - ts[j]) * (a[i] - a[j]) - (a[k] - a[j]) * (ts[i] - ts[j])
            if cross > 0.0:
                break
            hull.pop()
        hull.append(i)

    def slope(j: int, k: int) -> float:
        return float((a[k] - a[j]) / (ts[k] - ts[j]))

    while len(hull) >= 2 and slope(hull[0], hull[1]) < -max_skew:
        hull.pop(0)
    while len(hull) >= 2 and slope(hull[-2], hull[-1]) > max_skew:
        hull.pop()
    if len(hull) < 2:
        return 0.0
    mean_t = float(ts[hull[0] : hull[-1] + 1].mean())
    for j, k in itertools.pairwise(hull):
        if ts[k] >= mean_t:
            return min(max(slope(j, k), -max_skew), max_skew)
    return 0.0


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_the_clocks_support_slope_is_the_numpy_scalar_one() -> None:
    """Random envelopes (ties in time, a NaN now and then): the very same slope."""
    from drivers.clock import _support_slope

    rng = np.random.default_rng(6)
    for trial in range(4000):
        n = int(rng.integers(1, 80))
        ts = np.sort(rng.random(n) * 30.0)
        if trial % 50 == 0 and n > 2:
            ts[1] = ts[0]
        a = rng.normal(size=n) * 10.0 ** float(rng.integers(-6, 0)) + 1e-4 * ts
        if trial % 97 == 0:
            a[rng.integers(n)] = np.nan
        max_skew = float(rng.choice([1e-3, 1e-4, 0.0, 1.0]))
        got, want = _support_slope(ts, a, max_skew), _reference_support_slope(ts, a, max_skew)
        assert np.array_equal(got, want, equal_nan=True), trial
