"""Points → occupancy grid, by casting each beam from its keyframe through the grid.

Every beam marks the cells it crosses as passed and the cell of its end point as hit. A cell
is occupied when at least `OCCUPIED_SHARE` of the beams that reached it ended there (a wall is
hit by every beam that reaches it; a person who walked through is passed by the beams of every
other keyframe), free when beams only crossed it, unknown when none reached it. Beams are
sampled at half a cell, a little denser than the cells, so that no cell on a ray is skipped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from estimator.mapping.model import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from estimator.scan import FloatArray

# A cell is occupied if this share of the beams reaching it ended in it.
OCCUPIED_SHARE = 0.3
# Flush the accumulated cell indices to the counters every this many samples (memory).
_BATCH = 4_000_000
# No 2D lidar's beam that a grid can use is longer: a corrupt range (a capture replayed under
# load once gave points 16 km out) would otherwise make the grid kilometres wide.
MAX_BEAM_M = 100.0
# The largest grid made (a 1 km × 500 m site at 5 cm): beyond it the map's extent is an error
# (a keyframe far from the rest), said in one line rather than an out-of-memory failure.
MAX_CELLS = 200_000_000


class GridTooLarge(ValueError):
    """The keyframes and their beams span more than `MAX_CELLS` cells."""


def to_map_frame(pose: FloatArray, xy: FloatArray) -> FloatArray:
    """Points `xy` (n, 2) of a frame at `pose` (x, y, θ), in the map frame."""
    c, s = math.cos(float(pose[2])), math.sin(float(pose[2]))
    return np.column_stack(
        (pose[0] + c * xy[:, 0] - s * xy[:, 1], pose[1] + s * xy[:, 0] + c * xy[:, 1])
    )


def rasterise(
    poses: FloatArray,
    points: Sequence[FloatArray],
    resolution_m: float = 0.05,
    margin_m: float = 1.0,
) -> OccupancyGrid:
    """The occupancy grid seen from keyframes at `poses` (k, 3) with their points (laser
    frame, one (p_i, 2) array each), aligned with the map frame's axes; beams longer than
    `MAX_BEAM_M` are left out.

    Raises:
        GridTooLarge: the grid would have more than `MAX_CELLS` cells.
    """
    near = [xy[np.hypot(xy[:, 0], xy[:, 1]) <= MAX_BEAM_M] for xy in points]
    world = [to_map_frame(p, xy) for p, xy in zip(poses, near, strict=True)]
    every = np.concatenate([*world, poses[:, :2]]) if world else np.zeros((1, 2))
    lo = np.floor((every.min(axis=0) - margin_m) / resolution_m) * resolution_m
    hi = every.max(axis=0) + margin_m
    cols, rows = (np.ceil((hi - lo) / resolution_m).astype(int) + 1).tolist()
    size = rows * cols
    if size > MAX_CELLS:
        w_m, h_m = (hi - lo).tolist()
        raise GridTooLarge(
            f"the keyframes span {w_m:.0f} × {h_m:.0f} m, more than {MAX_CELLS:.0e} cells at "
            f"{resolution_m} m (a keyframe far from the others: a broken log or tracking)"
        )
    hits = np.zeros(size, dtype=np.int64)
    passes = np.zeros(size, dtype=np.int64)
    pending_hit: list[np.ndarray] = []
    pending_pass: list[np.ndarray] = []
    pending = 0
    step = 0.5 * resolution_m

    def flat(xy: FloatArray) -> np.ndarray:
        ij = np.floor((xy - lo) / resolution_m).astype(np.int64)
        return np.asarray(ij[:, 1] * cols + ij[:, 0])

    def flush() -> None:
        nonlocal pending
        if pending_hit:
            hits[:] += np.bincount(np.concatenate(pending_hit), minlength=size)
        if pending_pass:
            passes[:] += np.bincount(np.concatenate(pending_pass), minlength=size)
        pending_hit.clear()
        pending_pass.clear()
        pending = 0

    for pose, w in zip(poses, world, strict=True):
        if w.shape[0] == 0:
            continue
        d = w - pose[:2]
        dist = np.hypot(d[:, 0], d[:, 1])
        # Samples from the sensor to a cell short of the end point.
        n_i = np.maximum(np.floor((dist - resolution_m) / step).astype(np.int64), 0)
        total = int(n_i.sum())
        pending_hit.append(flat(w))
        if total:
            ray = np.repeat(np.arange(w.shape[0]), n_i)
            start = np.cumsum(n_i) - n_i
            t = (np.arange(total) - start[ray] + 0.5) * step
            unit = d / np.maximum(dist, 1e-9)[:, None]
            samples = pose[:2] + unit[ray] * t[:, None]
            pending_pass.append(flat(samples))
        pending += total + w.shape[0]
        if pending >= _BATCH:
            flush()
    flush()
    # A beam's samples may cross a cell several times; a cell it ends in is not also passed.
    reached = hits + passes
    cells = np.full(size, UNKNOWN, dtype=np.int8)
    cells[reached > 0] = FREE
    cells[(hits > 0) & (hits >= OCCUPIED_SHARE * reached)] = OCCUPIED
    return OccupancyGrid(cells.reshape(rows, cols), resolution_m, (float(lo[0]), float(lo[1]), 0.0))
