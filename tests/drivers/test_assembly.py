"""Scan assembly: revolution framing, the CW → CCW conversion, validity, stamps and offsets."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.assembly import SweepAssembler, laser_angles_rad, valid_mask


def revolution(n: int = 360) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    angle = np.arange(n) * (360.0 / n)
    dist = 1000.0 + angle
    return angle, dist, np.full(n, 47.0)


class TestConventions:
    def test_clockwise_device_angles_become_counter_clockwise(self) -> None:
        """Device 90° clockwise is −90° in the laser frame; 180° maps to π; 0 stays 0."""
        got = laser_angles_rad(np.array([0.0, 90.0, 180.0, 270.0]), clockwise=True)
        np.testing.assert_allclose(got, [0.0, -np.pi / 2, np.pi, np.pi / 2])

    def test_validity(self) -> None:
        """0 (no return), below min and above max are invalid; the limits themselves are valid."""
        mask = valid_mask(np.array([0.0, 0.1, 0.15, 5.0, 12.0, 12.5]), 0.15, 12.0)
        assert mask.tolist() == [False, False, True, True, True, False]


class TestSweepAssembler:
    def test_flag_boundary_drops_partial_first_revolution(self) -> None:
        """Samples before the first start flag are a partial revolution and are dropped."""
        asm = SweepAssembler(
            boundary="flag", min_range_m=0.15, max_range_m=12.0, nominal_period_s=0.1
        )
        a, d, _ = revolution()
        start = a == 0
        # 100 samples of a revolution in progress, then two full ones, then the next start
        angles = np.concatenate([a[260:], a, a, a[:1]])
        flags = np.concatenate([start[260:], start, start, start[:1]])
        dists = np.concatenate([d[260:], d, d, d[:1]])
        scans = asm.push(angles, dists, np.full(angles.shape, 47.0), 10**9, start=flags)
        assert [len(s) for s in scans] == [360, 360] and asm.dropped == 1
        np.testing.assert_allclose(scans[0].ranges_m, d / 1000.0)

    def test_wrap_boundary_and_device_period(self) -> None:
        """LD06 framing: a revolution ends where the angle goes from >340° to <20°."""
        asm = SweepAssembler(
            boundary="wrap", min_range_m=0.02, max_range_m=12.0, nominal_period_s=1.0
        )
        a, d, q = revolution(450)
        scans = []
        for chunk in np.array_split(np.arange(3 * 450 + 5), 40):  # arbitrary read sizes
            idx = chunk % 450
            scans += asm.push(a[idx], d[idx], q[idx], 5 * 10**9, period_s=0.1)
        # the first revolution had no wrap before it: it may be partial, so it is dropped
        assert [len(s) for s in scans] == [450, 450] and asm.dropped == 1
        offsets = scans[0].time_offsets_s
        assert offsets is not None
        assert offsets[0] == 0.0 and offsets[-1] == pytest.approx(0.1 * 449 / 450)

    def test_stamp_is_read_time_minus_sweep(self) -> None:
        """With the device's sample period, stamp = read time − the sweep up to the last sample,
        minus the time of samples read after it; stamps never go backwards."""
        sample_s = 1e-4
        asm = SweepAssembler(
            boundary="flag",
            min_range_m=0.0,
            max_range_m=30.0,
            nominal_period_s=1.0,
            sample_period_s=sample_s,
        )
        a, d, q = revolution()
        start = a == 0
        asm.push(a, d, q, 0, start=start)  # opens the first revolution
        extra = 90  # the next revolution's first 90 samples came in the same read
        angles = np.concatenate([a[:extra]])
        recv_ns = 10**9
        (scan,) = asm.push(angles, d[:extra], q[:extra], recv_ns, start=start[:extra])
        period_s = 360 * sample_s
        expected = recv_ns - round((90 / 360) * period_s * 1e9) - round(359 / 360 * period_s * 1e9)
        assert abs(scan.stamp_ns - expected) <= 1
        # a late, bursty read cannot produce an earlier stamp than the previous scan
        (scan2,) = asm.push(
            np.concatenate([a[extra:], a[:1]]),
            np.full(271, 1000.0),
            np.ones(271),
            0,
            start=np.concatenate([start[extra:], start[:1]]),
        )
        assert scan2.stamp_ns > scan.stamp_ns
