"""Small-array numerics for the drivers' per-read paths, exact twins of numpy's general ones.

A read carries tens to hundreds of samples; numpy's general functions cost a dozen calls of
their own for them (`np.median`: partition, mean, NaN checks), more than the arithmetic, and on
a machine whose caches are cold after every idle wait that is what a read costs.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt


def median(values: npt.NDArray[np.float64]) -> float:
    """`float(np.median(values))` of a 1-D array, by one sort: the middle value, or the mean of
    the two middle ones; NaN when any value is NaN (or there is none)."""
    ordered = np.sort(values)
    n = ordered.shape[0]
    if n == 0 or math.isnan(ordered[-1]):  # NaN sorts last
        return math.nan
    if n % 2:
        return float(ordered[n // 2])
    return float((ordered[n // 2 - 1] + ordered[n // 2]) / 2.0)
