"""Property tests for every decoder: no byte stream makes one raise, chunking never changes
the result, and after garbage a decoder is back in sync within one frame."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import hokuyo as h
from drivers import ld06
from drivers import rplidar as rp

FAST = settings(max_examples=60, deadline=None)


# ---------------------------------------------------------------- valid frame generators


@st.composite
def node_stream(draw: st.DrawFn) -> tuple[list[bytes], np.ndarray]:
    """A stretch of one revolution as a real RPLIDAR sends it: angles increasing by a steady
    step, noisy ranges (sensor noise reaches the 0.25 mm wire unit), dropouts with quality 0."""
    n = draw(st.integers(20, 60))
    a0 = draw(st.floats(0.0, 280.0))
    step = draw(st.floats(0.3, 1.5))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    angles = np.round((a0 + step * np.arange(n)) * 64) / 64
    base_mm = draw(st.floats(150.0, 12000.0))
    dist = np.round((base_mm + rng.normal(0.0, 10.0, n)) * 4) / 4
    dropout = rng.random(n) < draw(st.floats(0.0, 0.3))
    dist[dropout] = 0.0
    qual = np.where(dropout, 0, rng.integers(10, 64, n))
    raw = rp.encode_nodes(angles, dist, qual, np.zeros(n, bool))
    return [raw[i * 5 : (i + 1) * 5] for i in range(n)], dist


@st.composite
def capsule_stream(draw: st.DrawFn, dense: bool) -> tuple[list[bytes], np.ndarray]:
    k = draw(st.integers(3, 8))
    per = rp.DENSE_SAMPLES if dense else rp.EXPRESS_SAMPLES
    starts = np.mod(draw(st.floats(0.0, 359.0)) + 5.0 * np.arange(k), 360.0)
    seed = draw(st.integers(0, 2**16))
    dist = np.random.default_rng(seed).integers(0, 16000, (k, per)).astype(float)
    raw = (
        rp.encode_dense_capsules(starts, dist)
        if dense
        else rp.encode_express_capsules(starts, dist)
    )
    return [raw[i * 84 : (i + 1) * 84] for i in range(k)], dist


@st.composite
def ld06_stream(draw: st.DrawFn) -> tuple[list[bytes], np.ndarray]:
    k = draw(st.integers(2, 6))
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    starts = np.mod(draw(st.floats(0.0, 359.0)) + 9.6 * np.arange(k), 360.0)
    dist = rng.integers(0, 12000, (k, 12)).astype(float)
    raw = ld06.encode_packets(
        np.full(k, 3600), starts, starts + 8.8, dist, rng.integers(0, 256, (k, 12)), np.arange(k)
    )
    return [raw[i * 47 : (i + 1) * 47] for i in range(k)], dist


@st.composite
def scip_stream(draw: st.DrawFn) -> tuple[list[bytes], list[list[int]]]:
    k = draw(st.integers(2, 5))
    frames, values = [], []
    for i in range(k):
        n = draw(st.integers(1, 150))
        v = draw(st.lists(st.integers(0, 60000), min_size=n, max_size=n))
        frames.append(h.encode_scan_reply(h.scan_params("MD", 0, n - 1, 1, 0, 0), "99", i, v))
        values.append(v)
    return frames, values


garbage = st.binary(min_size=1, max_size=300)


def splits(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    return [data[a:b] for a, b in zip([0, *points], [*points, len(data)], strict=True)]


# ---------------------------------------------------------------- decoder adapters


def rplidar_stream_decoder(ans_type: int) -> Callable[[], rp.RplidarDecoder]:
    def make() -> rp.RplidarDecoder:
        dec = rp.RplidarDecoder()
        dec.feed(rp.encode_descriptor(5 if ans_type == 0x81 else 84, 1, ans_type))
        return dec

    return make


def distances(frames: list[object]) -> list[float]:
    out: list[float] = []
    for f in frames:
        if isinstance(f, rp.Measurements | ld06.Points):
            out += f.distance_mm.tolist()
    return out


DECODERS: dict[str, Callable[[], object]] = {
    "rplidar-response": rp.RplidarDecoder,
    "rplidar-nodes": rplidar_stream_decoder(0x81),
    "rplidar-express": rplidar_stream_decoder(0x82),
    "rplidar-dense": rplidar_stream_decoder(0x85),
    "rplidar-requests": rp.RequestDecoder,
    "ld06": ld06.Ld06Decoder,
    "scip": h.ScipDecoder,
    "scip-commands": h.CommandDecoder,
}


def feed_all(dec: object, chunks: list[bytes]) -> list[object]:
    out: list[object] = []
    for chunk in chunks:
        out += dec.feed(chunk)  # type: ignore[attr-defined]
    return out


# ---------------------------------------------------------------- properties


class TestNeverRaises:
    @FAST
    @given(data=st.binary(max_size=2000), cuts=st.lists(st.integers(0, 2000), max_size=8))
    def test_random_bytes(self, data: bytes, cuts: list[int]) -> None:
        """Random bytes in random chunks: every decoder returns (possibly nothing), never raises."""
        for make in DECODERS.values():
            feed_all(make(), splits(data, cuts))

    @FAST
    @given(
        frames=st.one_of(
            node_stream(), capsule_stream(False), capsule_stream(True), ld06_stream(), scip_stream()
        ),
        flips=st.lists(
            st.tuples(st.integers(0, 10**6), st.integers(0, 7)), min_size=1, max_size=20
        ),
        cut=st.integers(0, 10**6),
    )
    def test_bit_flipped_and_truncated_valid_streams(
        self, frames: tuple[list[bytes], object], flips: list[tuple[int, int]], cut: int
    ) -> None:
        """Valid streams with flipped bits, truncated anywhere: no decoder raises."""
        data = bytearray(b"".join(frames[0]))
        for pos, bit in flips:
            data[pos % len(data)] ^= 1 << bit
        stream = bytes(data[: cut % (len(data) + 1)])
        for make in DECODERS.values():
            feed_all(make(), [stream])

    @FAST
    @given(
        a=st.one_of(node_stream(), ld06_stream(), scip_stream(), capsule_stream(True)),
        b=st.one_of(node_stream(), ld06_stream(), scip_stream(), capsule_stream(False)),
        cuts=st.lists(st.integers(0, 5000), min_size=2, max_size=6),
    )
    def test_spliced_frames(
        self, a: tuple[list[bytes], object], b: tuple[list[bytes], object], cuts: list[int]
    ) -> None:
        """Pieces of frames of different protocols spliced together: no decoder raises."""
        pieces = [
            bytes(f[: c % (len(f) + 1)]) for f, c in zip(a[0] + b[0], cuts * 50, strict=False)
        ]
        stream = b"".join(pieces)
        for make in DECODERS.values():
            feed_all(make(), [stream])


class TestChunkingInvariance:
    @FAST
    @given(
        noise=st.binary(max_size=60),
        frames=st.one_of(node_stream(), capsule_stream(False), capsule_stream(True), ld06_stream()),
        cuts=st.lists(st.integers(0, 5000), max_size=10),
    )
    def test_split_points_do_not_change_samples(
        self, noise: bytes, frames: tuple[list[bytes], object], cuts: list[int]
    ) -> None:
        """However the bytes are chunked, the decoded samples are the same."""
        stream = noise + b"".join(frames[0])
        for name in ("rplidar-nodes", "rplidar-express", "rplidar-dense", "ld06"):
            whole = distances(feed_all(DECODERS[name](), [stream]))
            assert distances(feed_all(DECODERS[name](), splits(stream, cuts))) == whole


class TestResync:
    @FAST
    @given(junk=garbage, frames=node_stream())
    def test_rplidar_nodes(self, junk: bytes, frames: tuple[list[bytes], np.ndarray]) -> None:
        """Standard nodes have no checksum, so garbage can fake an alignment for a few nodes;
        on a real (noisy) stream the decoder is back in sync within ten nodes."""
        raw, dist = frames
        dec = DECODERS["rplidar-nodes"]()
        got = distances(feed_all(dec, [junk + b"".join(raw)]))
        tail = dist[10:].tolist()
        assert got[-len(tail) :] == tail

    @FAST
    @given(junk=garbage, frames=st.one_of(capsule_stream(False), capsule_stream(True)))
    def test_rplidar_capsules(self, junk: bytes, frames: tuple[list[bytes], np.ndarray]) -> None:
        """Capsules: after garbage, all but the first capsule decode (once their successor came)."""
        raw, dist = frames
        name = "rplidar-dense" if dist.shape[1] == rp.DENSE_SAMPLES else "rplidar-express"
        got = distances(feed_all(DECODERS[name](), [junk + b"".join(raw)]))
        tail = dist[1:-1].ravel().tolist()
        assert got[-len(tail) :] == tail

    @FAST
    @given(junk=garbage, status=st.integers(0, 2), code=st.integers(0, 0xFFFF))
    def test_rplidar_single_response(self, junk: bytes, status: int, code: int) -> None:
        """A reply after garbage decodes: A5 5A inside garbage is not taken for a descriptor."""
        frames = feed_all(rp.RplidarDecoder(), [junk + rp.encode_health(status, code)])
        assert frames[-1] == rp.DeviceHealth(status, code)

    @FAST
    @given(junk=garbage, frames=ld06_stream())
    def test_ld06(self, junk: bytes, frames: tuple[list[bytes], np.ndarray]) -> None:
        """LD06: after garbage, every packet but possibly the first decodes."""
        raw, dist = frames
        got = distances(feed_all(ld06.Ld06Decoder(), [junk + b"".join(raw)]))
        tail = dist[1:].ravel().tolist()
        assert got[-len(tail) :] == tail

    @FAST
    @given(junk=garbage, frames=scip_stream())
    def test_scip(self, junk: bytes, frames: tuple[list[bytes], list[list[int]]]) -> None:
        """SCIP: after garbage, every reply but possibly the first decodes."""
        raw, values = frames
        out = feed_all(h.ScipDecoder(), [junk + b"".join(raw)])
        got = [f.ranges_mm.tolist() for f in out if isinstance(f, h.ScipScan)]
        assert got[-(len(values) - 1) :] == values[1:]
