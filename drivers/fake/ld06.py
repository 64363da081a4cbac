"""A fake LDROBOT LD06/LD19 on a pty: streams 47-byte packets once a client opens the port."""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from drivers.fake.pty import Faults
from drivers.fake.stream import SampleGrouper, SimDevice, device_angles_deg, ranges_mm
from drivers.ld06 import BAUD, PACKET_SIZE, POINTS_PER_PACKET, encode_packets
from drivers.sim import SimScan, Simulator

INTENSITY = 200  # a typical return on a painted wall; 0 for no return


class FakeLd06(SimDevice):
    """The real LD06 streams from power-on and takes no commands. The fake starts streaming
    when a client puts the pty in raw mode (see `drivers.fake.pty`), so that what it sends is
    not flushed by the client's open; a real host loses those early bytes the same way.

    Each packet carries the device's ms clock at its first point (`device_ms`: from power-on,
    wrapping at 30000, optionally skewed) and leaves after its last point plus its 47 bytes'
    time at 230400 baud.

    Args:
        simulator: scene and sensor (`SENSORS["ld06"]`); see `SimDevice` for the rest.
    """

    def __init__(
        self,
        simulator: Simulator,
        *,
        link: str | os.PathLike[str] | None = None,
        faults: Faults | None = None,
        **kwargs: Any,
    ) -> None:
        kwargs.setdefault("baud", BAUD)
        super().__init__(simulator, link=link, faults=faults, **kwargs)
        self._grouper = SampleGrouper(POINTS_PER_PACKET)

    def on_open(self) -> None:
        self._grouper.reset()
        self.start_stream(time.monotonic())

    def render(self, scan: SimScan) -> list[tuple[float, bytes]]:
        angles, dists, t = self._grouper.push(
            device_angles_deg(scan, clockwise=True),
            ranges_mm(scan),
            scan.start_s + scan.time_offsets_s,
        )
        k = angles.shape[0]
        if k == 0:
            return []
        speed = round(360.0 * self.simulator.sensor.rate_hz * self.time_scale)
        # the device's clock at each packet's first point; encode_packets wraps it at 30000
        stamp_ms = np.floor([self.device_ms(float(t0)) for t0 in t[:, 0]]).astype(np.int64)
        data = encode_packets(
            np.full(k, speed),
            angles[:, 0],
            angles[:, -1],
            dists,
            np.where(dists > 0, INTENSITY, 0),
            stamp_ms,
        )
        wire_sim_s = self.wire_s(PACKET_SIZE) * self.time_scale  # sent after its last point
        return [
            (float(t[i, -1]) + wire_sim_s, data[i * PACKET_SIZE : (i + 1) * PACKET_SIZE])
            for i in range(k)
        ]

    def on_unplug(self) -> None:
        super().on_unplug()
        self._grouper.reset()
