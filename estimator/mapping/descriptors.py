"""Place recognition without a pose: pairs of corners hashed by their distance and angles.

Two corners of one scan and the line between them make a shape that no rigid motion changes:
the distance d between them, and for each corner the angle φ between the pair's direction and
the corner's bisector (the mean of its two lines' normals, which point away from the sensor
side and so turn with the scan). A keyframe contributes every pair within `MAX_PAIR_M`, filed
by d. A query scan's pairs look up those within the tolerances; each hit is one rigid
transform (the paper's two-corner solve), and hits of one keyframe that agree on the
transform vote for it. A place is a keyframe with enough agreeing votes, and the vote gives
the initial guess for the registration that verifies it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimator.corners import Corners
from estimator.scan import FloatArray

# Pairs closer than this carry too little lever for the rotation; farther, too few are seen twice.
MIN_PAIR_M = 0.5
MAX_PAIR_M = 12.0
# Tolerances of a match: distance and each corner's angle (noise of a few cm and a degree or two
# on each corner, with margin).
DIST_TOL_M = 0.08
ANGLE_TOL_RAD = math.radians(8.0)
CORNER_ANGLE_TOL_RAD = math.radians(10.0)
# Hits of one keyframe agree when their transforms fall in the same cell of this size.
VOTE_CELL_M = 0.25
VOTE_CELL_RAD = math.radians(4.0)


@dataclass(frozen=True, slots=True, eq=False)
class PairDescriptors:
    """All ordered corner pairs (i, j) of one scan with their invariants.

    Attributes:
        i, j: (p,) corner indices.
        dist_m: (p,) ‖c_j − c_i‖.
        phi_i, phi_j: (p,) angle from the direction i→j to corner i's (j's) bisector, in (−π, π].
        angle_i, angle_j: (p,) the corners' own angles between their lines.
    """

    i: np.ndarray
    j: np.ndarray
    dist_m: FloatArray
    phi_i: FloatArray
    phi_j: FloatArray
    angle_i: FloatArray
    angle_j: FloatArray

    def __len__(self) -> int:
        return int(self.i.shape[0])


def bisectors_rad(corners: Corners) -> FloatArray:
    """(m,) the direction of each corner's bisector: the mean of its two line normals."""
    a = corners.alpha_rad
    return np.asarray(np.arctan2(np.sin(a).sum(axis=1), np.cos(a).sum(axis=1)))


def describe(xy: FloatArray, bisector_rad: FloatArray, angle_rad: FloatArray) -> PairDescriptors:
    """The pair descriptors of corners at `xy` (m, 2) with bisectors and angles (m,)."""
    m = xy.shape[0]
    ii, jj = np.nonzero(~np.eye(m, dtype=bool))
    d = xy[jj] - xy[ii]
    dist = np.hypot(d[:, 0], d[:, 1])
    keep = (dist >= MIN_PAIR_M) & (dist <= MAX_PAIR_M)
    ii, jj, d, dist = ii[keep], jj[keep], d[keep], dist[keep]
    heading = np.arctan2(d[:, 1], d[:, 0])
    return PairDescriptors(
        ii,
        jj,
        dist,
        _wrap(bisector_rad[ii] - heading),
        _wrap(bisector_rad[jj] - heading),
        angle_rad[ii],
        angle_rad[jj],
    )


@dataclass(frozen=True, slots=True, eq=False)
class Place:
    """A recognised place: keyframe `key` with `votes` agreeing corner pairs, and the pose
    `x` (x, y, θ) of the query scan in that keyframe's frame that they agree on."""

    key: int
    x: FloatArray
    votes: int


class PlaceIndex:
    """Corner pairs of many keyframes, looked up by shape (see the module doc).

    Keyframes are added with `add`; `freeze` sorts the table for `query` (adding after a
    freeze re-sorts on the next query).
    """

    def __init__(self) -> None:
        self._parts: list[tuple[int, FloatArray, PairDescriptors]] = []
        self._table: dict[str, np.ndarray] | None = None

    def add(
        self, key: int, xy: FloatArray, bisector_rad: FloatArray, angle_rad: FloatArray
    ) -> None:
        """File the corners of keyframe `key` (its own frame)."""
        desc = describe(xy, bisector_rad, angle_rad)
        if len(desc):
            self._parts.append((key, xy, desc))
            self._table = None

    def _frozen(self) -> dict[str, np.ndarray]:
        if self._table is None:
            if not self._parts:
                self._table = {"dist": np.zeros(0)}
                return self._table
            cols: dict[str, list[np.ndarray]] = {
                k: [] for k in ("dist", "phi_i", "phi_j", "ang_i", "ang_j", "key", "xi", "xj")
            }
            for key, xy, d in self._parts:
                cols["dist"].append(d.dist_m)
                cols["phi_i"].append(d.phi_i)
                cols["phi_j"].append(d.phi_j)
                cols["ang_i"].append(d.angle_i)
                cols["ang_j"].append(d.angle_j)
                cols["key"].append(np.full(len(d), key))
                cols["xi"].append(xy[d.i])
                cols["xj"].append(xy[d.j])
            table = {k: np.concatenate(v) for k, v in cols.items()}
            order = np.argsort(table["dist"], kind="stable")
            self._table = {k: v[order] for k, v in table.items()}
        return self._table

    def query(
        self,
        xy: FloatArray,
        bisector_rad: FloatArray,
        angle_rad: FloatArray,
        *,
        min_votes: int = 3,
        max_places: int = 3,
        exclude: set[int] | None = None,
    ) -> list[Place]:
        """The keyframes whose corners the query's (its own frame) match, best first."""
        table = self._frozen()
        desc = describe(xy, bisector_rad, angle_rad)
        if not len(desc) or table["dist"].size == 0:
            return []
        dist = table["dist"]
        lo = np.searchsorted(dist, desc.dist_m - DIST_TOL_M)
        hi = np.searchsorted(dist, desc.dist_m + DIST_TOL_M)
        q_idx: list[np.ndarray] = []
        r_idx: list[np.ndarray] = []
        for p, (a, b) in enumerate(zip(lo.tolist(), hi.tolist(), strict=True)):
            if b <= a:
                continue
            sl = slice(a, b)
            ok = (
                (np.abs(_wrap(table["phi_i"][sl] - desc.phi_i[p])) < ANGLE_TOL_RAD)
                & (np.abs(_wrap(table["phi_j"][sl] - desc.phi_j[p])) < ANGLE_TOL_RAD)
                & (np.abs(table["ang_i"][sl] - desc.angle_i[p]) < CORNER_ANGLE_TOL_RAD)
                & (np.abs(table["ang_j"][sl] - desc.angle_j[p]) < CORNER_ANGLE_TOL_RAD)
            )
            hit = np.flatnonzero(ok) + a
            if hit.size:
                r_idx.append(hit)
                q_idx.append(np.full(hit.size, p))
        if not r_idx:
            return []
        r = np.concatenate(r_idx)
        q = np.concatenate(q_idx)
        keys = table["key"][r]
        if exclude:
            keep = ~np.isin(keys, np.fromiter(exclude, dtype=np.int64))
            r, q, keys = r[keep], q[keep], keys[keep]
            if r.size == 0:
                return []
        # Each hit's transform: the query pair's direction turned onto the reference's.
        qi, qj = xy[desc.i[q]], xy[desc.j[q]]
        ri, rj = table["xi"][r], table["xj"][r]
        dq, dr = qj - qi, rj - ri
        theta = _wrap(np.arctan2(dr[:, 1], dr[:, 0]) - np.arctan2(dq[:, 1], dq[:, 0]))
        c, s = np.cos(theta), np.sin(theta)
        # The pair's midpoint, moved: less sensitive to either corner's noise than one corner.
        mq, mr = 0.5 * (qi + qj), 0.5 * (ri + rj)
        tx = mr[:, 0] - (c * mq[:, 0] - s * mq[:, 1])
        ty = mr[:, 1] - (s * mq[:, 0] + c * mq[:, 1])
        cells = np.column_stack(
            (
                keys,
                np.floor(tx / VOTE_CELL_M),
                np.floor(ty / VOTE_CELL_M),
                np.floor(theta / VOTE_CELL_RAD),
            )
        ).astype(np.int64)
        uniq, inverse, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
        order = np.argsort(-counts, kind="stable")
        places: list[Place] = []
        seen: set[int] = set()
        for u in order.tolist():
            if counts[u] < min_votes or len(places) >= max_places:
                break
            key = int(uniq[u, 0])
            if key in seen:
                continue
            seen.add(key)
            members = inverse.reshape(-1) == u
            th = math.atan2(
                float(np.sin(theta[members]).mean()), float(np.cos(theta[members]).mean())
            )
            x = np.array([float(tx[members].mean()), float(ty[members].mean()), th])
            places.append(Place(key, x, int(counts[u])))
        return places


def _wrap(a: FloatArray) -> FloatArray:
    return np.asarray(np.remainder(a + math.pi, math.tau) - math.pi)
