"""A fake device that streams a simulator's revolutions at the real (or a scaled) rate."""

from __future__ import annotations

import dataclasses
import os
import time
from collections import deque

import numpy as np

from drivers.fake.pty import Faults, PtyDevice
from drivers.sim import SENSORS, SimScan, Simulator, default_trajectory, default_warehouse
from estimator.scan import FloatArray

LOOKAHEAD_S = 0.03  # render this far ahead of the wall clock (sim rendering takes ~1 ms)
LAG_RELEASE_WAIT_S = 1.0  # the longest a lag's backlog waits for a reader to make room


def default_simulator(model: str, *, seed: int = 0, rate_hz: float | None = None) -> Simulator:
    """The default warehouse and trajectory seen by `model`'s sensor (optionally re-rated)."""
    sensor = SENSORS[model]
    if rate_hz is not None:
        sensor = dataclasses.replace(sensor, rate_hz=rate_hz)
    return Simulator(default_warehouse(seed), default_trajectory(), sensor, seed=seed)


def device_angles_deg(scan: SimScan, *, clockwise: bool) -> FloatArray:
    """A scan's laser-frame angles as the device reports them, degrees in [0, 360)."""
    deg = np.rad2deg(scan.angles_rad)
    return np.mod(-deg if clockwise else deg, 360.0)


def ranges_mm(scan: SimScan) -> FloatArray:
    """Measured ranges in mm, 0 where there is no return."""
    return np.where(scan.valid, scan.ranges_m * 1000.0, 0.0)


class SimDevice(PtyDevice):
    """Streams revolutions from `simulator` while `streaming`; subclasses encode them.

    Args:
        simulator: the world, trajectory and sensor; public so tests can read the truth.
        time_scale: device time runs this many times faster than wall time (tests use > 1).
        history: how many streamed `SimScan`s to keep in `history` (truth for tests).
        baud: the line speed whose byte time delays each chunk after its last sample, as on a
            real UART (0: none, a USB device).
        clock_ppm: the device's crystal error: its ms clock (`device_ms`) runs this many
            millionths fast against the wall clock.
        clock_start_ms: the device clock's reading at power-on (the first stream start).
        link, faults: as `PtyDevice`.
    """

    def __init__(
        self,
        simulator: Simulator,
        *,
        time_scale: float = 1.0,
        history: int = 64,
        baud: int = 0,
        clock_ppm: float = 0.0,
        clock_start_ms: float = 0.0,
        link: str | os.PathLike[str] | None = None,
        faults: Faults | None = None,
    ) -> None:
        if time_scale <= 0 or baud < 0:
            raise ValueError("time_scale must be positive and baud not negative")
        super().__init__(link=link, faults=faults)
        self.simulator = simulator
        self.time_scale = time_scale
        self.baud = baud
        self.clock_ppm = clock_ppm
        self.clock_start_ms = clock_start_ms
        self._power_on_s: float | None = None  # wall time the device clock started
        self._lag_s = 0.0
        self._lag_until = 0.0
        # how late each write left against its freshest chunk's due time (the fake's own
        # delivery delay: a thread in a busy process is late too); truth for tests
        self.lateness_s: deque[float] = deque(maxlen=4096)
        self.history: deque[SimScan] = deque(maxlen=history)
        self.streaming = False
        self._queue: deque[tuple[float, bytes]] = deque()
        self._next_index = 0
        self._t0 = 0.0  # wall (monotonic) time of sim time `_sim0`
        self._sim0 = 0.0

    def streamed(self) -> list[SimScan]:
        """A snapshot of `history` (safe while the device thread appends to it)."""
        with self._lock:
            return list(self.history)

    def wall_time(self, sim_s: float) -> float:
        return self._t0 + (sim_s - self._sim0) / self.time_scale

    def device_ms(self, sim_s: float) -> float:
        """The device's own ms clock at sim time `sim_s` (counting from power-on, unwrapped)."""
        power_on_s = self._t0 if self._power_on_s is None else self._power_on_s
        elapsed_ms = (self.wall_time(sim_s) - power_on_s) * 1000.0
        return self.clock_start_ms + elapsed_ms * (1.0 + self.clock_ppm * 1e-6)

    def wire_s(self, n_bytes: int) -> float:
        """How long `n_bytes` take on the line (0 for a USB device)."""
        return n_bytes * 10.0 / self.baud if self.baud else 0.0

    def lag(self, seconds: float, duration_s: float) -> None:
        """For the next `duration_s`, deliver everything `seconds` late (a USB hub or host
        controller sitting on the data, a busy host), then the backlog at once, none lost;
        unlike `stall`, which loses the data. Reads in the meantime get stale bytes."""
        with self._lock:
            self._lag_s = seconds
            self._lag_until = time.monotonic() + duration_s

    def start_stream(self, now_s: float) -> None:
        """Start sending revolutions from the next index, the first one starting now."""
        if self._power_on_s is None:
            self._power_on_s = now_s
        self.streaming = True
        self._queue.clear()
        self._sim0 = self.simulator.start_s(self._next_index)
        self._t0 = now_s

    def stop_stream(self) -> None:
        self.streaming = False
        self._queue.clear()

    def render(self, scan: SimScan) -> list[tuple[float, bytes]]:
        """Encode one revolution as (sim time when due, bytes) chunks, in order."""
        raise NotImplementedError

    def poll(self, now_s: float) -> float | None:
        if not self.streaming:
            return None
        for _ in range(10_000):  # bounded: a render may legitimately yield nothing
            if not self.streaming or (self._queue and self._queue[-1][0] >= now_s + LOOKAHEAD_S):
                break
            scan = self.simulator.scan(self._next_index)
            self._next_index += 1
            self.history.append(scan)
            for sim_due, data in self.render(scan):
                self._queue.append((self.wall_time(sim_due), data))
        lag_s = self._lag_s if now_s < self._lag_until else 0.0
        released = lag_s == 0.0 and self._lag_s > 0.0
        if released:
            self._lag_s = 0.0
        due: list[bytes] = []
        last_due_s = 0.0
        while self._queue and self._queue[0][0] + lag_s <= now_s:
            last_due_s, data = self._queue.popleft()
            due.append(data)
        if due:
            self.lateness_s.append(now_s - last_due_s)
            # a lag's backlog goes out in one write, as the hub releases it, all of it
            self.send(b"".join(due), lossless=released, wait_s=LAG_RELEASE_WAIT_S)
        return self._queue[0][0] + lag_s if self._queue else None

    def on_unplug(self) -> None:
        self.stop_stream()
        self._power_on_s = None  # power is gone: the device clock starts again


class SampleGrouper:
    """Cuts a continuous sample stream into fixed-size groups (capsules, packets), carrying
    the remainder of one revolution into the next."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._carry: tuple[FloatArray, FloatArray, FloatArray] | None = None

    def reset(self) -> None:
        self._carry = None

    def push(
        self, angle_deg: FloatArray, dist_mm: FloatArray, t_s: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return (k, size) arrays of angles, distances and sample times of complete groups."""
        if self._carry is not None:
            angle_deg = np.concatenate([self._carry[0], angle_deg])
            dist_mm = np.concatenate([self._carry[1], dist_mm])
            t_s = np.concatenate([self._carry[2], t_s])
        k = angle_deg.shape[0] // self.size
        cut = k * self.size
        self._carry = (angle_deg[cut:], dist_mm[cut:], t_s[cut:])
        shape = (k, self.size)
        return (
            angle_deg[:cut].reshape(shape),
            dist_mm[:cut].reshape(shape),
            t_s[:cut].reshape(shape),
        )
