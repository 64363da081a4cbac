"""The serial transport: the only module of lidarloc that touches pyserial.

`SerialTransport` opens a device path or a pyserial URL (`loop://`, `spy://`, `socket://`),
reads with a bounded wait, writes, and maps every pyserial/OS failure to `DeviceError`.
"""

from __future__ import annotations

import contextlib
import os
import select
from typing import Protocol

import serial

from drivers.errors import DeviceError, DriverConfigError
from drivers.resource import OpenClose


class Transport(Protocol):
    """A byte pipe to a device: what drivers need from a serial port (tests may substitute)."""

    def open(self) -> None: ...
    def close(self) -> None: ...
    def read(self, max_bytes: int) -> bytes: ...
    def read_available(self, max_bytes: int) -> bytes: ...
    def write(self, data: bytes) -> None: ...
    def reset_input(self) -> None: ...
    def set_dtr(self, level: bool) -> bool: ...
    @property
    def is_open(self) -> bool: ...


class SerialTransport(OpenClose):
    """A serial port opened by path (exclusively locked) or by pyserial URL.

    Args:
        port: a device path (`/dev/ttyUSB0`, `/dev/lidar`) or a pyserial URL (`loop://`).
        baud: line speed in bits per second (8N1).
        timeout_s: the longest a `read` blocks when no byte arrives.
        dtr: the DTR level to set *before* opening (None leaves pyserial's default, asserted).
            RPLIDAR A1 runs its motor while DTR is low. Setting it before `open()` also works
            on a pty, which has no modem lines (pyserial then ignores ENOTTY).

    The constructor does no I/O; `open()` does. Use it as a context manager.
    """

    def __init__(
        self, port: str, baud: int, timeout_s: float = 0.1, *, dtr: bool | None = None
    ) -> None:
        if not port:
            raise DriverConfigError("serial port is empty")
        if baud <= 0:
            raise DriverConfigError(f"baud must be positive, got {baud}")
        if timeout_s <= 0:
            raise DriverConfigError(f"timeout_s must be positive, got {timeout_s}")
        self.port = port
        self.baud = baud
        self.timeout_s = timeout_s
        self._dtr = dtr
        self._serial: serial.SerialBase | None = None
        self._fd: int | None = None  # a device path's descriptor, read directly (see `read`)

    @property
    def is_open(self) -> bool:
        return self._serial is not None

    def open(self) -> None:
        """Open the port; raises `DeviceError` if it does not exist, is locked or fails."""
        if self._serial is not None:
            return
        try:
            if "://" in self.port:
                ser = serial.serial_for_url(self.port, do_not_open=True)
            else:
                ser = serial.Serial()
                ser.port = self.port
                # flock: a second daemon or gpsd must not share the lidar's port
                ser.exclusive = True
            ser.baudrate = self.baud
            ser.timeout = self.timeout_s
            ser.write_timeout = max(1.0, self.timeout_s)
            if self._dtr is not None:
                ser.dtr = self._dtr
            ser.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceError(f"cannot open {self.port}: {exc}") from exc
        self._serial = ser
        # pyserial's POSIX port is a non-blocking descriptor; its read costs six system calls
        # for one burst (in_waiting, select and read for the first byte, then again for the
        # rest), which on a small or virtual machine cost more than decoding the burst. Read
        # from the descriptor itself: select, then read. URLs keep pyserial's reads.
        fd = getattr(ser, "fd", None)
        self._fd = fd if type(ser) is serial.Serial and isinstance(fd, int) else None

    def close(self) -> None:
        """Close the port; idempotent and never raises (the device may already be gone)."""
        ser, self._serial = self._serial, None
        self._fd = None
        if ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()

    def _port(self) -> serial.SerialBase:
        if self._serial is None:
            raise DeviceError(f"{self.port} is not open")
        return self._serial

    def read(self, max_bytes: int = 65536) -> bytes:
        """Return the bytes available now, waiting at most `timeout_s` for the first one.

        Returns b"" on timeout. Raises `DeviceError` when the device is gone.
        """
        ser = self._port()
        fd = self._fd
        try:
            if fd is not None:
                ready, _, _ = select.select([fd], [], [], self.timeout_s)
                if not ready:
                    return b""
                data = os.read(fd, max_bytes)
                if not data:  # what pyserial says of it, and raises
                    raise DeviceError(
                        f"read from {self.port} failed: device reports readiness to read but "
                        "returned no data (device disconnected or multiple access on port?)"
                    )
                return data
            waiting = ser.in_waiting
            if waiting:
                return bytes(ser.read(min(waiting, max_bytes)))
            first = bytes(ser.read(1))
            if not first:
                return b""
            waiting = ser.in_waiting
            if waiting and max_bytes > 1:
                return first + bytes(ser.read(min(waiting, max_bytes - 1)))
            return first
        except BlockingIOError:
            return b""  # select saw bytes another reader took (pyserial ignores it too)
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"read from {self.port} failed: {exc}") from exc

    def read_available(self, max_bytes: int = 65536) -> bytes:
        """Return the bytes already received, without waiting (b"" if none)."""
        ser = self._port()
        fd = self._fd
        try:
            if fd is not None:
                try:
                    return os.read(fd, max_bytes)  # b"" at a hang-up, as in_waiting's 0
                except BlockingIOError:
                    return b""
            waiting = ser.in_waiting
            return bytes(ser.read(min(waiting, max_bytes))) if waiting else b""
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"read from {self.port} failed: {exc}") from exc

    def write(self, data: bytes) -> None:
        """Write all of `data`; raises `DeviceError` on failure."""
        ser = self._port()
        try:
            ser.write(data)
            ser.flush()
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"write to {self.port} failed: {exc}") from exc

    def reset_input(self) -> None:
        """Discard bytes received but not read yet."""
        ser = self._port()
        try:
            ser.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"flush of {self.port} failed: {exc}") from exc

    def set_dtr(self, level: bool) -> bool:
        """Set DTR on an open port; False when the line has no modem lines (a pty, a URL)."""
        ser = self._port()
        try:
            ser.dtr = level
        except (serial.SerialException, OSError, ValueError):
            return False
        return True
