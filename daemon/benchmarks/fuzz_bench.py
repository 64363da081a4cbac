"""`lidarloc bench fuzz [--surface NAME] [--inputs N]`: coverage-guided fuzzing of byte surfaces.

Why atheris (libFuzzer for Python) rather than hypothesis run longer: the byte surfaces are
parsers whose interesting states sit behind exact byte values (an RPLIDAR descriptor `A5 5A` with
a size that fits its type, an LD06 header and CRC, a SCIP echo line and its checksum, a TOML key
of the right type). libFuzzer watches which branches each input reaches and compares bytes
against the constants the code compares with, so it walks into those states by itself and keeps
every input that found new code as the next seeds. Hypothesis draws from strategies we write and
has no view of the code: driven longer, it repeats the same shapes. The property tests keep
those shapes (and the CI speed); the fuzzer looks for what nobody thought to write down.

Each surface runs in its own subprocess (`--worker`), its modules imported under atheris'
bytecode instrumentation, for `--inputs` executions (`-runs`) with a per-input time bound
(`-timeout`: an input running longer is a hang). A crash is any exception other than the
surface's documented error type, or a broken invariant (a decoder or driver must never raise
and what it returns must be well formed: equal lengths, finite numbers, ranges inside their
limits; a decoded payload must hold only finite numbers; a configuration must print back to
TOML that loads again). libFuzzer stops at the first crash or hang and writes the input to
`--artifacts`; such an input becomes a regression case in `tests/fuzz/corpus/<surface>/`.

Coverage: after the run, every input the fuzzer kept (the corpus it grew, which reaches every
branch it reached) is replayed under coverage.py in a fresh process (`--replay`), and the line
coverage of the surface's own modules is printed.

Surfaces:
  rplidar   drivers/rplidar.py, framing.py, the RPLIDAR driver's receive path (standard, express,
            dense streams; descriptors and single responses)
  ld06      drivers/ld06.py, framing.py, the LD06 driver's receive path
  scip      drivers/hokuyo.py (SCIP 2.0 decoder) and the Hokuyo driver's receive path
  carmen    drivers/carmen.py: a CARMEN log file (FLASER, ROBOTLASER1, PARAM lines)
  config    daemon/config.py: the TOML configuration
  set_pose  protocol/codec.py: a set_pose request payload, JSON or MessagePack
  odometry  protocol/codec.py: a wheel-odometry sample, JSON, MessagePack or untyped
  map       maps/: a map folder (map.yaml + image), when `maps.load_map` exists
"""

from __future__ import annotations

import argparse
import atexit
import copy
import importlib
import importlib.util
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
CORPUS_DIR = ROOT / "tests" / "fuzz" / "corpus"  # regression inputs, replayed by tests/fuzz
DEFAULT_INPUTS = 100_000
Target = Callable[[bytes], None]


class FuzzFinding(AssertionError):
    """A broken invariant: the surface returned something malformed (a crash, like a raise)."""


def check(condition: bool, what: str) -> None:
    if not condition:
        raise FuzzFinding(what)


@dataclass(frozen=True)
class Surface:
    """One byte surface: the modules it covers, its documented error, and how to drive it."""

    name: str
    modules: tuple[str, ...]  # imported under instrumentation; their line coverage is reported
    documented_error: str  # the exception the surface may raise on bad input ("none": never)
    max_len: int  # bytes per input
    make: Callable[[], Target]  # called in the worker, after the instrumented imports
    seeds: Callable[[], list[bytes]]  # starting inputs (valid ones: the fuzzer mutates them)
    available: Callable[[], bool] = lambda: True


# -- lidar streams -------------------------------------------------------------------------------


class ScriptedTransport:
    """A recorded session served from memory: each device reply released once the driver has
    written the command that preceded it in the recording; afterwards, only what is pushed."""

    def __init__(self, dialogue: list[tuple[int, bytes]]) -> None:
        from drivers.capture import RX

        self._gated: deque[tuple[int, bytes]] = deque()  # (TX bytes needed first, RX data)
        tx_total = 0
        for direction, data in dialogue:
            if direction == RX:
                self._gated.append((tx_total, data))
            else:
                tx_total += len(data)
        self._ready = bytearray()
        self._written = 0
        self._open = False

    @property
    def is_open(self) -> bool:
        return self._open

    def open(self) -> None:
        self._open = True

    def close(self) -> None:
        self._open = False

    def read(self, max_bytes: int) -> bytes:
        while self._gated and self._written >= self._gated[0][0]:
            self._ready += self._gated.popleft()[1]
        data, self._ready = bytes(self._ready[:max_bytes]), self._ready[max_bytes:]
        if not data:
            time.sleep(0.0005)  # the driver's start-up waits poll; nothing more will come
        return data

    def read_available(self, max_bytes: int) -> bytes:
        return self.read(max_bytes)

    def write(self, data: bytes) -> None:
        self._written += len(data)

    def reset_input(self) -> None:
        self._ready.clear()

    def set_dtr(self, level: bool) -> bool:
        return True


@dataclass(frozen=True)
class Recording:
    """A real session with a fake device: the start-up dialogue and the scan stream after it."""

    model: str
    options: dict[str, Any]
    dialogue: list[tuple[int, bytes]]
    stream: bytes


def record(model: str, tmp: Path, **options: Any) -> Recording:
    """Run the production driver against the fake `model` on a pty, capturing every byte."""
    from drivers.capture import RX, read_capture
    from drivers.driver import make_driver
    from drivers.fake import make_fake

    path = tmp / f"{model}-{len(list(tmp.iterdir()))}.cap"
    fake = make_fake(model)
    fake.start()
    try:
        driver = make_driver(model, fake.path, capture_path=path, **options)
        driver.open()
        scans = 0
        deadline = time.monotonic() + 15.0
        while scans < 4 and time.monotonic() < deadline:
            scans += len(driver.read_scans())
        driver.close()
    finally:
        fake.stop()
    records = list(read_capture(path).records)
    while records and records[-1].direction != RX:
        records.pop()  # what close() wrote
    # the stream starts after the reply to the last command (acknowledgement or descriptor)
    last_tx = max((i for i, r in enumerate(records) if r.direction != RX), default=-1)
    cut = last_tx + 2
    dialogue = [(r.direction, r.data) for r in records[:cut]]
    stream = b"".join(r.data for r in records[cut:] if r.direction == RX)
    return Recording(model, options, dialogue, stream)


def opened_driver(rec: Recording) -> Any:
    """A driver of `rec.model` opened over the recorded dialogue (cloned for each input)."""
    from drivers.driver import make_driver

    driver = make_driver(
        rec.model,
        "fuzz",
        transport=ScriptedTransport(rec.dialogue),
        coalesce_s=0.0,
        **rec.options,
    )
    driver.open()
    return driver


def chunks_of(data: bytes, seed: int) -> Iterator[bytes]:
    """`data` cut into reads of varied sizes (1..~4 KB), chosen by `seed` (the input's byte)."""
    sizes = (1, 7, 64, 500, 4096, 47, 84, 5, 300, 2048)
    pos, i = 0, seed
    while pos < len(data):
        n = sizes[i % len(sizes)] + (seed >> 4)
        yield data[pos : pos + n]
        pos += n
        i += 1 + (seed & 3)


def check_scan(scan: Any) -> None:
    """What every Scan a driver makes must be (the estimator relies on it)."""
    import numpy as np

    n = len(scan)
    check(
        scan.angles_rad.shape == scan.ranges_m.shape == scan.valid.shape == (n,),
        "scan arrays of unequal lengths",
    )
    check(bool(np.all(np.isfinite(scan.angles_rad))), "non-finite scan angle")
    ranges = scan.ranges_m[scan.valid]
    check(bool(np.all(np.isfinite(ranges)) and np.all(ranges > 0.0)), "bad valid range")
    check(bool(np.all(ranges <= scan.max_range_m)), "valid range beyond max_range_m")
    if scan.time_offsets_s is not None:
        offsets = scan.time_offsets_s
        check(offsets.shape == (n,), "time offsets of the wrong length")
        check(bool(np.all(np.isfinite(offsets))), "non-finite beam time")
    check(isinstance(scan.stamp_ns, int) and scan.stamp_ns > 0, "bad scan stamp")


def check_stats(stats: Any) -> None:
    values = stats.as_dict().values()
    check(all(isinstance(v, int) and v >= 0 for v in values), f"bad counters {stats.as_dict()}")


class StreamTarget:
    """Byte 0 picks the recording (RPLIDAR: standard/express/dense), byte 1 the read sizes; the
    rest goes both to a fresh decoder (which must hunt for its own framing, descriptors
    included) and to a clone of the driver opened on that recording (its receive path:
    decoder, sweep assembly, device clock).

    `raw_every`: only inputs whose byte 1 is a multiple of it also go to the fresh decoder
    (the driver runs the same decoder; an LD06 or SCIP decoder has no state that a fresh one
    would reach and the driver's would not, and skipping it halves the cost per input)."""

    def __init__(
        self,
        recordings: list[Recording],
        decoder: Callable[[], Any],
        check_frame: Callable[[Any], None],
        raw_every: int = 1,
    ) -> None:
        self._templates = [opened_driver(r) for r in recordings]
        self._raw_every = raw_every
        self._decoder = decoder
        self._check_frame = check_frame
        self._recv_ns = time.time_ns()

    def __call__(self, data: bytes) -> None:
        if len(data) < 2:
            return
        template = self._templates[data[0] % len(self._templates)]
        body = data[2:]
        if data[1] % self._raw_every == 0:
            decoder = self._decoder()
            for chunk in chunks_of(body, data[1]):
                for frame in decoder.feed(chunk):
                    self._check_frame(frame)
            check_stats(decoder.stats)
        driver = copy.deepcopy(template)
        recv_ns = self._recv_ns
        for chunk in chunks_of(body, data[1]):
            recv_ns += 1_000_000 + 13 * len(chunk)
            for scan in driver._handle(chunk, recv_ns):
                check_scan(scan)
        check_stats(driver.stats)


def _check_measurements(frame: Any) -> None:
    import numpy as np

    from drivers.rplidar import Measurements

    if isinstance(frame, Measurements):
        n = len(frame)
        check(
            frame.start.shape == frame.quality.shape == frame.angle_deg.shape == (n,)
            and frame.distance_mm.shape == (n,),
            "measurement arrays of unequal lengths",
        )
        check(bool(np.all(np.isfinite(frame.angle_deg))), "non-finite angle")
        check(
            bool(np.all((frame.angle_deg >= 0) & (frame.angle_deg < 360))), "angle not in [0, 360)"
        )
        check(
            bool(np.all(np.isfinite(frame.distance_mm) & (frame.distance_mm >= 0))), "bad distance"
        )


def _check_points(frame: Any) -> None:
    import numpy as np

    n = len(frame)
    check(
        frame.angle_deg.shape == frame.distance_mm.shape == frame.intensity.shape == (n,),
        "point arrays of unequal lengths",
    )
    check(bool(np.all(np.isfinite(frame.angle_deg))), "non-finite angle")
    check(bool(np.all(np.isfinite(frame.distance_mm) & (frame.distance_mm >= 0))), "bad distance")
    check(bool(np.all(np.isfinite(frame.speed_deg_s))), "non-finite speed")


def _check_scip(frame: Any) -> None:
    import numpy as np

    from drivers.hokuyo import ScipScan

    if isinstance(frame, ScipScan):
        n = frame.ranges_mm.shape[0]
        check(frame.good.shape == (n,), "good mask of the wrong length")
        check(bool(np.all(frame.ranges_mm >= 0)), "negative range")
        check(frame.cluster >= 1 and frame.start_step >= 0, "bad step layout")


_SCRATCH: list[Path] = []


def _tmp() -> Path:
    """This process's scratch folder (captures, the file a CARMEN or map input is written to).

    It is made under $TMPDIR, which `run_surface` points at its own temporary folder for the
    workers it starts (libFuzzer ends them with exit(), past Python's clean-up); in a process
    of ours (the tests) it is removed at exit.
    """
    if not _SCRATCH:
        _SCRATCH.append(Path(tempfile.mkdtemp(prefix="lidarloc-fuzz-")))
        atexit.register(shutil.rmtree, _SCRATCH[0], ignore_errors=True)
    return _SCRATCH[0]


_RECORDINGS: dict[str, list[Recording]] = {}


def recordings(surface: str) -> list[Recording]:
    if surface not in _RECORDINGS:
        if surface == "rplidar":
            recs = [
                record("rplidar", _tmp(), scan_mode=m) for m in ("standard", "express", "dense")
            ]
        elif surface == "ld06":
            recs = [record("ld06", _tmp())]
        else:
            recs = [record("hokuyo", _tmp())]
        _RECORDINGS[surface] = recs
    return _RECORDINGS[surface]


def _stream_seeds(surface: str) -> list[bytes]:
    """Each recording's stream (descriptor first for the RPLIDAR), a few read sizes."""
    from drivers.capture import RX

    seeds = []
    for i, rec in enumerate(recordings(surface)):
        # the last RX of the dialogue holds the scan descriptor / acknowledgement
        head = rec.dialogue[-1][1] if rec.dialogue and rec.dialogue[-1][0] == RX else b""
        for sizes in (0, 0x23, 0x51):
            seeds.append(bytes((i, sizes)) + head + rec.stream[:3000])
    if surface == "rplidar":  # the single responses of the start-up dialogue
        replies = b"".join(d for direction, d in recordings(surface)[0].dialogue if direction == RX)
        seeds.append(bytes((0, 0)) + replies[:600])
    return seeds


def make_rplidar() -> Target:
    from drivers.rplidar import RplidarDecoder

    return StreamTarget(recordings("rplidar"), RplidarDecoder, _check_measurements)


def make_ld06() -> Target:
    from drivers.ld06 import Ld06Decoder

    return StreamTarget(recordings("ld06"), Ld06Decoder, _check_points, raw_every=2)


def make_scip() -> Target:
    from drivers.hokuyo import ScipDecoder

    return StreamTarget(recordings("scip"), ScipDecoder, _check_scip)


# -- CARMEN logs ---------------------------------------------------------------------------------


def make_carmen() -> Target:
    """The input is a log file: read its laser offset, then every reading (two parse settings)."""
    import numpy as np

    from drivers.carmen import LogError, iter_log, read_laser_offset

    folder = Path(tempfile.mkdtemp(prefix="carmen-", dir=_tmp()))
    path = folder / "input.clf"

    def target(data: bytes) -> None:
        path.write_bytes(data)
        sweep_s, interlace = (0.0, 1) if not data or data[-1] & 1 else (-0.013, 2)
        try:
            read_laser_offset(path)
            for log_scan in iter_log(path, sweep_s=sweep_s, interlace=interlace):
                scan = log_scan.scan
                n = len(scan)
                check(
                    scan.angles_rad.shape == scan.ranges_m.shape == scan.valid.shape == (n,),
                    "log scan arrays of unequal lengths",
                )
                check(bool(np.all(np.isfinite(scan.angles_rad))), "non-finite log angle")
                ranges = scan.ranges_m[scan.valid]
                check(bool(np.all(np.isfinite(ranges))), "non-finite valid log range")
                if scan.time_offsets_s is not None:
                    check(bool(np.all(np.isfinite(scan.time_offsets_s))), "non-finite beam time")
        except LogError:
            pass  # the documented error: a malformed line, named with its number

    return target


def _carmen_seeds() -> list[bytes]:
    beams = " ".join(f"{1.0 + 0.01 * i:.2f}" for i in range(181))
    return [
        (
            "# laser offset 0.1 0.0 0.0\n"
            "PARAM robot_frontlaser_offset 0.1\n"
            f"FLASER 181 {beams} 1.0 2.0 0.5 1.0 2.0 0.5 1000.5 host 0.1\n"
        ).encode(),
        (
            "ROBOTLASER1 0 -1.5708 3.1416 0.0175 81.9 0.01 0 181 "
            f"{beams} 0 0.0 0.0 0.0 1.0 2.0 0.5 0.0 0.0 0.0 0.0 0.0 1000.5 host 0.1\n"
        ).encode(),
        (
            f"FLASER 3 1.0 2.0 3.0 0 0 0 0 0 0 5.0 h 5.0\nFLASER 181 {beams} 1 2 3 1 2 3 6 h 6\n"
        ).encode(),
    ]


# -- configuration -------------------------------------------------------------------------------


def make_config() -> Target:
    """TOML → Config; a Config must print back (`to_toml`) to TOML that loads to the same."""
    from daemon.config import ConfigError, parse_config, to_toml

    def target(data: bytes) -> None:
        try:
            config = parse_config(data, "<fuzz>")
        except ConfigError:
            return  # the documented error: one line naming the problem
        text = to_toml(config)
        try:
            again = parse_config(text, "<to_toml>")
        except ConfigError as exc:
            raise FuzzFinding(f"to_toml printed a config that does not load: {exc}") from None
        check(again == config, "to_toml did not round-trip")

    return target


def _config_seeds() -> list[bytes]:
    seeds = [
        b'[robot]\nid = "r1"\n[lidar]\nmodel = "rplidar"\nport = "/dev/ttyUSB0"\nbaud = 115200\n',
        b'[zenoh]\nmode = "client"\nconnect = ["tcp/127.0.0.1:7447"]\n[log]\nlevel = "debug"\n',
        b'[odometry]\nsource = "zenoh"\nkey = "robots/{robot}/base/odom"\nstale_s = 0.5\n',
        b'[lidar]\nmodel = "sim"\n[sim]\nodometry = true\nodometry_rate_hz = 50.0\n',
    ]
    deploy = ROOT / "deploy" / "lidarloc.toml"
    if deploy.is_file():
        seeds.append(deploy.read_bytes())
    return seeds


# -- Zenoh payloads ------------------------------------------------------------------------------

_ENCODINGS = ("application/json", "application/msgpack", "", "zenoh/bytes", "text/plain")


def _finite_numbers(obj: Any) -> bool:
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, (list, tuple)):
        return all(_finite_numbers(v) for v in obj)
    if isinstance(obj, dict):
        return all(_finite_numbers(v) for v in obj.values())
    return True


def _payload_target(decode: Callable[[Any, bytes, str], Any]) -> Target:
    import msgspec

    from protocol.codec import Codec, CodecError

    codec = Codec()

    def target(data: bytes) -> None:
        if not data:
            return
        encoding = _ENCODINGS[data[0] % len(_ENCODINGS)]
        try:
            message = decode(codec, data[1:], encoding)
        except CodecError:
            return  # the documented error: one error reply (set_pose) or one counted drop
        check(_finite_numbers(msgspec.to_builtins(message)), f"non-finite number in {message}")

    return target


def make_set_pose() -> Target:
    return _payload_target(
        lambda codec, data, enc: codec.decode_set_pose(data, enc or "application/json")
    )


def make_odometry() -> Target:
    return _payload_target(lambda codec, data, enc: codec.decode_odometry(data, enc))


def _payload_seeds(kind: str) -> list[bytes]:
    import msgspec

    if kind == "set_pose":
        objs: list[dict[str, Any]] = [
            {"x": 1.0, "y": 2.0, "theta": 0.5},
            {"kind": "set_pose", "schema": 1, "x": 1, "y": 2, "theta": 3, "covariance": [0.1] * 9},
        ]
    else:
        objs = [
            {"stamp_ns": 1700000000000000000, "x": 1.0, "y": 2.0, "theta": 0.5},
            {
                "stamp_ns": 1,
                "x": 0,
                "y": 0,
                "theta": 0,
                "vx": 0.2,
                "wz": 0.1,
                "covariance": [0.0] * 36,
            },
        ]
    seeds = []
    for obj in objs:
        seeds.append(b"\x00" + msgspec.json.encode(obj))
        seeds.append(b"\x01" + msgspec.msgpack.encode(obj))
        seeds.append(b"\x02" + msgspec.json.encode(obj))
    return seeds


# -- map files -----------------------------------------------------------------------------------


def _maps_available() -> bool:
    try:
        spec = importlib.util.find_spec("maps")
    except (ImportError, ValueError):
        return False
    if spec is None:
        return False
    module = importlib.import_module("maps")
    return hasattr(module, "load_map")


def _map_parts(data: bytes) -> tuple[bytes, bytes, bytes]:
    """Bytes 0–1 and 2–3 (little-endian) are the lengths of map.yaml and map.pgm in the rest;
    what follows them is map.vectors.npz."""
    yaml_len, pgm_len = int.from_bytes(data[0:2], "little"), int.from_bytes(data[2:4], "little")
    body = data[4:]
    return body[:yaml_len], body[yaml_len : yaml_len + pgm_len], body[yaml_len + pgm_len :]


def make_map() -> Target:
    """A map folder: its YAML, image and vector layer from one input; what loads is finite."""
    import numpy as np

    maps: Any = importlib.import_module("maps")  # another engineer's package, maybe not there yet
    error = getattr(maps, "MapError", ValueError)
    folder = Path(tempfile.mkdtemp(prefix="map-", dir=_tmp()))

    def target(data: bytes) -> None:
        if len(data) < 4:
            return
        for name, part in zip(
            ("map.yaml", "map.pgm", "map.vectors.npz"), _map_parts(data), strict=True
        ):
            (folder / name).write_bytes(part)
        try:
            loaded = maps.load_map(folder)
        except error:
            return  # the documented error: one readable line naming the file
        grid = loaded.grid
        check(grid.cells.ndim == 2, "grid cells not 2-D")
        check(math.isfinite(grid.resolution_m) and grid.resolution_m > 0, "bad resolution")
        check(all(math.isfinite(v) for v in grid.origin), "non-finite origin")
        for name in ("lines", "line_cov", "corners", "corner_cov", "keyframes"):
            values = np.asarray(getattr(loaded, name), dtype=np.float64)
            check(bool(np.all(np.isfinite(values))), f"non-finite {name} in a loaded map")

    return target


def _map_seeds() -> list[bytes]:
    """A lidarloc map (grid and vectors) written by `maps.save_map`, and a plain map_server one."""
    import numpy as np

    maps: Any = importlib.import_module("maps")
    model: Any = importlib.import_module("estimator.mapping.model")
    cells = np.full((40, 50), model.UNKNOWN, dtype=np.int8)
    cells[5:35, 5:45] = model.FREE
    cells[5, 5:45] = cells[34, 5:45] = cells[5:35, 5] = cells[5:35, 44] = model.OCCUPIED
    lines = np.array([(0.0, 0.0, 2.0, 0.0), (2.0, 0.0, 2.0, 1.5)])
    the_map = model.Map(
        grid=model.OccupancyGrid(cells, 0.05, (-0.25, -0.25, 0.0)),
        lines=lines,
        line_cov=np.tile(np.diag([1e-4, 1e-5]), (2, 1, 1)),
        corners=np.array([(2.0, 0.0, math.pi / 2)]),
        corner_cov=np.eye(2)[None] * 1e-4,
    )
    folder = Path(tempfile.mkdtemp(prefix="map-seed-", dir=_tmp()))
    maps.save_map(folder, the_map)
    parts = [
        (folder / n).read_bytes() if (folder / n).exists() else b""
        for n in ("map.yaml", "map.pgm", "map.vectors.npz")
    ]
    seeds = []
    for yaml, pgm, npz in (parts, (parts[0].split(b"lidarloc_vectors")[0], parts[1], b"")):
        seeds.append(len(yaml).to_bytes(2, "little") + len(pgm).to_bytes(2, "little"))
        seeds[-1] += yaml + pgm + npz
    return seeds


SURFACES: dict[str, Surface] = {
    s.name: s
    for s in (
        Surface(
            "rplidar",
            ("drivers.rplidar", "drivers.framing", "drivers.rplidar_driver", "drivers.assembly"),
            "none",
            4096,
            make_rplidar,
            lambda: _stream_seeds("rplidar"),
        ),
        Surface(
            "ld06",
            ("drivers.ld06", "drivers.framing", "drivers.ld06_driver", "drivers.assembly"),
            "none",
            2400,  # one revolution and a half: the cost per input grows with its length
            make_ld06,
            lambda: _stream_seeds("ld06"),
        ),
        Surface(
            "scip",
            ("drivers.hokuyo", "drivers.hokuyo_driver"),
            "none",
            4096,
            make_scip,
            lambda: _stream_seeds("scip"),
        ),
        Surface("carmen", ("drivers.carmen",), "LogError", 8192, make_carmen, _carmen_seeds),
        Surface("config", ("daemon.config",), "ConfigError", 4096, make_config, _config_seeds),
        Surface(
            "set_pose",
            ("protocol.codec", "protocol.messages"),
            "CodecError",
            2048,
            make_set_pose,
            lambda: _payload_seeds("set_pose"),
        ),
        Surface(
            "odometry",
            ("protocol.codec", "protocol.messages"),
            "CodecError",
            2048,
            make_odometry,
            lambda: _payload_seeds("odometry"),
        ),
        Surface("map", ("maps",), "MapError", 16384, make_map, _map_seeds, _maps_available),
    )
}


# -- the worker: one surface under atheris --------------------------------------------------------


def _instrumented_target(surface: Surface) -> Target:
    """Import the surface's modules under atheris' instrumentation, then build its target."""
    import atheris  # type: ignore[import-untyped]  # no stubs

    stale = [m for m in surface.modules if m in sys.modules]
    if stale:  # imported before instrumentation: the fuzzer would be blind in them
        print(f"warning: {', '.join(stale)} imported before instrumentation", file=sys.stderr)
    # only the surface's own modules: instrumenting the rest (the device clock, stats, numpy
    # glue) would slow every input and guide the search by code that is not the surface's
    with atheris.instrument_imports(include=list(surface.modules)):
        for module in surface.modules:
            importlib.import_module(module)
    return surface.make()


class _Stats:
    """Per-input bookkeeping the parent reads back: executions, slowest input."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.inputs = 0
        self.slowest_s = 0.0
        self._written_at = 0

    def timed(self, target: Target) -> Target:
        def one(data: bytes) -> None:
            start = time.perf_counter()
            try:
                target(data)
            finally:
                elapsed = time.perf_counter() - start
                self.inputs += 1
                if elapsed > self.slowest_s:
                    self.slowest_s = elapsed
                if elapsed > self.slowest_s * 0.99 or self.inputs - self._written_at >= 2000:
                    self.write()

        return one

    def write(self) -> None:
        self._written_at = self.inputs
        self.path.write_text(json.dumps({"inputs": self.inputs, "slowest_s": self.slowest_s}))


def tolerating(target: Target, names: list[str]) -> Target:
    """`target` with the named exceptions (`zlib.error`, `KeyError`) treated as documented:
    a known bug, reported and not fixed yet, must not stop the search for the next one."""
    if not names:
        return target
    wanted = set(names)

    def one(data: bytes) -> None:
        try:
            target(data)
        except Exception as exc:
            kind = type(exc)
            if kind.__name__ in wanted or f"{kind.__module__}.{kind.__name__}" in wanted:
                return
            raise

    return one


def worker(args: argparse.Namespace) -> int:
    import atheris

    surface = SURFACES[args.worker]
    target = _instrumented_target(surface)
    stats = _Stats(Path(args.stats))
    argv = [
        sys.argv[0],
        f"-runs={args.inputs}",
        f"-timeout={args.timeout_s}",
        f"-max_len={surface.max_len}",
        f"-seed={args.seed}",
        f"-artifact_prefix={str(args.artifacts).rstrip('/')}/",
        "-print_final_stats=1",
        *args.dirs,
    ]
    atheris.Setup(argv, stats.timed(tolerating(target, args.tolerate)))
    atheris.Fuzz()  # exits the process: at the end of the runs, or at a crash or hang
    return 0


# -- coverage replay ----------------------------------------------------------------------------


def replay(args: argparse.Namespace) -> int:
    """Run every input of `args.dirs` through the surface under coverage.py; print JSON."""
    import coverage

    surface = SURFACES[args.replay]
    # The files from the module names, without importing them (find_spec would import the
    # parent package, and a package's __init__ its modules, before coverage starts).
    files = []
    for module in surface.modules:
        base = ROOT.joinpath(*module.split("."))
        if base.is_dir():
            files += [str(p) for p in sorted(base.rglob("*.py"))]
        elif base.with_suffix(".py").is_file():
            files.append(str(base.with_suffix(".py")))
    cov = coverage.Coverage(include=files, branch=False, data_file=None)
    cov.start()
    for module in surface.modules:
        importlib.import_module(module)
    target = surface.make()
    errors = 0
    inputs = 0
    for folder in args.dirs:
        for path in sorted(Path(folder).glob("*")):
            if path.is_file():
                inputs += 1
                try:
                    target(path.read_bytes())
                except Exception:
                    errors += 1
    cov.stop()
    per_module: dict[str, dict[str, int]] = {}
    total_run = total_statements = 0
    for file in sorted(set(files)):
        _, statements, _, missing, _ = cov.analysis2(file)
        run_lines = len(statements) - len(missing)
        per_module[str(Path(file).relative_to(ROOT))] = {
            "statements": len(statements),
            "covered": run_lines,
        }
        total_run += run_lines
        total_statements += len(statements)
    print(
        json.dumps(
            {
                "inputs": inputs,
                "errors": errors,
                "line_coverage": round(100.0 * total_run / max(total_statements, 1), 1),
                "modules": per_module,
            }
        )
    )
    return 0


# -- the benchmark --------------------------------------------------------------------------------


@dataclass
class FuzzResult:
    surface: str
    inputs: int
    elapsed_s: float
    crashes: list[str]
    hangs: list[str]
    corpus: int
    edges: int
    slowest_ms: float
    coverage: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        return {
            "surface": self.surface,
            "inputs": self.inputs,
            "elapsed_s": round(self.elapsed_s, 1),
            "inputs_per_s": round(self.inputs / max(self.elapsed_s, 1e-9)),
            "crashes": len(self.crashes),
            "hangs": len(self.hangs),
            "artifacts": self.crashes + self.hangs,
            "corpus_kept": self.corpus,
            "libfuzzer_edges": self.edges,
            "slowest_input_ms": round(self.slowest_ms, 1),
            "line_coverage_pct": self.coverage.get("line_coverage"),
            "modules": self.coverage.get("modules", {}),
        }


def run_surface(
    name: str,
    inputs: int,
    *,
    timeout_s: int = 10,
    seed: int = 1,
    artifacts: Path,
    regression_dir: Path | None = CORPUS_DIR,
    keep_corpus: Path | None = None,
    segment: int = 25_000,
    tolerate: tuple[str, ...] = (),
) -> FuzzResult:
    """Fuzz one surface in a subprocess for `inputs` executions; replay its corpus for coverage."""
    surface = SURFACES[name]
    with tempfile.TemporaryDirectory(prefix=f"lidarloc-fuzz-{name}-") as tmp_name:
        tmp = Path(tmp_name)
        grown, seeds_dir = tmp / "corpus", tmp / "seeds"
        grown.mkdir()
        seeds_dir.mkdir()
        for i, data in enumerate(surface.seeds()):
            (seeds_dir / f"seed-{i:03d}").write_bytes(data)
        dirs = [grown, seeds_dir]
        if regression_dir is not None and (regression_dir / name).is_dir():
            dirs.append(regression_dir / name)
        artifacts.mkdir(parents=True, exist_ok=True)
        before = set(artifacts.iterdir())
        crashes: list[str] = []
        hangs: list[str] = []
        scratch = tmp / "scratch"
        scratch.mkdir()
        env = {**os.environ, "TMPDIR": str(scratch)}  # the workers' scratch goes with `tmp`
        executed, edges, slowest_s, elapsed_s = 0, 0, 0.0, 0.0
        k = 0
        # In segments, each a fresh worker resuming from the corpus grown so far: libFuzzer's
        # own memory grows with every execution (about 25 kB each here, while the same corpus
        # replayed uninstrumented stays flat), and one long run ends in its 2 GB limit.
        while executed < inputs and not crashes and not hangs:
            runs = min(segment, inputs - executed)
            stats_path = tmp / f"stats-{k}.json"
            command = [sys.executable, "-m", "daemon.benchmarks.fuzz_bench", "--worker", name]
            command += [f"--inputs={runs}", f"--timeout-s={timeout_s}", f"--seed={seed + k}"]
            command += [f"--artifacts={artifacts}", f"--stats={stats_path}"]
            command += [f"--tolerate={name}" for name in tolerate] + [*map(str, dirs)]
            started = time.monotonic()
            proc = subprocess.run(
                command, cwd=ROOT, capture_output=True, text=True, errors="replace", env=env
            )
            elapsed_s += time.monotonic() - started
            log = proc.stderr
            (tmp / "worker.log").write_text(log)
            new = sorted(set(artifacts.iterdir()) - before)
            crashes = [str(p) for p in new if not p.name.startswith(("timeout-", "slow-"))]
            crashes = [c for c in crashes if not c.endswith("-worker.log")]
            hangs = [str(p) for p in new if p.name.startswith("timeout-")]
            if proc.returncode != 0 and not crashes and not hangs:
                crashes.append(f"worker exit {proc.returncode}: {log[-1500:]}")
            if crashes or hangs:
                shutil.copy(tmp / "worker.log", artifacts / f"{name}-worker.log")
            # "Done N runs" at the end of the runs; at a crash, the final stats' count
            done = re.findall(r"Done (\d+) runs in|number_of_executed_units: (\d+)", log)
            done = [a or b for a, b in done]
            cov = re.findall(r"cov: (\d+)", log)
            edges = max([edges, *map(int, cov)])
            stats = json.loads(stats_path.read_text()) if stats_path.is_file() else {}
            executed += int(done[-1]) if done else int(stats.get("inputs", 0))
            slowest_s = max(slowest_s, float(stats.get("slowest_s", 0.0)))
            k += 1
        if keep_corpus is not None:
            shutil.copytree(grown, keep_corpus / name, dirs_exist_ok=True)
        replay_cmd = [sys.executable, "-m", "daemon.benchmarks.fuzz_bench", "--replay", name]
        replay_proc = subprocess.run(
            [*replay_cmd, *map(str, dirs)], cwd=ROOT, capture_output=True, text=True, env=env
        )
        try:
            coverage = json.loads(replay_proc.stdout.strip().splitlines()[-1])
        except (IndexError, json.JSONDecodeError):
            coverage = {"error": replay_proc.stderr[-1500:]}
            print(f"fuzz {name}: the coverage replay failed:\n{coverage['error']}", file=sys.stderr)
        corpus = sum(1 for p in grown.iterdir() if p.is_file())
    return FuzzResult(
        surface=name,
        inputs=executed,
        elapsed_s=elapsed_s,
        crashes=crashes,
        hangs=hangs,
        corpus=corpus,
        edges=edges,
        slowest_ms=1000.0 * slowest_s,
        coverage=coverage,
    )


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="lidarloc bench fuzz", description=__doc__.splitlines()[0]
    )
    parser.add_argument(
        "--surface",
        action="append",
        choices=sorted(SURFACES),
        help="a surface to fuzz (repeatable; default: every available one)",
    )
    parser.add_argument("--inputs", type=int, default=DEFAULT_INPUTS, help="executions per surface")
    parser.add_argument(
        "--timeout-s", type=int, default=10, help="one input running longer is a hang"
    )
    parser.add_argument("--seed", type=int, default=1, help="libFuzzer's random seed")
    parser.add_argument(
        "--artifacts",
        type=Path,
        default=Path(tempfile.gettempdir()) / "lidarloc-fuzz-artifacts",
        help="where crashing and hanging inputs are written",
    )
    parser.add_argument(
        "--keep-corpus", type=Path, default=None, help="copy each grown corpus into this folder"
    )
    parser.add_argument(
        "--tolerate",
        action="append",
        default=[],
        metavar="EXCEPTION",
        help="treat this exception (e.g. zlib.error) as documented: a known, reported bug",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    # internal: the per-surface subprocesses
    parser.add_argument("--worker", choices=sorted(SURFACES), help=argparse.SUPPRESS)
    parser.add_argument("--replay", choices=sorted(SURFACES), help=argparse.SUPPRESS)
    parser.add_argument("--stats", default="", help=argparse.SUPPRESS)
    parser.add_argument("dirs", nargs="*", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        return worker(args)
    if args.replay:
        return replay(args)
    if args.inputs < 1 or args.timeout_s < 1:
        parser.error("need --inputs ≥ 1 and --timeout-s ≥ 1")
    try:
        importlib.import_module("atheris")
    except ImportError:
        print("lidarloc bench fuzz: needs atheris (pip install 'lidarloc[fuzz]')", file=sys.stderr)
        return 78
    names = args.surface or [n for n, s in SURFACES.items() if s.available()]
    for name in names:
        if not SURFACES[name].available():
            print(f"lidarloc bench fuzz: surface {name} is not available yet", file=sys.stderr)
            return 2
    results = []
    for name in names:
        result = run_surface(
            name,
            args.inputs,
            timeout_s=args.timeout_s,
            seed=args.seed,
            artifacts=args.artifacts,
            keep_corpus=args.keep_corpus,
            tolerate=tuple(args.tolerate),
        )
        results.append(result)
        if not args.json:
            r = result.as_dict()
            print(
                f"fuzz {name:<9} {r['inputs']:>8} inputs in {r['elapsed_s']:>6} s "
                f"({r['inputs_per_s']}/s): {r['crashes']} crashes, {r['hangs']} hangs; "
                f"slowest input {r['slowest_input_ms']} ms; corpus {r['corpus_kept']}, "
                f"{r['libfuzzer_edges']} edges; line coverage {r['line_coverage_pct']} % of "
                + ", ".join(
                    f"{Path(m).name} {v['covered']}/{v['statements']}"
                    for m, v in r["modules"].items()
                ),
                flush=True,
            )
            for artifact in r["artifacts"]:
                print(f"  found: {artifact}")
    if args.json:
        print(json.dumps([r.as_dict() for r in results]))
    bad = sum(len(r.crashes) + len(r.hangs) for r in results)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
