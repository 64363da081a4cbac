"""Order statistics of measured samples (pose gaps, errors), one definition for every test."""

from __future__ import annotations

from collections.abc import Iterable


def percentile(values: Iterable[float], q: float) -> float:
    """The `q` quantile (0 ≤ q ≤ 1) by the nearest rank below: the sample at index
    ⌊q·n⌋ of the sorted values, capped at the largest. Fails on no samples."""
    ordered = sorted(values)
    if not ordered:
        raise ValueError("percentile of no samples")
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]
