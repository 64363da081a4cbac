"""The map as a registration reference: every map point's constraint, found by a raster lookup.

Tracking registers each scan against the map at the predicted pose. A keyframe's projective
`LineIndex` does not apply (the map is not one viewpoint), so the map is indexed in its own
frame: a raster of `resolution_m` cells covering the map, each holding the nearest map
primitive within `max_assoc_m` (found once by jump flooding). A primitive is a constraint as in
`LineIndex`: a map line (the point's residual along its normal), or, for a map with a grid
only (or grid cells no line explains: clutter), an occupied cell with the normal of its
straight neighbourhood, or the cell itself in both axes where the neighbourhood is not straight.
A lookup is then one `take` per point, whatever the map's size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimator.mapping.model import Map
from estimator.scan import FloatArray

# Rows of `MapIndex.table`: normal (nx, ny), ρ along it, the second (y) residual's ρ₂ and
# weight w₂ (1 for a point constraint, else 0), the primitive's weight.
COL_NX, COL_NY, COL_RHO, COL_RHO2, COL_W2, COL_W = range(6)
N_COLS = 6


@dataclass(frozen=True, slots=True)
class MapIndexParams:
    """How a map is indexed.

    Attributes:
        resolution_m: side of a lookup cell (association is to the nearest primitive of the
            cell's centre: finer than the scan's point spacing at a few metres).
        max_assoc_m: cells farther than this from every primitive look up nothing (the
            widest registration gate).
        sample_m: a map line is sampled this finely for the nearest-primitive search.
        clutter_m: occupied grid cells farther than this from every map line are primitives
            too (what the vector layer does not describe: pillars' small faces, clutter).
        normal_radius_m: a grid cell's neighbours within this radius fit its normal ...
        planarity: ... when straight (smaller eigenvalue below this share of the larger).
    """

    resolution_m: float = 0.05
    max_assoc_m: float = 0.6
    sample_m: float = 0.02
    clutter_m: float = 0.1
    normal_radius_m: float = 0.16
    planarity: float = 0.15


@dataclass(frozen=True, slots=True, eq=False)
class MapIndex:
    """A map's registration primitives and their lookup raster.

    Attributes:
        table: (6, k + 1) each primitive's constraint (rows `COL_*`); the last column is the
            sentinel (weight 0) that cells with nothing near look up.
        cells: (rows, cols) int32 primitive of each lookup cell (k for none).
        origin_xy: map-frame position of the lookup raster's lower-left corner.
        resolution_m: side of a lookup cell.
        n_lines: primitives 0 .. n_lines − 1 are map lines, the rest grid cells.
    """

    table: FloatArray
    cells: np.ndarray
    origin_xy: tuple[float, float]
    resolution_m: float
    n_lines: int

    @property
    def n_primitives(self) -> int:
        return int(self.table.shape[1] - 1)

    @staticmethod
    def build(map_: Map, params: MapIndexParams | None = None) -> MapIndex:
        """Index `map_`'s lines (if any) and the occupied cells no line explains."""
        prm = params if params is not None else MapIndexParams()
        lines = np.asarray(map_.lines, dtype=np.float64).reshape(-1, 4)
        length = np.hypot(lines[:, 2] - lines[:, 0], lines[:, 3] - lines[:, 1])
        lines = lines[np.isfinite(length) & (length > 1e-6)]
        length = np.hypot(lines[:, 2] - lines[:, 0], lines[:, 3] - lines[:, 1])
        # Line samples (each tagged with its line) and the line constraints.
        n_samples = np.maximum(np.ceil(length / prm.sample_m).astype(np.int64), 1) + 1
        line_of = np.repeat(np.arange(len(lines)), n_samples)
        offsets = np.cumsum(n_samples) - n_samples
        u = (np.arange(int(n_samples.sum())) - np.repeat(offsets, n_samples)) / np.repeat(
            n_samples - 1, n_samples
        )
        seg = lines[line_of]
        line_xy = seg[:, :2] + u[:, None] * (seg[:, 2:] - seg[:, :2])
        direction = (lines[:, 2:] - lines[:, :2]) / np.maximum(length, 1e-12)[:, None]
        normal = np.column_stack((-direction[:, 1], direction[:, 0]))
        line_table = np.zeros((N_COLS, len(lines)))
        line_table[COL_NX], line_table[COL_NY] = normal.T
        line_table[COL_RHO] = np.sum(normal * lines[:, :2], axis=1)
        line_table[COL_W] = 1.0
        # Grid cells: all occupied ones for a grid-only map, else those no line is near.
        cell_xy = map_.grid.occupied_xy()
        if len(cell_xy) and len(lines):
            near = _nearest_within(line_xy, cell_xy, prm.clutter_m, prm.resolution_m)
            cell_xy = cell_xy[near < 0]
        cell_table = _cell_constraints(map_, cell_xy, prm)
        samples = np.concatenate((line_xy, cell_xy))
        owner = np.concatenate((line_of, len(lines) + np.arange(len(cell_xy))))
        table = np.concatenate((line_table, cell_table, np.zeros((N_COLS, 1))), axis=1)
        k = table.shape[1] - 1
        if len(samples) == 0:
            return MapIndex(table, np.full((1, 1), k, np.int32), (0.0, 0.0), prm.resolution_m, 0)
        res = prm.resolution_m
        margin = prm.max_assoc_m + res
        x0 = float(samples[:, 0].min()) - margin
        y0 = float(samples[:, 1].min()) - margin
        cols = math.ceil((float(samples[:, 0].max()) + margin - x0) / res)
        rows = math.ceil((float(samples[:, 1].max()) + margin - y0) / res)
        nearest = _jump_flood(samples, (x0, y0), res, rows, cols, prm.max_assoc_m)
        cells = np.where(nearest >= 0, owner[np.maximum(nearest, 0)], k).astype(np.int32)
        return MapIndex(table, cells, (x0, y0), res, len(lines))

    def lookup(self, xy: FloatArray) -> FloatArray:
        """(6, n) the constraint of the primitive nearest each map-frame point (the sentinel's,
        of weight 0, beyond `max_assoc_m` or off the raster)."""
        rows, cols = self.cells.shape
        c = np.floor((xy[:, 0] - self.origin_xy[0]) / self.resolution_m)
        r = np.floor((xy[:, 1] - self.origin_xy[1]) / self.resolution_m)
        inside = (c >= 0) & (c < cols) & (r >= 0) & (r < rows)
        flat = np.where(inside, r * cols + c, 0).astype(np.intp)
        prim = np.where(inside, self.cells.reshape(-1).take(flat), self.n_primitives)
        return self.table.take(prim, axis=1)


def _cell_constraints(map_: Map, cell_xy: FloatArray, prm: MapIndexParams) -> FloatArray:
    """The constraints of occupied cells: the normal of their straight neighbourhood (through
    its centroid), else the cell centre in both axes."""
    table = np.zeros((N_COLS, len(cell_xy)))
    if len(cell_xy) == 0:
        return table
    # Neighbours among ALL occupied cells (a clutter cell beside a wall sees the wall too).
    every = map_.grid.occupied_xy()
    res = max(map_.grid.resolution_m, 1e-3)
    radius = max(prm.normal_radius_m, 1.5 * res)
    sx = np.zeros(len(cell_xy))
    sy, sxx, sxy, syy, count = (np.zeros(len(cell_xy)) for _ in range(5))
    key_every, shape, lo = _cell_keys(every, res)
    order = np.argsort(key_every)
    sorted_keys = key_every[order]
    span = math.ceil(radius / res)
    base = np.floor((cell_xy - lo) / res).astype(np.int64)
    for dr in range(-span, span + 1):
        for dc in range(-span, span + 1):
            if (dr * dr + dc * dc) * res * res > radius * radius:
                continue
            rr, cc = base[:, 1] + dr, base[:, 0] + dc
            ok = (rr >= 0) & (rr < shape[0]) & (cc >= 0) & (cc < shape[1])
            key = np.where(ok, rr * shape[1] + cc, -1)
            pos = np.searchsorted(sorted_keys, key)
            pos = np.minimum(pos, len(sorted_keys) - 1)
            hit = ok & (sorted_keys[pos] == key)
            p = every[order[pos]]
            dx, dy = p[:, 0] - cell_xy[:, 0], p[:, 1] - cell_xy[:, 1]
            w = hit.astype(np.float64)
            count += w
            sx += w * dx
            sy += w * dy
            sxx += w * dx * dx
            sxy += w * dx * dy
            syy += w * dy * dy
    n = np.maximum(count, 1.0)
    mx, my = sx / n, sy / n
    cxx, cxy, cyy = sxx / n - mx * mx, sxy / n - mx * my, syy / n - my * my
    half_trace = 0.5 * (cxx + cyy)
    root = np.sqrt(np.maximum(0.25 * (cxx - cyy) ** 2 + cxy * cxy, 0.0))
    small, large = half_trace - root, half_trace + root
    straight = (count >= 3) & (small < prm.planarity * np.maximum(large, 1e-12))
    # The normal is the eigenvector of the smaller eigenvalue: perpendicular to the major axis.
    major = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
    nx, ny = -np.sin(major), np.cos(major)
    centroid_x, centroid_y = cell_xy[:, 0] + mx, cell_xy[:, 1] + my
    table[COL_NX] = np.where(straight, nx, 1.0)
    table[COL_NY] = np.where(straight, ny, 0.0)
    table[COL_RHO] = np.where(straight, nx * centroid_x + ny * centroid_y, cell_xy[:, 0])
    table[COL_RHO2] = np.where(straight, 0.0, cell_xy[:, 1])
    table[COL_W2] = np.where(straight, 0.0, 1.0)
    table[COL_W] = 1.0
    return table


def _cell_keys(xy: FloatArray, res: float) -> tuple[np.ndarray, tuple[int, int], FloatArray]:
    lo = xy.min(axis=0) - 2 * res if len(xy) else np.zeros(2)
    rc = np.floor((xy - lo) / res).astype(np.int64)
    shape = (int(rc[:, 1].max()) + 3, int(rc[:, 0].max()) + 3) if len(xy) else (1, 1)
    return rc[:, 1] * shape[1] + rc[:, 0], shape, lo


def _nearest_within(
    ref_xy: FloatArray, query_xy: FloatArray, radius_m: float, res_m: float
) -> np.ndarray:
    """Index of a reference point within `radius_m` of each query point (−1 for none),
    through a jump-flooded raster of the reference points."""
    margin = radius_m + res_m
    lo = np.minimum(ref_xy.min(axis=0), query_xy.min(axis=0)) - margin
    hi = np.maximum(ref_xy.max(axis=0), query_xy.max(axis=0)) + margin
    cols = math.ceil((hi[0] - lo[0]) / res_m)
    rows = math.ceil((hi[1] - lo[1]) / res_m)
    nearest = _jump_flood(ref_xy, (float(lo[0]), float(lo[1])), res_m, rows, cols, 2 * radius_m)
    c = np.clip(((query_xy[:, 0] - lo[0]) / res_m).astype(np.intp), 0, cols - 1)
    r = np.clip(((query_xy[:, 1] - lo[1]) / res_m).astype(np.intp), 0, rows - 1)
    found = nearest[r, c]
    p = ref_xy[np.maximum(found, 0)]
    d = np.hypot(p[:, 0] - query_xy[:, 0], p[:, 1] - query_xy[:, 1])
    return np.where((found >= 0) & (d <= radius_m), found, -1)


def _jump_flood(
    seeds_xy: FloatArray,
    origin_xy: tuple[float, float],
    res_m: float,
    rows: int,
    cols: int,
    max_m: float,
) -> np.ndarray:
    """(rows, cols) index of the seed nearest each cell's centre, −1 beyond `max_m`.

    Jump flooding (Rong & Tan 2006): each pass offers every cell its neighbours' seeds at a
    halving step; a few whole-raster passes give the nearest seed almost everywhere (the rare
    miss is a seed a little farther than the nearest, harmless for association).
    """
    x0, y0 = origin_xy
    c = np.clip(((seeds_xy[:, 0] - x0) / res_m).astype(np.intp), 0, cols - 1)
    r = np.clip(((seeds_xy[:, 1] - y0) / res_m).astype(np.intp), 0, rows - 1)
    nearest = np.full((rows, cols), -1, np.int64)
    nearest[r, c] = np.arange(len(seeds_xy))
    cx = x0 + (np.arange(cols) + 0.5) * res_m
    cy = y0 + (np.arange(rows) + 0.5) * res_m
    sx = np.append(seeds_xy[:, 0], np.inf)
    sy = np.append(seeds_xy[:, 1], np.inf)

    def dist2(idx: np.ndarray) -> FloatArray:
        dx = sx.take(idx) - cx[None, :]
        dy = sy.take(idx) - cy[:, None]
        return np.asarray(np.where(idx >= 0, dx * dx + dy * dy, np.inf))

    best = dist2(nearest)
    step = 1 << max(math.ceil(math.log2(max(max_m / res_m, 1.0))), 0)
    steps = []
    while step >= 1:
        steps.append(step)
        step //= 2
    for k in [*steps, 1]:
        for dr in (-k, 0, k):
            for dc in (-k, 0, k):
                if dr == 0 and dc == 0:
                    continue
                shifted = np.full_like(nearest, -1)
                dst_r = slice(max(dr, 0), rows + min(dr, 0))
                src_r = slice(max(-dr, 0), rows + min(-dr, 0))
                dst_c = slice(max(dc, 0), cols + min(dc, 0))
                src_c = slice(max(-dc, 0), cols + min(-dc, 0))
                shifted[dst_r, dst_c] = nearest[src_r, src_c]
                d = dist2(shifted)
                better = d < best
                nearest = np.where(better, shifted, nearest)
                best = np.where(better, d, best)
    return np.where(best <= max_m * max_m, nearest, -1)
