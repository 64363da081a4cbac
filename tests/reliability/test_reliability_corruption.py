"""1 % of the device's bytes corrupted (one flipped bit each), for every lidar family.

The fake runs clean, then corrupts for 3 s, then runs clean again. The daemon must count the
damage in `status` within about a second (status is published at 1 Hz), keep going, publish only
finite poses, and be back to `ok` within 1 s of the corruption ending.

What survives differs by protocol: RPLIDAR standard nodes (5 bytes) and LD06 packets (47 bytes,
CRC-8) lose the damaged frames only, so poses keep coming (at 1 % an LD06 loses ~38 % of its
packets, and the driver then drops some revolutions: ≥ 40 % of the rate is required, 70-85 % is
typical); a Hokuyo SCIP scan is one ~3.3 kB message with a checksum per 64-byte line, so at 1 %
about half its lines are bad: the driver keeps the beams of the good lines and drops only scans
whose echo, status or timestamp is hit (~25 %), so poses keep coming too.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from reliability_support import (
    Figures,
    assert_no_leak,
    baseline_counts,
    poll,
    silent_jumps,
    start_rig,
    status_now,
    stop_rig,
)

from drivers.fake import Faults
from protocol import Status

# model -> (nominal scan rate Hz, whether poses keep flowing under 1 % corruption)
MODELS = {"rplidar": (10.0, True), "ld06": (10.0, True), "hokuyo": (40.0, True)}
CORRUPT_S = 3.0


def damage(status: Status) -> int:
    c = status.counters
    return c.bad_checksum + c.resyncs + c.bytes_skipped


@pytest.mark.slow
@pytest.mark.parametrize("model", sorted(MODELS))
def test_one_percent_corrupted_bytes(tmp_path: Path, model: str, figures: Figures) -> None:
    """Corruption is counted within ~1 s, never crashes or leaks, and ends in `ok` within 1 s."""
    rate_hz, keeps_posing = MODELS[model]
    rig = start_rig(tmp_path, f"corrupt-{model}", model=model)
    try:
        poll(lambda: rig.watch.first_status("ok", 0.0), timeout_s=30.0)
        before = baseline_counts(rig.daemon)
        status0 = status_now(rig.client, rig.keys.status)
        assert damage(status0) == 0

        started = time.monotonic()
        rig.fake.faults = Faults(corrupt_prob=0.01, seed=7)
        seen = poll(
            lambda: next((s for s in rig.watch.statuses(started) if damage(s.message) > 0), None),
            timeout_s=3.0,
        )  # type: ignore[arg-type]
        time.sleep(max(0.0, started + CORRUPT_S - time.monotonic()))
        rig.fake.faults = Faults()
        cleaned = time.monotonic()
        during = [p for p in rig.watch.poses(started) if p.t_s < cleaned]
        # Asked, not waited for: a daemon that stayed ok publishes its next status only at the
        # next 1 Hz tick, which would measure the status period rather than the recovery.
        status1 = poll(
            lambda: s if (s := status_now(rig.client, rig.keys.status)).state == "ok" else None,
            timeout_s=5.0,
            interval_s=0.05,
        )
        ok_s = time.monotonic()
        first = poll(lambda: rig.watch.first_pose(cleaned), timeout_s=5.0)

        assert rig.daemon.alive()
        assert seen.t_s - started < 1.5  # the next 1 Hz status after the first bad frame
        assert rig.fake.counters.bytes_corrupted > 0
        assert damage(status1) > 0
        if keeps_posing:
            assert len(during) >= 0.4 * rate_hz * CORRUPT_S, len(during)
        else:
            states = {
                s.message.state
                for s in rig.watch.statuses(started + 1.0)  # type: ignore[attr-defined]
                if s.t_s < cleaned
            }
            assert states == {"degraded"}, states
        assert ok_s - cleaned < 1.0
        assert first.t_s - cleaned < 1.0
        if not keeps_posing:
            assert first.message.discontinuity  # type: ignore[attr-defined]  # after the gap
        assert silent_jumps(rig.watch.poses()) == []
        assert_no_leak(rig.daemon, before)
        figures.add(
            f"1 % corrupt bytes ({model})",
            "poses/s during corruption",
            len(during) / CORRUPT_S,
            "Hz",
        )
        figures.add(
            f"1 % corrupt bytes ({model})", "status shows damage after start", seen.t_s - started
        )
        figures.add(
            f"1 % corrupt bytes ({model})", "status ok after corruption ends", ok_s - cleaned
        )
    finally:
        logs = rig.daemon.logs()
        rc = stop_rig(rig)
    assert rc == 0, logs[-3000:]
    assert not rig.watch.bad
