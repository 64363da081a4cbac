"""A fake device that streams a simulator's revolutions at the real (or a scaled) rate."""

from __future__ import annotations

import dataclasses
import os
from collections import deque

import numpy as np

from drivers.fake.pty import Faults, PtyDevice
from drivers.sim import SENSORS, SimScan, Simulator, default_trajectory, default_warehouse
from estimator.scan import FloatArray

LOOKAHEAD_S = 0.03  # render this far ahead of the wall clock (sim rendering takes ~1 ms)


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
        link, faults: as `PtyDevice`.
    """

    def __init__(
        self,
        simulator: Simulator,
        *,
        time_scale: float = 1.0,
        history: int = 64,
        link: str | os.PathLike[str] | None = None,
        faults: Faults | None = None,
    ) -> None:
        if time_scale <= 0:
            raise ValueError("time_scale must be positive")
        super().__init__(link=link, faults=faults)
        self.simulator = simulator
        self.time_scale = time_scale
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

    def start_stream(self, now_s: float) -> None:
        """Start sending revolutions from the next index, the first one starting now."""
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
        while self._queue and self._queue[0][0] <= now_s:
            self.send(self._queue.popleft()[1])
        return self._queue[0][0] if self._queue else None

    def on_unplug(self) -> None:
        self.stop_stream()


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
