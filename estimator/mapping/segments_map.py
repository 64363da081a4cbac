"""A map from exact line segments: the simulator's world as a perfect map.

`from_segments` makes the map a perfect `map build` would: the segments as its lines, the
corners where two of them meet, and the segments rasterised into an occupancy grid (free inside
their bounding box, unknown in the margin round it). `grid_only` drops the vector layer, which
is what a plain map_server map from someone else's SLAM gives.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from estimator.mapping.model import FREE, OCCUPIED, UNKNOWN, Map, OccupancyGrid
from estimator.scan import FloatArray


def from_segments(
    segments: npt.ArrayLike, resolution_m: float = 0.05, margin_m: float = 1.0
) -> Map:
    """The map of `segments` ((n, 4) x1, y1, x2, y2 in the map frame, metres)."""
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    if len(seg) == 0 or not np.all(np.isfinite(seg)) or not resolution_m > 0.0:
        raise ValueError("need finite segments and a positive resolution")
    xs, ys = np.concatenate((seg[:, 0], seg[:, 2])), np.concatenate((seg[:, 1], seg[:, 3]))
    x0, y0 = float(xs.min()) - margin_m, float(ys.min()) - margin_m
    cols = math.ceil((float(xs.max()) + margin_m - x0) / resolution_m)
    rows = math.ceil((float(ys.max()) + margin_m - y0) / resolution_m)
    cells = np.full((rows, cols), UNKNOWN, np.int8)
    m = round(margin_m / resolution_m)
    cells[m : rows - m, m : cols - m] = FREE
    length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    n = np.maximum(np.ceil(4.0 * length / resolution_m).astype(np.int64), 1) + 1
    owner = np.repeat(np.arange(len(seg)), n)
    start = np.cumsum(n) - n
    u = (np.arange(int(n.sum())) - np.repeat(start, n)) / np.repeat(n - 1, n)
    s = seg[owner]
    px = s[:, 0] + u * (s[:, 2] - s[:, 0])
    py = s[:, 1] + u * (s[:, 3] - s[:, 1])
    c = np.clip(((px - x0) / resolution_m).astype(np.intp), 0, cols - 1)
    r = np.clip(((py - y0) / resolution_m).astype(np.intp), 0, rows - 1)
    cells[r, c] = OCCUPIED
    grid = OccupancyGrid(cells, resolution_m, (x0, y0, 0.0))
    corners, corner_cov = _meets(seg)
    return Map(
        grid=grid,
        lines=seg.copy(),
        line_cov=np.zeros((len(seg), 2, 2)),
        corners=corners,
        corner_cov=corner_cov,
    )


def grid_only(map_: Map) -> Map:
    """The same map with its grid only (as a plain map_server map)."""
    return Map(grid=map_.grid)


def _meets(seg: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Corners where an end of one segment is an end of another, at a real angle."""
    ends = np.concatenate((seg[:, :2], seg[:, 2:]))
    owner = np.concatenate((np.arange(len(seg)), np.arange(len(seg))))
    key = np.round(ends / 1e-6).astype(np.int64)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    corners: list[tuple[float, float, float]] = []
    direction = seg[:, 2:] - seg[:, :2]
    for group in np.flatnonzero(counts == 2):
        a, b = owner[np.flatnonzero(inverse.reshape(-1) == group)]
        da, db = direction[a], direction[b]
        cos = abs(float(da @ db)) / float(np.linalg.norm(da) * np.linalg.norm(db))
        angle = math.acos(min(cos, 1.0))
        if angle > math.radians(30.0):
            x, y = ends[np.flatnonzero(inverse.reshape(-1) == group)[0]]
            corners.append((float(x), float(y), angle))
    arr = np.array(corners).reshape(-1, 3)
    cov = np.repeat(np.eye(2)[None] * 1e-6, len(arr), axis=0)
    return arr, cov
