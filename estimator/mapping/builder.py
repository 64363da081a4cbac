"""Offline SLAM: the tracker's keyframes, loop closures, a robust pose graph, a map.

`Recorder` watches a `RobustEstimator` run over a log (it changes nothing in it): it keeps
every keyframe the tracker makes and every scan's pose relative to its keyframe. `optimise`
then
  1. links consecutive keyframes (the tracker's relative pose, weighed by re-registering them)
     and each keyframe to the few before it (registered, robust: the chain's local noise
     averages out);
  2. looks for loop closures in passes: keyframes near each other on the current estimate,
     and places recognised by their corners whatever the estimate (`descriptors`); every
     candidate is verified by registration (`closure`);
  3. solves the graph robustly (`graph`) after each pass, so that the next pass looks for
     neighbours on a less drifted estimate.
Every scan's pose is then its keyframe's optimised pose ∘ the tracker's relative pose. The map
frame is the first keyframe's, which is the tracker's first pose: the first pose of the run.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from estimator.keyframe import Keyframe
from estimator.mapping.closure import (
    SEQUENCE_MAX_SIGMA_M,
    verify,
)
from estimator.mapping.descriptors import PlaceIndex, bisectors_rad
from estimator.mapping.graph import (
    CHI2_3DOF_999,
    Edge,
    Robust,
    Solution,
    between,
    compose,
    optimise,
    residuals_chi2,
)
from estimator.params import RobustParams
from estimator.robust import RobustEstimator
from estimator.scan import FloatArray
from estimator.types import PoseEstimate


@dataclass(frozen=True, slots=True)
class MappingParams:
    """The one parameter set of map building (the defaults serve every log).

    Attributes:
        window: each keyframe is also registered against this many keyframes before it ...
        window_m, window_rad: ... kept where it lands this close to the chain's relative pose.
        near_jump_rad: a proximity closure must land within `near_m` and this of its guess.
        near_m: a keyframe within this of another (on the current estimate) is a candidate ...
        near_rad: ... when their headings differ by less than this (a 180° scanner facing
            away sees another scene) ...
        min_path_m: ... and the robot travelled at least this far between them (closer is
            the chain's business).
        per_keyframe: at most this many proximity candidates per keyframe, from distinct
            visits (keyframes within `visit_gap` of each other are one visit).
        visit_gap: see above.
        places: place-recognition candidates per keyframe (corner-pair votes).
        min_votes: a recognised place needs this many agreeing corner pairs.
        submap: a place is the corners of the keyframes this many either side of one.
        pair_span, pair_m, pair_rad: a loop closure is used only if another one, joining
            keyframes within `pair_span` of both its ends, agrees with it round the cycle
            within these (see `consistent_closures`).
        view: a loop closure's search compares its minima over the keyframes this many
            along the chain either side of both ends (`closure.verify`'s `views`).
        passes: closure-search passes, each followed by a solve.
        solve_every: the first pass solves the graph so far every this many keyframes
            (when it found closures).
        robust: the back end's outlier strategy (see `graph.optimise`).
    """

    window: int = 3
    window_m: float = 0.15
    window_rad: float = math.radians(3.0)
    near_jump_rad: float = math.radians(10.0)
    submap: int = 10
    near_m: float = 1.5
    near_rad: float = math.radians(60.0)
    min_path_m: float = 2.0
    per_keyframe: int = 3
    visit_gap: int = 15
    places: int = 2
    min_votes: int = 4
    pair_span: int = 10
    pair_m: float = 0.1
    pair_rad: float = math.radians(2.0)
    view: tuple[int, ...] = (-12, -6, 6, 12)
    passes: int = 3
    solve_every: int = 50
    robust: Robust = "chi2"


@dataclass(slots=True, eq=False)
class Recorder:
    """The keyframes of a tracker's run and each scan's place relative to them.

    Call `observe` with every estimate of `estimator.update`, in order.
    """

    estimator: RobustEstimator
    keyframes: list[Keyframe] = field(default_factory=list)
    lost: list[bool] = field(default_factory=list)  # the keyframe was made by a lost tracker
    scan_keyframe: list[int] = field(default_factory=list)  # -1 before the first keyframe
    scan_rel: list[tuple[float, float, float]] = field(default_factory=list)
    stamps_ns: list[int] = field(default_factory=list)

    def observe(self, estimate: PoseEstimate) -> None:
        """Record one scan's estimate (right after the `update` that produced it)."""
        # The tracker keeps its keyframe private; a keyframe is an immutable record once made,
        # so holding on to it changes nothing in the tracker.
        kf: Keyframe | None = self.estimator._keyframe
        p = estimate.pose
        self.stamps_ns.append(estimate.stamp_ns)
        if kf is None:
            self.scan_keyframe.append(-1)
            self.scan_rel.append((p.x_m, p.y_m, p.theta_rad))
            return
        if not self.keyframes or self.keyframes[-1] is not kf:
            self.keyframes.append(kf)
            self.lost.append(not estimate.updated)
        rel = kf.pose.between(p)
        self.scan_keyframe.append(len(self.keyframes) - 1)
        self.scan_rel.append((rel.x_m, rel.y_m, rel.theta_rad))


@dataclass(frozen=True, slots=True, eq=False)
class SlamResult:
    """The optimised run.

    Attributes:
        keyframes: the recorder's keyframes (features in their own frames).
        keyframe_poses: (k, 3) optimised keyframe poses in the map frame.
        scan_poses: (n, 3) every scan's optimised pose.
        edges: the graph's edges; `solution.kept` says which closures survived.
        solution: the last solve.
        candidates: closure candidates verified, and how many passed.
        seconds: time of each stage.
    """

    keyframes: list[Keyframe]
    keyframe_poses: FloatArray
    scan_poses: FloatArray
    edges: list[Edge]
    solution: Solution
    candidates: dict[str, int]
    seconds: dict[str, float]

    @property
    def closures(self) -> int:
        """Closures kept by the robust back end."""
        return int(self.solution.kept.sum())


def _vec(k: Keyframe) -> FloatArray:
    return np.array([k.pose.x_m, k.pose.y_m, k.pose.theta_rad])


def optimise_run(
    rec: Recorder, params: RobustParams | None = None, mapping: MappingParams | None = None
) -> SlamResult:
    """Loop closures and the robust pose graph over a recorded run (see the module doc)."""
    prm = params if params is not None else rec.estimator.params
    mp = mapping if mapping is not None else MappingParams()
    seconds: dict[str, float] = {}
    # Verification takes the tracker's parameter groups it uses, not the whole set.
    check = functools.partial(
        verify,
        registration=prm.registration,
        matching=prm.matching,
        covariance=prm.covariance,
        range_sigma_m=prm.range_sigma_m,
    )
    kfs = rec.keyframes
    n = len(kfs)
    odo = np.array([_vec(k) for k in kfs]) if n else np.zeros((0, 3))
    t0 = time.perf_counter()
    edges: list[Edge] = []
    tried: set[tuple[int, int]] = set()
    counts = {
        "chain_loose": 0,
        "window": 0,
        "window_ok": 0,
        "near": 0,
        "near_ok": 0,
        "place": 0,
        "place_ok": 0,
    }
    # 1. The chain, and each keyframe against the few before it.
    for b in range(1, n):
        x = between(odo[b - 1 : b], odo[b : b + 1])[0]
        v = check(kfs[b], kfs[b - 1], x, vote=False, max_sigma_m=SEQUENCE_MAX_SIGMA_M)
        # Where the tracker was lost, the edge keeps its predicted motion, as loosely as the
        # tracker held it.
        holds = not rec.lost[b]
        info = v.info if holds else _lost_info(prm)
        counts["chain_loose"] += not holds
        edges.append(Edge(b - 1, b, x, info))
        tried.add((b - 1, b))
        for a in range(max(b - 1 - mp.window, 0), b - 1):
            counts["window"] += 1
            xa = between(odo[a : a + 1], odo[b : b + 1])[0]
            va = check(kfs[b], kfs[a], xa, vote=False)
            tried.add((a, b))
            # Over a few keyframes the chain is right to centimetres: a registration that
            # lands far from it found another minimum (a repeated structure), not the place.
            if va.accepted and _agrees(xa, va.x, mp.window_m, mp.window_rad):
                counts["window_ok"] += 1
                edges.append(Edge(a, b, va.x, va.info, closure=True))
    seconds["chain"] = time.perf_counter() - t0
    # Path length along the chain: keyframes close in space but not along the path close loops.
    step = np.hypot(*np.diff(odo[:, :2], axis=0).T) if n > 1 else np.zeros(0)
    path_m = np.concatenate(([0.0], np.cumsum(step)))
    t0 = time.perf_counter()
    places = PlaceIndex()
    submaps = [_submap_corners(kfs, odo, k, mp.submap) for k in range(n)]
    for k, (xy, bis, ang) in enumerate(submaps):
        if xy.shape[0] >= 2:
            places.add(k, xy, bis, ang)
    seconds["places_index"] = time.perf_counter() - t0
    full_view = np.array([_full_view(k.features.xy) for k in kfs], dtype=bool)
    lost_before = np.cumsum(np.asarray(rec.lost, dtype=np.int64)) if n else np.zeros(0)

    @functools.cache
    def view(k: int) -> list[tuple[Keyframe, FloatArray]]:
        # Neighbours along the chain, where no lost edge lies between (the chain is accurate
        # to centimetres over a few keyframes, not across a loss).
        out = []
        for j in (k + o for o in mp.view):
            lo, hi = min(j, k), max(j, k)
            if lo >= 0 and hi < n and lost_before[hi] == lost_before[lo]:
                out.append((kfs[j], between(odo[k : k + 1], odo[j : j + 1])[0]))
        return out

    poses = odo.copy()
    local = list(edges)  # the chain and the window: trusted to be the same place
    loops: list[Edge] = []
    solution = optimise(poses, edges, mp.robust) if n > 1 else _trivial(poses)
    poses = solution.poses
    seconds["solve"] = solution.seconds
    seconds["verify"] = 0.0
    for pass_no in range(mp.passes):
        t0 = time.perf_counter()
        found = pending = last_solve = 0
        for b in range(n):
            cands: list[tuple[int, FloatArray, str]] = []
            far = np.flatnonzero(path_m[b] - path_m[:b] >= mp.min_path_m)
            if far.size:
                d = np.hypot(*(poses[far, :2] - poses[b, :2]).T)
                dth = np.abs(
                    np.remainder(poses[far, 2] - poses[b, 2] + math.pi, math.tau) - math.pi
                )
                # A full-view scanner sees the same place facing any way.
                ok = far[(d < mp.near_m) & ((dth < mp.near_rad) | full_view[far] & full_view[b])]
                ok = ok[np.argsort(d[np.searchsorted(far, ok)], kind="stable")]
                visits: list[int] = []
                for a in ok.tolist():
                    if len(visits) >= mp.per_keyframe:
                        break
                    if all(abs(a - v) > mp.visit_gap for v in visits):
                        visits.append(a)
                        x = between(poses[a : a + 1], poses[b : b + 1])[0]
                        cands.append((a, x, "near"))
            if pass_no == 0:
                xy, bis, ang = submaps[b]
                if xy.shape[0] >= 2:
                    recent = set(
                        np.flatnonzero(np.abs(path_m - path_m[b]) < mp.min_path_m).tolist()
                    )
                    recent |= set(range(b, n))  # each pair once: the later keyframe queries
                    for place in places.query(
                        xy,
                        bis,
                        ang,
                        min_votes=mp.min_votes,
                        max_places=mp.places,
                        exclude=recent,
                    ):
                        # The place's vote is the query (b) in the place's frame (a).
                        cands.append((place.key, place.x, "place"))
            for a, x, kind in cands:
                if (a, b) in tried:
                    continue
                tried.add((a, b))
                counts[kind] += 1
                v = check(kfs[b], kfs[a], x, loop=True, views=(view(b), view(a)))
                # A neighbour on the estimate must be found near where the estimate puts it.
                if v.accepted and (kind == "place" or _agrees(x, v.x, mp.near_m, mp.near_jump_rad)):
                    counts[f"{kind}_ok"] += 1
                    found += 1
                    edge = Edge(a, b, v.x, v.info, closure=True)
                    # Only a closure the estimate does not already fit calls for a solve.
                    pending += int(residuals_chi2(poses, [edge])[0] > CHI2_3DOF_999)
                    loops.append(edge)
            if pass_no == 0 and pending and (b - last_solve >= mp.solve_every or b == n - 1):
                # The first pass closes loops as the robot drove them: the graph up to here is
                # solved with the closures found so far and the rest follows on the chain, so
                # that each new closure is judged against a little drift, not the whole run's.
                t1 = time.perf_counter()
                agreed = consistent_closures(loops, poses, mp)
                sub = [e for e in local if e.b <= b] + [
                    e for e, ok in zip(loops, agreed.tolist(), strict=True) if ok
                ]
                part = optimise(poses[: b + 1], sub, mp.robust)
                poses = _follow_chain(part.poses, odo)
                seconds["solve"] += part.seconds
                t0 += time.perf_counter() - t1
                pending, last_solve = 0, b
        seconds["verify"] += time.perf_counter() - t0
        if found == 0 and pass_no > 0:
            break
        agreed = consistent_closures(loops, poses, mp)
        counts["loops_consistent"] = int(agreed.sum())
        edges = local + [e for e, ok in zip(loops, agreed.tolist(), strict=True) if ok]
        solution = optimise(poses, edges, mp.robust) if n > 1 else _trivial(poses)
        poses = solution.poses
        seconds["solve"] += solution.seconds
    scan_poses = scan_poses_of(rec, poses)
    return SlamResult(kfs, poses, scan_poses, edges, solution, counts, seconds)


def consistent_closures(loops: list[Edge], poses: FloatArray, mp: MappingParams) -> np.ndarray:
    """Which loop closures another closure confirms: one joining keyframes within `mp.pair_span`
    of both of its ends whose cycle through the chain (accurate over that span) closes within
    `mp.pair_m` and `mp.pair_rad`.

    A right closure comes with others (the robot drives on through the revisited place); a
    wrong one (a corridor like another, a place recognised by a coincidence of corners) stands
    alone, or disagrees with its neighbours. Checking this before the solve keeps the robust
    back end from starting out among wrong closures, where a kernel alone may settle.
    """
    m = len(loops)
    ok = np.zeros(m, dtype=bool)
    if m < 2:
        return ok
    a = np.array([e.a for e in loops])
    b = np.array([e.b for e in loops])
    x = np.array([e.x for e in loops])
    for i in range(m):
        near = np.flatnonzero(
            (np.abs(a - a[i]) <= mp.pair_span) & (np.abs(b - b[i]) <= mp.pair_span)
        )
        near = near[near != i]
        if near.size == 0:
            continue
        k = near.size
        # b_j in a_j's frame, by the chain to a_i, closure i, and the chain from b_i.
        to_ai = between(poses[a[near]], np.repeat(poses[a[i] : a[i] + 1], k, axis=0))
        from_bi = between(np.repeat(poses[b[i] : b[i] + 1], k, axis=0), poses[b[near]])
        pred = compose(compose(to_ai, np.repeat(x[i : i + 1], k, axis=0)), from_bi)
        err = between(pred, x[near])
        # Translation within `pair_m`, or within the pair's uncertainty where one is unseen
        # (two corridor closures agree on the walls, not on where along them).
        info = np.array([loops[j].info for j in near.tolist()])
        chi2 = np.einsum("ni,nij,nj->n", err, 0.5 * info, err)
        agree = ((np.hypot(err[:, 0], err[:, 1]) < mp.pair_m) | (chi2 < CHI2_3DOF_999)) & (
            np.abs(err[:, 2]) < mp.pair_rad
        )
        if agree.any():
            ok[i] = True
    return ok


def scan_poses_of(rec: Recorder, keyframe_poses: FloatArray) -> FloatArray:
    """Every scan's pose: its keyframe's (optimised) pose ∘ the tracker's relative pose."""
    idx = np.array(rec.scan_keyframe, dtype=np.int64)
    rel = np.array(rec.scan_rel, dtype=float).reshape(-1, 3)
    out = rel.copy()  # before the first keyframe: the tracker's own pose
    has = idx >= 0
    if has.any():
        out[has] = compose(keyframe_poses[idx[has]], rel[has])
    return out


def _submap_corners(
    kfs: list[Keyframe], odo: FloatArray, k: int, half: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The corners of keyframes k − half … k + half in keyframe k's frame (the tracker's chain
    is accurate over that stretch), one per place: a few corners per scan are too few to
    recognise a place by, the stretch's constellation is not. Returns xy, bisectors, angles."""
    lo, hi = max(k - half, 0), min(k + half + 1, len(kfs))
    rel = between(np.repeat(odo[k : k + 1], hi - lo, axis=0), odo[lo:hi])
    xy_l, bis_l, ang_l = [], [], []
    for j, r in zip(range(lo, hi), rel, strict=True):
        c = kfs[j].features.corners
        if not len(c):
            continue
        cth, sth = math.cos(r[2]), math.sin(r[2])
        xy_l.append(
            np.column_stack(
                (
                    r[0] + cth * c.xy[:, 0] - sth * c.xy[:, 1],
                    r[1] + sth * c.xy[:, 0] + cth * c.xy[:, 1],
                )
            )
        )
        bis_l.append(bisectors_rad(c) + r[2])
        ang_l.append(c.angle_rad)
    if not xy_l:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    xy, bis, ang = np.concatenate(xy_l), np.concatenate(bis_l), np.concatenate(ang_l)
    # One corner per cell: the same corner seen by every keyframe of the stretch.
    _, first = np.unique(np.floor(xy / SUBMAP_CELL_M).astype(np.int64), axis=0, return_index=True)
    first.sort()
    return xy[first], np.remainder(bis[first] + math.pi, math.tau) - math.pi, ang[first]


# Corners of a stretch closer than this are taken for one.
SUBMAP_CELL_M = 0.2


def _full_view(xy: FloatArray) -> bool:
    """Whether a scan's points surround the sensor (no gap in bearing over 90°)."""
    if xy.shape[0] < 8:
        return False
    bearing = np.sort(np.arctan2(xy[:, 1], xy[:, 0]))
    gaps = np.diff(np.concatenate((bearing, bearing[:1] + math.tau)))
    return bool(gaps.max() < math.pi / 2)


def _follow_chain(head: FloatArray, odo: FloatArray) -> FloatArray:
    """Poses of all nodes: `head` for the first ones, the rest carried on from the last of
    them along the tracker's chain `odo`."""
    k = head.shape[0]
    if k >= odo.shape[0]:
        return head.copy()
    tail = between(np.repeat(odo[k - 1 : k], odo.shape[0] - k, axis=0), odo[k:])
    return np.concatenate((head, compose(np.repeat(head[k - 1 :], tail.shape[0], axis=0), tail)))


def _agrees(x: FloatArray, y: FloatArray, dist_m: float, angle_rad: float) -> bool:
    d = between(x[None], y[None])[0]
    return bool(math.hypot(d[0], d[1]) < dist_m and abs(d[2]) < angle_rad)


def _lost_info(params: RobustParams) -> FloatArray:
    cv = params.covariance
    return np.diag([cv.lost_sigma_m**-2, cv.lost_sigma_m**-2, cv.lost_sigma_rad**-2])


def _trivial(poses: FloatArray) -> Solution:
    return Solution(poses.copy(), np.zeros(0, dtype=bool), 0.0, 0)
