"""Global localisation: candidate poses from corner pairs, hashed as the paper's two-corner solve.

A corner here is a position with its two arms (the directions along its two walls, away from
it), so it has an orientation: the bisector of the arms. Two corners a, b seen in a scan fix a
pose (the paper's two-corner solve: the chord a→b turned onto the map's, then the midpoints
matched), and their shape relative to the chord does not depend on the pose: the key is the
chord's length, each bisector's angle to the chord and each corner's opening. The map's
corner pairs sorted by chord length are the hash table; a scan's pairs look up the map's with
the same key, each match a candidate pose, and the candidates vote in (x, y, θ) bins: the true
pose collects the votes of every consistent pair, a wrong match scatters.

The map's corners are found the way a scan's are: virtual scans are cast through the map's
occupancy grid from a lattice of free positions and their corners extracted by the estimator's
own feature extraction (`estimator.features.extract`), so a grid-only map has corners exactly
like a vector map's, and the corners that count are those a lidar actually detects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimator.features import Features, extract
from estimator.mapping.model import FREE, OCCUPIED, Map
from estimator.params import RobustParams
from estimator.scan import FloatArray


@dataclass(frozen=True, slots=True)
class RelocaliseParams:
    """Corner hashing and voting.

    Attributes:
        virtual_step_m: the lattice of virtual scan positions over the free space.
        virtual_beams: beams of a virtual scan (full turn).
        virtual_range_m: a virtual scan's range.
        clearance_m: a virtual position keeps this far from occupied cells.
        corner_range_m: corners farther than this from a (virtual or real) sensor are not
            used: their arms are short and sparse.
        arm_radius_m: a corner's arms are judged on the scan points within this radius.
        merge_m: map corners closer than this (same orientation) are one.
        pair_min_m, pair_max_m: chord lengths hashed (a short chord fixes the rotation
            poorly; a lidar sees no farther).
        chord_tol_m: a scan pair matches map pairs of chord length within this.
        angle_tol_rad: bisector-to-chord angles and openings agree within this.
        bin_m, bin_rad: the vote's bins.
        max_candidates: poses returned per scan, best voted first.
    """

    virtual_step_m: float = 2.0
    virtual_beams: int = 360
    virtual_range_m: float = 8.0
    clearance_m: float = 0.35
    corner_range_m: float = 8.0
    arm_radius_m: float = 0.4
    merge_m: float = 0.12
    pair_min_m: float = 0.6
    pair_max_m: float = 14.0
    chord_tol_m: float = 0.08
    angle_tol_rad: float = math.radians(12.0)
    bin_m: float = 0.3
    bin_rad: float = math.radians(4.0)
    max_candidates: int = 8


@dataclass(frozen=True, slots=True, eq=False)
class OrientedCorners:
    """Corners with orientation.

    Attributes:
        xy: (m, 2) positions.
        bisector_rad: (m,) direction of the arms' bisector.
        opening_rad: (m,) angle between the two arms, in (0, π).
    """

    xy: FloatArray
    bisector_rad: FloatArray
    opening_rad: FloatArray

    def __len__(self) -> int:
        return int(self.xy.shape[0])


@dataclass(frozen=True, slots=True, eq=False)
class CornerHash:
    """The map's corner pairs, sorted by chord length.

    Attributes:
        corners: the map's corners.
        chord_m: (p,) sorted chord lengths.
        first, second: (p,) the pair's corners (ordered: both orders are stored).
        beta_first, beta_second: (p,) each bisector's angle to the chord first → second.
        chord_rad: (p,) the chord's direction in the map.
    """

    corners: OrientedCorners
    chord_m: FloatArray
    first: np.ndarray
    second: np.ndarray
    beta_first: FloatArray
    beta_second: FloatArray
    chord_rad: FloatArray

    @staticmethod
    def build(map_: Map, params: RelocaliseParams | None = None) -> CornerHash:
        """Find the map's corners (virtual scans) and hash their pairs."""
        prm = params if params is not None else RelocaliseParams()
        corners = map_corners(map_, prm)
        xy = corners.xy
        firsts, seconds = [], []
        for start in range(0, len(xy), 512):
            block = xy[start : start + 512]
            d = np.hypot(block[:, None, 0] - xy[None, :, 0], block[:, None, 1] - xy[None, :, 1])
            i, j = np.nonzero((d >= prm.pair_min_m) & (d <= prm.pair_max_m))
            firsts.append(i + start)
            seconds.append(j)
        first = np.concatenate(firsts) if firsts else np.zeros(0, np.intp)
        second = np.concatenate(seconds) if seconds else np.zeros(0, np.intp)
        delta = xy[second] - xy[first]
        chord = np.hypot(delta[:, 0], delta[:, 1])
        phi = np.arctan2(delta[:, 1], delta[:, 0])
        order = np.argsort(chord, kind="stable")
        first, second, chord, phi = first[order], second[order], chord[order], phi[order]
        b = corners.bisector_rad
        return CornerHash(
            corners,
            chord,
            first,
            second,
            _wrap(b[first] - phi),
            _wrap(b[second] - phi),
            phi,
        )

    def candidates(
        self, scan: OrientedCorners, params: RelocaliseParams
    ) -> tuple[FloatArray, FloatArray]:
        """Voted candidate poses (k, 3) of the laser in the map, and their votes (k,)."""
        m = len(scan)
        if m < 2 or len(self.chord_m) == 0:
            return np.zeros((0, 3)), np.zeros(0)
        i, j = np.triu_indices(m, 1)
        delta = scan.xy[j] - scan.xy[i]
        chord = np.hypot(delta[:, 0], delta[:, 1])
        keep = (chord >= params.pair_min_m) & (chord <= params.pair_max_m)
        i, j, delta, chord = i[keep], j[keep], delta[keep], chord[keep]
        if i.size == 0:
            return np.zeros((0, 3)), np.zeros(0)
        phi = np.arctan2(delta[:, 1], delta[:, 0])
        lo = np.searchsorted(self.chord_m, chord - params.chord_tol_m)
        hi = np.searchsorted(self.chord_m, chord + params.chord_tol_m)
        count = hi - lo
        total = int(count.sum())
        if total == 0:
            return np.zeros((0, 3)), np.zeros(0)
        pair = np.repeat(np.arange(i.size), count)
        starts = np.cumsum(count) - count
        entry = np.arange(total) - np.repeat(starts - lo, count)
        b = scan.bisector_rad
        tol = params.angle_tol_rad
        ok = np.abs(_wrap(self.beta_first[entry] - _wrap(b[i] - phi)[pair])) < tol
        ok &= np.abs(_wrap(self.beta_second[entry] - _wrap(b[j] - phi)[pair])) < tol
        mo = self.corners.opening_rad
        ok &= np.abs(mo[self.first[entry]] - scan.opening_rad[i][pair]) < tol
        ok &= np.abs(mo[self.second[entry]] - scan.opening_rad[j][pair]) < tol
        entry, pair = entry[ok], pair[ok]
        if entry.size == 0:
            return np.zeros((0, 3)), np.zeros(0)
        theta = _wrap(self.chord_rad[entry] - phi[pair])
        c, s = np.cos(theta), np.sin(theta)
        mid_scan = 0.5 * (scan.xy[i] + scan.xy[j])[pair]
        mxy = self.corners.xy
        mid_map = 0.5 * (mxy[self.first[entry]] + mxy[self.second[entry]])
        tx = mid_map[:, 0] - (c * mid_scan[:, 0] - s * mid_scan[:, 1])
        ty = mid_map[:, 1] - (s * mid_scan[:, 0] + c * mid_scan[:, 1])
        return _vote(tx, ty, theta, pair, params)


def _vote(
    tx: FloatArray, ty: FloatArray, theta: FloatArray, pair: np.ndarray, prm: RelocaliseParams
) -> tuple[FloatArray, FloatArray]:
    """The best bins of the candidates: each counts the scan pairs voting in it or beside it
    (a pose on a bin's edge splits its votes), a pair once per bin."""
    bx = np.floor(tx / prm.bin_m).astype(np.int64)
    by = np.floor(ty / prm.bin_m).astype(np.int64)
    bt = np.floor(np.mod(theta, math.tau) / prm.bin_rad).astype(np.int64)
    n_t = math.ceil(math.tau / prm.bin_rad)
    # One vote per (bin, scan pair): a pair matching many map pairs in one bin is one witness.
    key = ((bx + (1 << 20)) << 42) | ((by + (1 << 20)) << 21) | bt
    pk = np.unique(np.column_stack((key, pair)), axis=0)[:, 0]
    keys, votes = np.unique(pk, return_counts=True)
    # Votes of the 3×3×3 neighbourhood (bins are coarse: a true pose near an edge).
    kx = (keys >> 42) - (1 << 20)
    ky = ((keys >> 21) & ((1 << 21) - 1)) - (1 << 20)
    kt = keys & ((1 << 21) - 1)
    total = votes.astype(np.float64).copy()
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dt in (-1, 0, 1):
                if dx == dy == dt == 0:
                    continue
                nk = ((kx + dx + (1 << 20)) << 42) | ((ky + dy + (1 << 20)) << 21)
                nk |= (kt + dt) % n_t
                pos = np.minimum(np.searchsorted(keys, nk), len(keys) - 1)
                total += np.where(keys[pos] == nk, votes[pos], 0) * 0.5
    best = np.argsort(-total, kind="stable")
    poses: list[tuple[float, float, float]] = []
    scores: list[float] = []
    taken: list[tuple[int, int, int]] = []
    for b in best:
        if len(poses) >= prm.max_candidates:
            break
        cell = (int(kx[b]), int(ky[b]), int(kt[b]))
        if any(
            abs(cell[0] - t[0]) <= 1
            and abs(cell[1] - t[1]) <= 1
            and min(abs(cell[2] - t[2]), n_t - abs(cell[2] - t[2])) <= 1
            for t in taken
        ):
            continue
        taken.append(cell)
        members = key == keys[b]
        th = float(np.angle(np.exp(1j * theta[members]).mean()))
        poses.append((float(tx[members].mean()), float(ty[members].mean()), th))
        scores.append(float(total[b]))
    return np.array(poses).reshape(-1, 3), np.array(scores)


def _wrap(a: FloatArray) -> FloatArray:
    return np.asarray(np.remainder(a + math.pi, math.tau) - math.pi)


def oriented_corners(
    features: Features, max_range_m: float, arm_radius_m: float
) -> OrientedCorners:
    """The corners of one scan's features with their arms' bisector (laser frame)."""
    c = features.corners
    if len(c) == 0:
        return OrientedCorners(np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    xy = features.xy
    keep = np.hypot(c.xy[:, 0], c.xy[:, 1]) <= max_range_m
    # Each line's direction, signed to point along the arm (away from the corner): the side
    # where the scan's points near the corner lie.
    dirs = np.stack((-np.sin(c.alpha_rad), np.cos(c.alpha_rad)), axis=-1)  # (m, 2, 2)
    bis = np.zeros(len(c))
    opening = np.zeros(len(c))
    for k in np.flatnonzero(keep):
        off = xy - c.xy[k]
        near = off[np.hypot(off[:, 0], off[:, 1]) <= arm_radius_m]
        if len(near) < 4:
            keep[k] = False
            continue
        arms = []
        for d in dirs[k]:
            along = near @ d
            across = np.abs(near @ np.array([-d[1], d[0]]))
            on = across < 0.03
            if on.sum() < 2:
                break
            side = float(np.sign(np.median(along[on])))
            if side == 0.0:
                break
            arms.append(side * d)
        if len(arms) < 2:
            keep[k] = False
            continue
        a, b = arms
        s = a + b
        bis[k] = math.atan2(float(s[1]), float(s[0]))
        opening[k] = math.acos(max(-1.0, min(1.0, float(a @ b))))
    return OrientedCorners(c.xy[keep], bis[keep], opening[keep])


def map_corners(map_: Map, params: RelocaliseParams) -> OrientedCorners:
    """The corners a lidar detects in the map, from virtual scans over its free space."""
    grid = map_.grid
    occ = grid.cells == OCCUPIED
    rows, cols = occ.shape
    res = grid.resolution_m
    x0, y0, yaw = grid.origin
    if not occ.any():
        return OrientedCorners(np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    # Clearance from an integral image of the occupied cells.
    integral = np.zeros((rows + 1, cols + 1), np.int64)
    integral[1:, 1:] = np.cumsum(np.cumsum(occ, axis=0), axis=1)
    half = max(math.ceil(params.clearance_m / res), 1)
    step = max(round(params.virtual_step_m / res), 1)
    mesh_r, mesh_c = np.meshgrid(
        np.arange(half, rows - half, step), np.arange(half, cols - half, step)
    )
    rr, cc = mesh_r.reshape(-1), mesh_c.reshape(-1)
    box = (
        integral[rr + half + 1, cc + half + 1]
        - integral[rr - half, cc + half + 1]
        - integral[rr + half + 1, cc - half]
        + integral[rr - half, cc - half]
    )
    free = (box == 0) & (grid.cells[rr, cc] == FREE)
    rr, cc = rr[free], cc[free]
    prm = RobustParams()
    angles = np.linspace(-math.pi, math.pi, params.virtual_beams, endpoint=False)
    spacing = math.tau / params.virtual_beams
    found_xy, found_b, found_o = [], [], []
    for r, c in zip(rr.tolist(), cc.tolist(), strict=True):
        # The sensor in grid coordinates (the grid's own axes, then rotated by its yaw).
        u, v = (c + 0.5) * res, (r + 0.5) * res
        ranges = _cast(occ, u, v, angles, res, params.virtual_range_m)
        ok = np.isfinite(ranges)
        if ok.sum() < 0.5 * len(ranges):
            continue  # outside the building, or in a hall too wide to see: no corners here
        pts = np.column_stack((ranges[ok] * np.cos(angles[ok]), ranges[ok] * np.sin(angles[ok])))
        feats = extract(pts, angles[ok], spacing, prm.segments, prm.corners, prm.range_sigma_m)
        oc = oriented_corners(feats, params.corner_range_m, params.arm_radius_m)
        if len(oc):
            found_xy.append(oc.xy + np.array([u, v]))
            found_b.append(oc.bisector_rad)
            found_o.append(oc.opening_rad)
    if not found_xy:
        return OrientedCorners(np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    xy = np.concatenate(found_xy)
    bis = np.concatenate(found_b)
    opening = np.concatenate(found_o)
    xy, bis, opening = _merge(xy, bis, opening, params.merge_m)
    cy, sy = math.cos(yaw), math.sin(yaw)
    world = np.column_stack(
        (x0 + cy * xy[:, 0] - sy * xy[:, 1], y0 + sy * xy[:, 0] + cy * xy[:, 1])
    )
    return OrientedCorners(world, np.asarray(_wrap(bis + yaw)), opening)


def _merge(
    xy: FloatArray, bis: FloatArray, opening: FloatArray, merge_m: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One corner per cluster of detections (same place, same orientation), averaged."""
    sector = np.floor(np.mod(bis + math.pi / 4, math.tau) / (math.pi / 2)).astype(np.int64)
    label = np.full(len(xy), -1)
    n = 0
    order = np.lexsort((xy[:, 1], xy[:, 0]))
    for k in order.tolist():
        if label[k] >= 0:
            continue
        near = (np.abs(xy[:, 0] - xy[k, 0]) <= merge_m) & (np.abs(xy[:, 1] - xy[k, 1]) <= merge_m)
        near &= (sector == sector[k]) & (label < 0)
        label[near] = n
        n += 1
    out_xy = np.zeros((n, 2))
    np.add.at(out_xy, label, xy)
    counts = np.bincount(label, minlength=n).astype(np.float64)
    out_xy /= counts[:, None]
    z = np.zeros(n, complex)
    np.add.at(z, label, np.exp(1j * bis))
    out_o = np.bincount(label, weights=opening, minlength=n) / counts
    # A corner seen once only may be a virtual artefact (a raster staircase); two sightings.
    keep = counts >= 2
    return out_xy[keep], np.angle(z)[keep], out_o[keep]


def _cast(
    occ: np.ndarray, u: float, v: float, angles: FloatArray, res: float, max_range_m: float
) -> FloatArray:
    """Range along each ray from (u, v) (grid axes) to its first occupied cell's boundary;
    inf where none is within `max_range_m`."""
    rows, cols = occ.shape
    step = res
    t = np.arange(1, int(max_range_m / step) + 1) * step
    dx, dy = np.cos(angles), np.sin(angles)
    c = np.floor((u + dx[:, None] * t) / res).astype(np.intp)
    r = np.floor((v + dy[:, None] * t) / res).astype(np.intp)
    inside = (c >= 0) & (c < cols) & (r >= 0) & (r < rows)
    hit = np.zeros(c.shape, bool)
    hit[inside] = occ[r[inside], c[inside]]
    any_hit = hit.any(axis=1)
    first = hit.argmax(axis=1)
    rows_i = np.arange(len(angles))
    hc, hr = c[rows_i, first], r[rows_i, first]
    # Where the ray enters that cell (slab method): the surface, not the sample behind it.
    with np.errstate(divide="ignore", invalid="ignore"):
        tx1, tx2 = (hc * res - u) / dx, ((hc + 1) * res - u) / dx
        ty1, ty2 = (hr * res - v) / dy, ((hr + 1) * res - v) / dy
    t_enter = np.maximum(np.minimum(tx1, tx2), np.minimum(ty1, ty2))
    t_enter = np.where(np.isfinite(t_enter), t_enter, t[first])
    return np.where(any_hit, np.maximum(t_enter, 0.0), np.inf)
