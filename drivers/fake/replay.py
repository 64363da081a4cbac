"""Replay a capture through a pty, gpsfake-style: the client sees the recorded device bytes.

The replay waits for the client to open the port, then sends the recorded device → host bytes
in order. Where the capture shows the host writing (a command), the replay waits until the
client has written at least as many bytes as the capture had by then (up to `gate_timeout_s`),
so a driver's start-up dialogue (STOP, flush, GET_INFO…) lines up with the recorded answers.
Pacing: `pace=True` keeps the recorded gaps (scaled by `speed`); False sends as fast as the
client reads, without losing a byte.
"""

from __future__ import annotations

import os
import time

from drivers.capture import TX, Capture
from drivers.fake.pty import Faults, PtyDevice


class ReplayDevice(PtyDevice):
    """Args:
    capture: what to replay (see `drivers.capture.read_capture`).
    pace: keep the recorded timing (else as fast as possible).
    speed: with `pace`, play this many times faster than recorded.
    gate_timeout_s: the longest to wait for the client's next command.
    link, faults: as `PtyDevice`.
    """

    def __init__(
        self,
        capture: Capture,
        *,
        pace: bool = True,
        speed: float = 1.0,
        gate_timeout_s: float = 2.0,
        link: str | os.PathLike[str] | None = None,
        faults: Faults | None = None,
    ) -> None:
        if speed <= 0:
            raise ValueError("speed must be positive")
        super().__init__(link=link, faults=faults)
        self.capture = capture
        self.pace = pace
        self.speed = speed
        self.gate_timeout_s = gate_timeout_s
        self._cursor = 0
        self._playing = False
        self._tx_needed = 0  # bytes the client must have written before the next record
        self._tx_seen = 0
        self._ref_wall = 0.0  # wall time matching the capture time _ref_ns
        self._ref_ns = 0
        self._gate_since = 0.0
        self._gated = False  # waiting for the client's bytes of the current TX record

    @property
    def finished(self) -> bool:
        return self._cursor >= len(self.capture.records)

    def on_open(self) -> None:
        self._playing = True
        self._cursor = 0
        self._tx_needed = self._tx_seen = 0
        self._gated = False
        now = time.monotonic()
        self._ref_wall, self._gate_since = now, now
        records = self.capture.records
        self._ref_ns = records[0].t_ns if records else 0

    def on_data(self, data: bytes) -> None:
        self._tx_seen += len(data)

    def poll(self, now_s: float) -> float | None:
        if not self._playing:
            return None
        records = self.capture.records
        while self._cursor < len(records):
            rec = records[self._cursor]
            if rec.direction == TX:
                if not self._gated:
                    self._gated = True
                    self._tx_needed += len(rec.data)
                    self._gate_since = now_s
                if (
                    self._tx_seen < self._tx_needed
                    and now_s - self._gate_since < self.gate_timeout_s
                ):
                    return now_s + 0.005
                # the command came (or never will): recorded time restarts from it
                self._gated = False
                self._tx_seen = max(self._tx_seen, self._tx_needed)
                self._ref_wall, self._ref_ns = now_s, rec.t_ns
                self._cursor += 1
                continue
            if self.pace:
                due = self._ref_wall + (rec.t_ns - self._ref_ns) / 1e9 / self.speed
                if due > now_s:
                    return due
            self.send(rec.data, lossless=not self.pace)
            self._cursor += 1
        return None

    def on_unplug(self) -> None:
        self._playing = False
