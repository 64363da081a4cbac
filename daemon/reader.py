"""The reader thread: owns the lidar, opens it (again) with backoff, hands scans to the worker.

The driver is used from this thread only, so opening, reading and closing never race. A missing
or failing device is never fatal: the reader reports it (`device_open` False, `last_error`) and
retries with exponential backoff; a device path that reappears (a replug, udev recreating
/dev/lidar) is retried at once rather than at the end of the current backoff delay.
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import fields

from daemon.config import DaemonConfig
from daemon.logging import get_logger
from daemon.slot import LatestSlot
from daemon.thread_names import name_os_thread
from drivers.driver import LidarDriver
from drivers.stats import DriverStats
from estimator.scan import Scan

log = get_logger(__name__)

# DriverStats fields summed into the daemon's counters (they restart with each driver object);
# `opens` is not one: the reader counts its own opens, a driver's restarts with it.
STAT_FIELDS = tuple(f.name for f in fields(DriverStats) if f.name != "opens")


class Reader:
    """Runs in its own thread (`run`); everything it exposes is safe to read from others.

    Args:
        make_driver: builds a fresh, unopened driver for each open attempt.
        slot: where finished scans go.
        port: the device path (watched for reappearance) or a pyserial URL.
        cfg: backoff, gap and stall timing.
        stop: set to end `run` within about one read timeout.
        device_error: the exception type that means "reconnect" (drivers' DeviceError).
    """

    def __init__(
        self,
        make_driver: Callable[[], LidarDriver],
        slot: LatestSlot[Scan],
        port: str,
        cfg: DaemonConfig,
        stop: threading.Event,
        device_error: type[Exception],
    ) -> None:
        self._make_driver = make_driver
        self._slot = slot
        self._port = port
        self._cfg = cfg
        self._stop = stop
        self._device_error = device_error
        self._driver: LidarDriver | None = None
        self._closed_totals: dict[str, int] = dict.fromkeys(STAT_FIELDS, 0)
        self._scan_times_s: deque[float] = deque(maxlen=64)
        # Read by other threads:
        self.device_open = False
        self.device_info: dict[str, str] = {}
        self.last_error = ""
        self.opens = 0
        self.errors = 0
        self.scans = 0
        self.last_progress_s = time.monotonic()
        self.last_scan_s: float | None = None
        self.opened_at_s: float | None = None

    # -- the thread --------------------------------------------------------------------------

    def run(self) -> None:
        """Open, read and reopen until `stop` is set; always leaves the device closed."""
        name_os_thread()  # its CPU is then told apart from outside (`top -H`)
        delay_s = self._cfg.backoff_min_s
        gap = False  # the next scan follows a device gap
        try:
            while not self._stop.is_set():
                self.last_progress_s = time.monotonic()
                if self._driver is None:
                    if self._try_open():
                        delay_s = self._cfg.backoff_min_s
                        gap = gap or self.opens > 1
                    else:
                        self._wait_backoff(delay_s)
                        delay_s = min(2.0 * delay_s, self._cfg.backoff_max_s)
                    continue
                try:
                    scans = self._driver.read_scans()
                    self._check_silence()
                except self._device_error as exc:
                    self._lost(exc)
                    gap = True
                    continue
                except Exception as exc:  # a driver bug: reopen rather than stop localising
                    log.exception("driver_failed", error=str(exc))
                    self._lost(exc)
                    gap = True
                    continue
                for scan in scans:
                    now_s = time.monotonic()
                    if self.last_scan_s is not None and now_s - self.last_scan_s > self._cfg.gap_s:
                        gap = True  # a stall: the motion meanwhile is unknown
                    self.last_scan_s = now_s
                    self._scan_times_s.append(now_s)
                    self.scans += 1
                    self._slot.put(scan, discontinuity=gap)
                    gap = False
        except Exception as exc:  # a bug of our own: the main thread sees us gone and exits 1
            log.exception("reader_crashed", error=str(exc))
            self.last_error = f"reader crashed: {exc}"
        finally:
            self._close()

    def _try_open(self) -> bool:
        driver = self._make_driver()
        try:
            driver.open()
        except Exception as exc:  # DeviceError, or a driver bug: both retried with backoff
            if not isinstance(exc, self._device_error):
                log.exception("driver_open_crashed", error=str(exc))
            self.errors += 1
            self._safe_close(driver)
            if self.last_error != str(exc):
                log.warning("device_open_failed", port=self._port, error=str(exc))
            self.last_error = str(exc)
            return False
        self._driver = driver
        self.device_open = True
        self.opens += 1
        self.opened_at_s = time.monotonic()
        self.device_info = dict(driver.info)
        log.info("device_opened", port=self._port, opens=self.opens, info=self.device_info)
        return True

    def _check_silence(self) -> None:
        # An open device that sends nothing is reopened (e.g. its motor stopped).
        now_s = time.monotonic()
        last_s = self.last_scan_s if self.last_scan_s is not None else self.opened_at_s
        if last_s is not None and self.opened_at_s is not None:
            last_s = max(last_s, self.opened_at_s)
            if now_s - last_s > self._cfg.reopen_after_s:
                raise self._device_error(f"no scan for {now_s - last_s:.1f} s")

    def _lost(self, exc: Exception) -> None:
        self.errors += 1
        self.last_error = str(exc) or type(exc).__name__
        log.warning("device_lost", port=self._port, error=self.last_error)
        self._close()

    def _wait_backoff(self, delay_s: float) -> None:
        # Sleep `delay_s`, but retry at once when the device path (re)appears.
        watch = "://" not in self._port
        existed = watch and os.path.exists(self._port)
        deadline_s = time.monotonic() + delay_s
        while not self._stop.is_set():
            remaining_s = deadline_s - time.monotonic()
            if remaining_s <= 0:
                return
            self._stop.wait(min(0.05, remaining_s))
            self.last_progress_s = time.monotonic()
            if watch and not existed and os.path.exists(self._port):
                return

    def _close(self) -> None:
        driver, self._driver = self._driver, None
        self.device_open = False
        if driver is not None:
            self._accumulate(driver)
            self._safe_close(driver)

    def _safe_close(self, driver: LidarDriver) -> None:
        try:
            driver.close()
        except Exception as exc:  # closing a vanished device may fail; it is closed either way
            log.debug("device_close_failed", error=str(exc))

    def _accumulate(self, driver: LidarDriver) -> None:
        stats = driver.stats
        for name in STAT_FIELDS:
            self._closed_totals[name] += int(getattr(stats, name))

    # -- read by other threads ---------------------------------------------------------------

    def totals(self) -> dict[str, int]:
        """Driver counters since the daemon started, across every device (re)open."""
        totals = dict(self._closed_totals)
        driver = self._driver  # one read: the reader thread may drop it meanwhile
        if driver is not None:
            stats = driver.stats
            for name in STAT_FIELDS:
                totals[name] += int(getattr(stats, name))
        return totals

    def scan_rate_hz(self, window_s: float = 2.0) -> float:
        """Scans per second over the last `window_s` (0 when scans stopped)."""
        now_s = time.monotonic()
        times = [t for t in list(self._scan_times_s) if now_s - t <= window_s]
        if len(times) < 2 or now_s - times[-1] > window_s / 2:
            return 0.0
        return (len(times) - 1) / (times[-1] - times[0]) if times[-1] > times[0] else 0.0
