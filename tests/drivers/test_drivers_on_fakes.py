"""Our drivers against the fake devices on real ptys: truth, faults, unplug and replug."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fake_support import match_truth, read_scans, wrap

from drivers.driver import make_driver
from drivers.errors import DeviceError, DeviceTimeout, DriverConfigError
from drivers.fake import Faults, make_fake
from drivers.fake.rplidar import FakeRplidar
from drivers.sim import SimScan
from drivers.transport import SerialTransport
from estimator.scan import Scan

# model, driver options, range quantum of the scan mode (m)
CASES = [
    ("rplidar", {"scan_mode": "standard"}, 0.00025),
    ("rplidar", {"scan_mode": "express"}, 0.001),
    ("rplidar", {"scan_mode": "dense"}, 0.001),
    ("ld06", {}, 0.001),
    ("hokuyo", {}, 0.001),
]


class TestTruth:
    @pytest.mark.parametrize(("model", "options", "quantum_m"), CASES, ids=lambda c: str(c))
    def test_scans_match_the_simulated_revolutions(
        self, model: str, options: dict[str, Any], quantum_m: float
    ) -> None:
        """Each Scan has the streamed revolution's angles, validity and ranges (to wire units)."""
        with (
            make_fake(model, time_scale=4.0, history=1024) as dev,  # a slow reader lags
            make_driver(model, dev.path, **options) as drv,
        ):
            scans = read_scans(drv, 3)
            sigma = dev.simulator.sensor.range_sigma_m
            for scan in scans:
                sim = match_truth(scan, dev.streamed())
                # Never before its first beam was taken (every delay is ≥ 0, so the clock's
                # envelope is too), never in the future, however far behind the reader is.
                # (The fake keeps monotonic time; stamps are the epoch's.)
                true_ns = (dev.wall_time(sim.start_s) + time.time() - time.monotonic()) * 1e9
                assert true_ns - 0.005e9 <= scan.stamp_ns <= time.time_ns()
                np.testing.assert_allclose(wrap(scan.angles_rad - sim.angles_rad), 0.0, atol=2e-4)
                np.testing.assert_array_equal(scan.valid, sim.valid)
                v = scan.valid
                assert np.abs(scan.ranges_m[v] - sim.ranges_m[v]).max() <= quantum_m / 2 + 1e-9
                # and the truth, within the simulated noise
                err = np.abs(scan.ranges_m[v] - sim.true_ranges_m[v])
                assert np.median(err) < 2 * sigma and np.quantile(err, 0.99) < 5 * sigma
                assert scan.time_offsets_s is not None and np.all(np.diff(scan.time_offsets_s) >= 0)
                assert np.isfinite(scan.ranges_m).all()
            stamps = [s.stamp_ns for s in scans]
            assert stamps == sorted(stamps) and stamps[-1] <= time.time_ns()
            assert drv.stats.scans >= 3 and drv.stats.bad_checksum == 0

    def test_rplidar_info_and_motor(self) -> None:
        """The driver reads GET_INFO/GET_HEALTH, runs the motor by PWM, and stops it on close."""
        with make_fake("rplidar", time_scale=4.0) as dev:
            assert isinstance(dev, FakeRplidar)
            with make_driver("rplidar", dev.path) as drv:
                read_scans(drv, 1)
                assert drv.info["firmware"] == "1.29" and drv.info["health"] == "ok"
                assert drv.info["serial"] == bytes(range(16)).hex().upper()
                assert dev.motor_pwm == 660
            deadline = time.monotonic() + 2.0
            while list(dev.commands)[-2:] != [0x25, 0xF0] and time.monotonic() < deadline:
                time.sleep(0.01)  # the fake reads the close-time commands on its own thread
            assert list(dev.commands)[-2:] == [0x25, 0xF0]  # STOP, then SET_MOTOR_PWM(0)
            assert dev.motor_pwm == 0 and not dev.streaming

    def test_stamps_follow_the_revolution_rate(self) -> None:
        """Scan stamps are one measured period apart, and the offsets span one revolution."""
        with make_fake("ld06", time_scale=2.0) as dev, make_driver("ld06", dev.path) as drv:
            scans = read_scans(drv, 5)
        period_s = 1.0 / (dev.simulator.sensor.rate_hz * 2.0)
        gaps = np.diff([s.stamp_ns for s in scans]) / 1e9
        assert np.median(gaps) == pytest.approx(period_s, rel=0.15)
        offsets = scans[-1].time_offsets_s
        assert offsets is not None and offsets[-1] == pytest.approx(period_s, rel=0.05)


class TestFaults:
    @pytest.mark.parametrize(
        ("model", "options"),
        [("rplidar", {"scan_mode": "express"}), ("ld06", {}), ("hokuyo", {}), ("rplidar", {})],
    )
    def test_corrupt_and_dropped_bytes_are_counted_not_fatal(
        self, model: str, options: dict[str, Any]
    ) -> None:
        """With bit flips and drops on the line, scans keep coming and the faults are counted."""
        faults = Faults(corrupt_prob=2e-4, drop_prob=2e-4, seed=3)
        with make_fake(model, time_scale=4.0, faults=faults) as dev:
            # the fake's faults would also hit the start-up replies; let the driver retry
            drv = make_driver(model, dev.path, **options)
            for attempt in range(5):
                try:
                    drv.open()
                    break
                except DeviceError:
                    if attempt == 4:
                        raise
            with drv:
                scans = read_scans(drv, 12, timeout_s=10.0)
                stats = drv.stats
        assert dev.counters.bytes_corrupted > 0
        assert stats.bad_checksum + stats.resyncs + stats.rejected > 0
        assert all(np.isfinite(s.ranges_m).all() for s in scans)

    def test_hokuyo_keeps_the_good_lines_of_corrupted_scans(self) -> None:
        """At 1 % corrupted bytes about half of an MD scan's 64-char lines fail their checksum:
        scans keep coming, the lost beams are invalid and every valid beam is the streamed one."""
        with (
            make_fake("hokuyo", time_scale=4.0, history=1024) as dev,
            make_driver("hokuyo", dev.path) as drv,
        ):
            read_scans(drv, 1)
            dev.faults = Faults(corrupt_prob=0.01, seed=5)
            scans = read_scans(drv, 40, timeout_s=10.0)
            stats = drv.stats
        partial = [s for s in scans if s.meta["beams_lost"]]
        assert len(partial) >= 20
        history = dev.streamed()
        kept = wrong = 0
        for scan in partial:
            v = scan.valid

            def misses(sim: SimScan, scan: Scan = scan, v: np.ndarray = v) -> int:
                off = np.abs(scan.ranges_m[v] - sim.ranges_m[v]) > 0.0005 + 1e-9
                return int(off.sum()) + int((v & ~sim.valid).sum())

            # the streamed revolution it decodes: the one it agrees with on the most beams
            sim = min(
                (s for s in history if s.angles_rad.shape == scan.angles_rad.shape), key=misses
            )
            np.testing.assert_allclose(wrap(scan.angles_rad - sim.angles_rad), 0.0, atol=2e-4)
            lost = int(scan.meta["beams_lost"])  # type: ignore[call-overload]
            assert lost < len(scan)
            kept += int(v.sum())
            # beams valid on the wire but not in the scan beyond the lost ones were misread too
            wrong += misses(sim) + max(0, int((sim.valid & ~v).sum()) - lost)
        # SCIP's 6-bit line sum cannot see two errors on one line that cancel (the same bit
        # flipped both ways): at 1 % about 1 line in 200, a few beams in 10 000; nothing else does
        assert kept > 0 and wrong <= 2e-3 * kept, (wrong, kept)
        assert stats.bad_checksum >= 20  # bad lines, counted one by one

    def test_rplidar_stamps_hold_through_corrupted_bytes(self) -> None:
        """At 1 % corrupted bytes RPLIDAR standard nodes (no checksum) come garbled, in runs
        when the decoder loses its frames; a revolution splits where a start flag is forged
        and two merge where one is lost. But a scan's beam times span what its beams took, no
        more, and every stamp comes after the last. (Runs counted as lost samples once put the
        device time a revolution ahead: a scan of one revolution's beams spanning two
        revolutions' time, its stamp a revolution early, its successor's equal to it — 2 to 4
        scans a minute.)"""
        with make_fake("rplidar", time_scale=4.0) as dev, make_driver("rplidar", dev.path) as drv:
            clean = read_scans(drv, 5)
            dev.faults = Faults(corrupt_prob=0.01, seed=7)
            scans = read_scans(drv, 400, timeout_s=30.0)  # 40 s of the device's time
        period_s = float(np.median(np.diff([s.stamp_ns for s in clean]))) / 1e9
        beam_s = period_s / float(np.median([len(s) for s in clean]))
        spans = np.array([s.time_offsets_s[-1] / (len(s) * beam_s) for s in scans])  # type: ignore[index]
        # (beams lost on the line lengthen a scan's time per beam: a third of them, not 1 %)
        assert spans.max() < 1.5, spans.max()
        steps_s = np.diff([s.stamp_ns for s in scans]) / 1e9
        # a fragment of a split revolution starts a few beams after the one before it
        assert steps_s.min() > 0.005 * period_s, steps_s.min() / period_s

    def test_stall_raises_device_timeout_and_reads_stay_short(self) -> None:
        """A silent device: each read returns within ~the timeout, then DeviceTimeout."""
        with (
            make_fake("ld06", time_scale=2.0) as dev,
            make_driver("ld06", dev.path, stall_timeout_s=0.5) as drv,
        ):
            read_scans(drv, 1)
            dev.stall(5.0)
            t0 = time.monotonic()
            with pytest.raises(DeviceTimeout):
                while time.monotonic() - t0 < 3.0:
                    t = time.monotonic()
                    drv.read_scans()
                    assert time.monotonic() - t < 0.3
            assert time.monotonic() - t0 < 1.5


class TestUnplug:
    @pytest.mark.parametrize("model", ["rplidar", "ld06", "hokuyo"])
    def test_unplug_raises_and_replug_resumes_on_the_link(self, model: str, tmp_path: Path) -> None:
        """Unplug → DeviceError from read_scans; replug → reopen the same link path → scans."""
        link = tmp_path / "lidar"
        with make_fake(model, time_scale=4.0, link=link) as dev:
            drv = make_driver(model, str(link))
            with drv:
                read_scans(drv, 1)
                dev.unplug()
                assert not link.exists()
                deadline = time.monotonic() + 3.0
                with pytest.raises(DeviceError):
                    while time.monotonic() < deadline:
                        drv.read_scans()
                drv.close()
                with pytest.raises(DeviceError):
                    drv.open()  # nothing plugged in
                dev.replug()
                drv.open()
                assert len(read_scans(drv, 2)) >= 2
            assert drv.stats.opens == 2

    def test_unplug_while_a_reader_thread_blocks(self) -> None:
        """The daemon's pattern: a thread blocked in read_scans gets DeviceError on unplug."""
        errors: list[BaseException] = []
        stop = threading.Event()
        with make_fake("rplidar", time_scale=4.0) as dev:
            drv = make_driver("rplidar", dev.path)
            drv.open()
            read_scans(drv, 1)
            dev.stall(10.0)  # silent: the reader sits in its blocking read

            def reader() -> None:
                try:
                    while not stop.is_set():
                        drv.read_scans()
                except DeviceError as exc:
                    errors.append(exc)

            thread = threading.Thread(target=reader)
            thread.start()
            dev.unplug()
            thread.join(timeout=2.0)
            stop.set()
            drv.close()
        assert not thread.is_alive() and len(errors) == 1
        assert not isinstance(errors[0], DeviceTimeout)  # the unplug itself, not the stall timer

    def test_link_never_replaces_a_regular_file(self, tmp_path: Path) -> None:
        """A --link path that is a real file is refused, and the file is left alone."""
        victim = tmp_path / "lidar"
        victim.write_text("keep me")
        with pytest.raises(FileExistsError):
            make_fake("ld06", link=victim).start()
        assert victim.read_text() == "keep me"


class TestTransport:
    def test_exclusive_open(self) -> None:
        """A second exclusive open of the same port fails with DeviceError."""
        with (
            make_fake("rplidar") as dev,
            SerialTransport(dev.path, 115200),
            pytest.raises(DeviceError, match="lock"),
        ):
            SerialTransport(dev.path, 115200).open()

    def test_missing_port(self, tmp_path: Path) -> None:
        """A port that does not exist is a DeviceError (the daemon retries), not a crash."""
        with pytest.raises(DeviceError, match="cannot open"):
            SerialTransport(str(tmp_path / "nope"), 115200).open()

    def test_loop_url_and_dtr_on_pty(self) -> None:
        """pyserial URLs work (loop:// echoes); DTR after open on a pty reports False."""
        with SerialTransport("loop://", 115200) as t:
            t.write(b"\xa5\x20")
            deadline = time.monotonic() + 1.0
            got = b""
            while len(got) < 2 and time.monotonic() < deadline:
                got += t.read(10)
            assert got == b"\xa5\x20"
        with make_fake("rplidar") as dev, SerialTransport(dev.path, 115200) as t:
            assert t.set_dtr(True) is False

    def test_bad_settings_are_config_errors(self) -> None:
        """Unknown models, options and bad values are DriverConfigError (exit 78 upstream)."""
        with pytest.raises(DriverConfigError, match="unknown lidar model"):
            make_driver("sick", "/dev/null")
        with pytest.raises(DriverConfigError, match="warp"):
            make_driver("rplidar", "/dev/null", warp=9)
        with pytest.raises(DriverConfigError, match="scan_mode"):
            make_driver("rplidar", "/dev/null", scan_mode="turbo")
        with pytest.raises(DriverConfigError):
            SerialTransport("/dev/null", 0)


class TestFakeHokuyoDialogue:
    def test_single_scans_and_status_commands(self) -> None:
        """GD needs BM first (status 10), then returns one scan; II, QT and unknown commands."""
        from drivers.hokuyo import ScipDecoder, ScipReply, ScipScan

        with make_fake("hokuyo") as dev, SerialTransport(dev.path, 115200) as t:
            dec = ScipDecoder()

            def ask(line: bytes) -> ScipReply | ScipScan:
                t.write(line)
                deadline = time.monotonic() + 2.0
                while time.monotonic() < deadline:
                    frames = dec.feed(t.read(65536))
                    if frames:
                        return frames[0]
                raise AssertionError(f"no reply to {line!r}")

            assert ask(b"GD0000108001\n").status == "10"  # laser off
            assert ask(b"BM\n").status == "00"
            assert ask(b"BM\n").status == "02"  # already on
            scan = ask(b"GD0000108001\n")
            assert isinstance(scan, ScipScan) and scan.ranges_mm.shape == (1081,)
            truth = dev.history[-1]
            mm = np.round(truth.ranges_m[truth.valid] * 1000)
            np.testing.assert_array_equal(scan.ranges_mm[truth.valid], mm)
            info = ask(b"II\n")
            assert isinstance(info, ScipReply) and info.info["LASR"] == "ON"
            assert ask(b"QT\n").status == "00"
            assert ask(b"HS1\n").status == "0E"  # high-sensitivity mode: not on a UTM-30LX
