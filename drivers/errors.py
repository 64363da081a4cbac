"""The drivers' error tree.

    DriverError                 anything a driver raises on purpose
    ├── DeviceError             the transport failed: open refused, unplugged, I/O error, silent
    │   └── DeviceTimeout       the device did not answer a command or stopped streaming
    └── DriverConfigError       bad settings (unknown model, bad baud or option); also a ValueError

Per-frame faults (bad checksum, lost sync) are never raised: decoders count them in their stats
and resynchronise. The daemon catches `DeviceError` to reconnect with backoff and treats
`DriverConfigError` as a configuration error (exit 78).
"""

from __future__ import annotations


class DriverError(Exception):
    """Base of every error a driver raises on purpose."""


class DeviceError(DriverError):
    """The device or its transport failed (open, read, write, unplug); reconnecting may help."""


class DeviceTimeout(DeviceError):
    """The device did not answer in time, or stopped sending while it should stream."""


class DriverConfigError(DriverError, ValueError):
    """Driver settings are invalid; retrying will not help."""
