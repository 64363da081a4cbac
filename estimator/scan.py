"""The estimator's input: one lidar revolution (or sweep) in the laser frame.

Drivers produce `Scan`s from device bytes and the CARMEN reader from log lines; the estimator
consumes them. It lives here, in the pure package, so that `estimator/` depends on nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

# No 2D lidar measures a kilometre: a reading beyond is corrupt, whatever `valid` and
# `max_range_m` say, and squaring such numbers in the geometry would overflow.
MAX_PLAUSIBLE_RANGE_M = 1000.0


@dataclass(frozen=True, slots=True, eq=False)
class Scan:
    """One scan in the laser frame (x along the sensor's 0° mark, angles counter-clockwise).

    Beams are in acquisition order. `valid` is False for no-return, out-of-range or otherwise
    unusable readings; consumers must not trust `ranges_m` where `valid` is False (it may hold
    NaN, inf or 0 there).

    Attributes:
        stamp_ns: sensor time of the scan (a driver's: of its first beam), Unix epoch
            nanoseconds (or the log's clock).
        angles_rad: beam angles, laser frame, counter-clockwise, shape (n,).
        ranges_m: ranges in metres, shape (n,).
        valid: usable readings, shape (n,).
        time_offsets_s: per-beam time since `stamp_ns` in seconds, shape (n,), or None when the
            scan is (nearly) instantaneous. Used to undo motion distortion.
        intensities: per-beam intensity where the sensor reports it, else None.
        max_range_m: the sensor's maximum range; readings at or beyond it are no-returns.
        seq: the driver's scan counter.
    """

    stamp_ns: int
    angles_rad: FloatArray
    ranges_m: FloatArray
    valid: BoolArray
    time_offsets_s: FloatArray | None = None
    intensities: FloatArray | None = None
    max_range_m: float = 30.0
    seq: int = 0
    meta: dict[str, object] = field(default_factory=dict)

    @classmethod
    def from_ranges(
        cls,
        stamp_ns: int,
        angles_rad: npt.ArrayLike,
        ranges_m: npt.ArrayLike,
        *,
        min_range_m: float = 0.0,
        max_range_m: float = 30.0,
        time_offsets_s: npt.ArrayLike | None = None,
        intensities: npt.ArrayLike | None = None,
        seq: int = 0,
    ) -> Scan:
        """Build a scan, marking NaN, inf, too-short and max-range readings invalid."""
        angles = np.asarray(angles_rad, dtype=np.float64)
        ranges = np.asarray(ranges_m, dtype=np.float64)
        if angles.shape != ranges.shape or angles.ndim != 1:
            raise ValueError(f"angles {angles.shape} and ranges {ranges.shape} must be equal 1-D")
        with np.errstate(invalid="ignore"):
            valid = (
                np.isfinite(ranges)
                & np.isfinite(angles)
                & (ranges > max(min_range_m, 0.0))
                & (ranges < max_range_m)
            )
        offsets = None if time_offsets_s is None else np.asarray(time_offsets_s, np.float64)
        inten = None if intensities is None else np.asarray(intensities, np.float64)
        return cls(stamp_ns, angles, ranges, valid, offsets, inten, float(max_range_m), seq)

    def __len__(self) -> int:
        return int(self.ranges_m.shape[0])

    def points_xy(self) -> FloatArray:
        """The valid points as an (m, 2) array in the laser frame, metres."""
        r = self.ranges_m[self.valid]
        a = self.angles_rad[self.valid]
        return np.column_stack((r * np.cos(a), r * np.sin(a)))
