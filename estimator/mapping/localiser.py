"""Localisation in a map: tracking against it, global localisation, recovery when lost.

One `Localiser` follows one lidar in one map. Per scan it takes the scan and the odometry's
estimate after it (`RobustEstimator`'s pose in odom and velocity) and keeps a small pool of
pose hypotheses in the map, each moved by the odometry's increment and registered to the map
(`localiser_fit`), each scored by the share of the scan's points the map explains:

* **localized**: one hypothesis, the tracked pose; every scan registered to the map from the
  odometry's prediction. A scan that does not verify it (too few points on the map) drops the
  state to relocalizing at once: a pose is reported `localized` only while the scan in hand
  confirms it.
* **relocalizing**: the pool is verified scan after scan and fed with candidates from the
  whole map: the corner-pair hash (`relocalise`) every scan and the correlative search
  (`relocalise_search`) every few. Hypotheses are scored by consistent points: on the map
  and reached through its free space. One wins only when it has explained `verify_scans`
  scans in a row at `accept_share` and clearly beats every distinct other (`_beats`), or has
  led every other scan after scan for `patience_scans` (`_patient_winner`): in an aliased
  place (a bare corridor, identical bays) no one wins, and the state stays.
* **lost**: the pool is empty: nothing in the map explains the scans.

`set_pose` is a hint: it joins the pool as a hypothesis and is verified like any other. While
localized elsewhere it must beat the tracked pose; else it is refused.

The map→odom correction published alongside (REP 105) is the tracked pose composed with the
odometry's inverse, updated only while localized, so that `odom` stays continuous.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from estimator.deskew import deskew
from estimator.features import Features, extract
from estimator.mapping.localiser_fit import FitParams, MapFit, consistent_share, fit_to_map
from estimator.mapping.map_index import MapIndex, MapIndexParams
from estimator.mapping.model import OCCUPIED, Map
from estimator.mapping.relocalise import CornerHash, RelocaliseParams, oriented_corners
from estimator.mapping.relocalise_search import FieldSearch, SearchParams
from estimator.params import RobustParams
from estimator.scan import MAX_PLAUSIBLE_RANGE_M, FloatArray, Scan
from estimator.types import Pose2, PoseEstimate

LOCALIZED, RELOCALIZING, LOST = "localized", "relocalizing", "lost"
STATES = (LOCALIZED, RELOCALIZING, LOST)
ACCEPTED, REFUSED = "accepted", "refused"


@dataclass(frozen=True, slots=True)
class LocaliserParams:
    """The one parameter set of localisation, for every map and sensor.

    Attributes:
        fit: the scan-to-map registration.
        index: how the map is indexed.
        corners: the corner-pair hash.
        search: the correlative search.
        max_points: scans are thinned to about this many points.
        track_share: a scan confirms the tracked pose when this share of its points lies on
            the map (people, new pallets and open doors are the rest).
        accept_share: a hypothesis wins only with this share on each of ...
        verify_scans: ... this many scans in a row ...
        margin: ... and its mean share this much above any distinct other's, or else ...
        miss_ratio, miss_margin: ... the other's share of unexplained points at least this
            many times its own, and this much more.
        patience_scans: or else, over this many scans, it explained more points than each
            other in `patient_wins` of them, leaving `patient_miss_ratio` times fewer
            unexplained and `patient_miss_margin` fewer: a small lead that holds.
        drop_share: a hypothesis below this share is dropped ...
        hopeless: ... and one this far behind the best scan's share (after two scans).
        distinct_m, distinct_rad: hypotheses closer than this are one.
        max_hypotheses: the pool's size.
        search_every: while relocalizing, the correlative search runs every this many scans
            (the corner hash every scan).
        prior_sigma_m, prior_sigma_rad: the odometry's prediction, weak, fills what the map
            does not fix (a corridor's axis).
    """

    fit: FitParams = field(default_factory=FitParams)
    index: MapIndexParams = field(default_factory=MapIndexParams)
    corners: RelocaliseParams = field(default_factory=RelocaliseParams)
    search: SearchParams = field(default_factory=SearchParams)
    max_points: int = 400
    track_share: float = 0.5
    accept_share: float = 0.6
    verify_scans: int = 3
    margin: float = 0.1
    miss_ratio: float = 2.0
    miss_margin: float = 0.03
    patience_scans: int = 10
    patient_wins: float = 0.9
    patient_miss_ratio: float = 1.5
    patient_miss_margin: float = 0.015
    drop_share: float = 0.3
    hopeless: float = 0.3
    distinct_m: float = 0.5
    distinct_rad: float = math.radians(5.0)
    max_hypotheses: int = 10
    search_every: int = 4
    prior_sigma_m: float = 0.05
    prior_sigma_rad: float = math.radians(1.0)


@dataclass(frozen=True, slots=True, eq=False)
class Localisation:
    """What the localiser says after one scan.

    Attributes:
        stamp_ns: the scan's stamp.
        state: LOCALIZED, RELOCALIZING or LOST.
        pose: the laser in the map: the tracked pose when localized; else (unconfirmed) the
            odometry's pose through the last map→odom correction (continuous), or before any
            lock the best hypothesis.
        map_to_odom: the odom frame in the map (the correction).
        confidence: in [0, 1]: localized, the tracked pose's recent share of points on the
            map; otherwise how far the best hypothesis leads the next (0 when none).
        inlier_share: this scan's share of points on the map at `pose` (0 when unknown).
        hypotheses: the pool's size.
        hint: ACCEPTED or REFUSED when a `set_pose` hint was decided on this scan, else "".
        compute_s: the localiser's own time for this scan.
    """

    stamp_ns: int
    state: str
    pose: Pose2
    map_to_odom: Pose2
    confidence: float
    inlier_share: float = 0.0
    hypotheses: int = 0
    hint: str = ""
    compute_s: float = 0.0


@dataclass(slots=True, eq=False)
class _Hypothesis:
    pose: FloatArray
    shares: list[float]
    hint: bool = False

    def recent(self, n: int) -> list[float]:
        return self.shares[-n:]


class MapReference:
    """Everything precomputed from a map once: the registration index, the corner hash and
    the correlative search's field (a `Localiser` builds it, or shares a prebuilt one)."""

    def __init__(self, map_: Map, params: LocaliserParams | None = None) -> None:
        prm = params if params is not None else LocaliserParams()
        started = time.perf_counter()
        self.map = map_
        self.index = MapIndex.build(map_, prm.index)
        self.corner_hash = CornerHash.build(map_, prm.corners)
        self.search = FieldSearch.build(self.index, prm.search)
        grid = map_.grid
        # Beams through occupied cells judge hypotheses (axis-aligned grids: map_server's).
        self.occupied = grid.cells == OCCUPIED
        self.grid_origin_xy = (float(grid.origin[0]), float(grid.origin[1]))
        self.grid_res_m = float(grid.resolution_m)
        self.build_s = time.perf_counter() - started


class Localiser:
    """Localisation of one lidar in one map (see the module doc).

    Args:
        map_: the map, or a prebuilt `MapReference` of it.
        params: the one parameter set.
        initial: a first pose (laser in the map) as a hint, checked like `set_pose`.
    """

    def __init__(
        self,
        map_: Map | MapReference,
        params: LocaliserParams | None = None,
        *,
        initial: Pose2 | None = None,
    ) -> None:
        self.params = params if params is not None else LocaliserParams()
        self.reference = map_ if isinstance(map_, MapReference) else MapReference(map_, params)
        self._robust = RobustParams()
        prm = self.params
        self._prior_info = np.diag(
            [prm.prior_sigma_m**-2, prm.prior_sigma_m**-2, prm.prior_sigma_rad**-2]
        )
        # A candidate from the whole map is only roughly placed: a weak pull.
        self._loose_info = np.diag([1.0, 1.0, 10.0])
        self._pool: list[_Hypothesis] = []
        self._tracked: _Hypothesis | None = None
        self._last_odom: Pose2 | None = None
        self._map_to_odom = Pose2()
        self._hint: Pose2 | None = initial
        self._since_search = 0
        self._pending_hint_dropped = False  # a hint fell out of the pool undecided
        self._was_localized = False  # a map→odom correction exists

    @property
    def state(self) -> str:
        if self._tracked is not None:
            return LOCALIZED
        return RELOCALIZING if self._pool else LOST

    def set_pose(self, pose: Pose2) -> None:
        """A hint of the laser's pose in the map, verified over the next scans."""
        if pose.is_finite():
            self._hint = pose

    def update(self, scan: Scan, odom: PoseEstimate) -> Localisation:
        """Localise `scan`, given the odometry's estimate after it (never raises on bad data,
        never NaN)."""
        started = time.perf_counter()
        out = self._update(scan, odom)
        return Localisation(
            out.stamp_ns,
            out.state,
            out.pose,
            out.map_to_odom,
            out.confidence,
            out.inlier_share,
            out.hypotheses,
            out.hint,
            time.perf_counter() - started,
        )

    # --- the steps ---------------------------------------------------------------------------

    def _update(self, scan: Scan, odom: PoseEstimate) -> Localisation:
        prm = self.params
        pose_odom = odom.pose if odom.pose.is_finite() else (self._last_odom or Pose2())
        delta = None if self._last_odom is None else self._last_odom.between(pose_odom)
        self._last_odom = pose_odom
        xy, angles, spacing = self._points(scan, odom)
        # Every hypothesis moves with the odometry.
        if delta is not None:
            for h in self._pool:
                h.pose = _vec(_pose(h.pose).compose(delta))
        hint_event = ""
        if self._hint is not None:
            self._pool.append(_Hypothesis(_vec(self._hint), [], hint=True))
            self._hint = None
        share = 0.0
        if xy.shape[0] < self._robust.min_points:
            # Nothing to judge by: hypotheses wait, the tracked pose is unconfirmed.
            if self._tracked is not None:
                self._tracked = None
            return self._report(scan.stamp_ns, pose_odom, share, "")
        tracked = self._tracked
        if tracked is not None:
            fit = self._fit(xy, tracked.pose, self._prior_info)
            if fit.ok and fit.inlier_share >= prm.track_share:
                tracked.pose = fit.x
                share = fit.inlier_share
                # Judged against a hint, the tracked pose is scored as hypotheses are.
                hinted = len(self._pool) > 1
                tracked.shares.append(self._consistent(xy, fit.x) if hinted else share)
            else:
                # Not confirmed: relocalize, starting with this very pose among the others,
                # scored from now on as they are.
                tracked.shares = [self._consistent(xy, tracked.pose)]
                self._tracked = None
        others = [h for h in self._pool if h is not tracked]
        if self._tracked is not None:
            # Localized: only hints are verified, against the tracked pose.
            for h in others:
                self._refit(xy, h)
            hint_event = self._judge_hints_while_tracking(xy)
        else:
            for h in others:
                self._refit(xy, h)
            # Dropped: below `drop_share`, or hopelessly behind the best (after two scans).
            best = max((h.shares[-1] for h in self._pool if h.shares), default=0.0)
            alive = [
                h
                for h in self._pool
                if h.shares
                and h.shares[-1] >= prm.drop_share
                and (len(h.shares) < 2 or _mean(h.recent(2)) >= best - prm.hopeless)
            ]
            if any(h.hint for h in self._pool if h not in alive):
                self._pending_hint_dropped = True
            self._pool = alive
            self._add_candidates(xy, angles, spacing)
            hint_event = self._decide()
            if self._tracked is not None:
                share = self._tracked.shares[-1]
        # Refused hints: those that fell out of the pool undecided.
        if not hint_event and self._pending_hint_dropped:
            hint_event = REFUSED
        self._pending_hint_dropped = False
        if self._tracked is not None:
            self._map_to_odom = _pose(self._tracked.pose).compose(pose_odom.inverse())
            self._was_localized = True
        return self._report(scan.stamp_ns, pose_odom, share, hint_event)

    def _report(self, stamp_ns: int, pose_odom: Pose2, share: float, hint: str) -> Localisation:
        prm = self.params
        if self._tracked is not None:
            pose = _pose(self._tracked.pose)
            confidence = float(np.mean(self._tracked.recent(prm.verify_scans)))
        else:
            # Once localized, the odometry through the last correction: continuous, as REP 105
            # wants `map` to be between corrections (the best hypothesis of an aliased place
            # would jump from bay to bay). Never localized yet: the best hypothesis, if any.
            best = max(self._pool, key=lambda h: _mean(h.recent(prm.verify_scans)), default=None)
            if best is None or self._was_localized:
                pose = self._map_to_odom.compose(pose_odom)
            else:
                pose = _pose(best.pose)
            means = sorted((_mean(h.recent(prm.verify_scans)) for h in self._pool), reverse=True)
            confidence = (means[0] - (means[1] if len(means) > 1 else 0.0)) if means else 0.0
        confidence = min(max(confidence, 0.0), 1.0)
        return Localisation(
            stamp_ns,
            self.state,
            pose,
            self._map_to_odom,
            confidence,
            share,
            len(self._pool),
            hint,
        )

    def _points(self, scan: Scan, odom: PoseEstimate) -> tuple[FloatArray, FloatArray, float]:
        """The scan's valid points, deskewed by the odometry's velocity, and their angles."""
        with np.errstate(invalid="ignore"):
            ok = (
                scan.valid
                & np.isfinite(scan.ranges_m)
                & np.isfinite(scan.angles_rad)
                & (scan.ranges_m > 0.0)
                & (scan.ranges_m < min(scan.max_range_m, MAX_PLAUSIBLE_RANGE_M))
            )
        r, a = scan.ranges_m[ok], scan.angles_rad[ok]
        xy = np.column_stack((r * np.cos(a), r * np.sin(a)))
        offsets = scan.time_offsets_s
        velocity = odom.velocity
        if (
            offsets is not None
            and offsets.shape == scan.ranges_m.shape
            and all(math.isfinite(v) for v in velocity)
        ):
            tau = offsets[ok]
            if np.all(np.isfinite(tau)):
                xy = deskew(xy, tau, velocity)
        steps = np.diff(a)
        spacing = (
            float(np.abs(np.remainder(steps + math.pi, math.tau) - math.pi).mean())
            if steps.size
            else 0.0
        )
        return xy, a, spacing

    def _thin(self, xy: FloatArray) -> FloatArray:
        stride = max(math.ceil(xy.shape[0] / self.params.max_points), 1)
        return xy[::stride]

    def _fit(self, xy: FloatArray, x0: FloatArray, info: FloatArray) -> MapFit:
        return fit_to_map(self._thin(xy), self.reference.index, x0, info, self.params.fit)

    def _refit(self, xy: FloatArray, h: _Hypothesis) -> None:
        fit = self._fit(xy, h.pose, self._loose_info if not h.shares else self._prior_info)
        if fit.ok:
            h.pose = fit.x
        # The beams are checked only where the points already fit (consistent ≤ plain share).
        plausible = fit.ok and fit.inlier_share >= self.params.drop_share
        h.shares.append(self._consistent(xy, h.pose) if plausible else fit.inlier_share)

    def _consistent(self, xy: FloatArray, pose: FloatArray) -> float:
        ref = self.reference
        # Half the points: each beam is walked cell by cell, the score needs no more.
        return consistent_share(
            self._thin(xy)[::2],
            ref.index,
            ref.occupied,
            ref.grid_origin_xy,
            ref.grid_res_m,
            pose,
            self.params.fit.inlier_m,
        )

    def _add_candidates(self, xy: FloatArray, angles: FloatArray, spacing: float) -> None:
        """Candidates from the whole map: corner pairs every scan, the search every few."""
        prm = self.params
        ref = self.reference
        rb = self._robust
        feats: Features = extract(xy, angles, spacing, rb.segments, rb.corners, rb.range_sigma_m)
        oc = oriented_corners(feats, prm.corners.corner_range_m, prm.corners.arm_radius_m)
        poses, _ = ref.corner_hash.candidates(oc, prm.corners)
        found = list(poses)
        if self._since_search % prm.search_every == 0:
            sp, _ = ref.search.candidates(
                self._thin(xy), feats.lines.alpha_rad, feats.lines.length_m
            )
            found += list(sp)
        self._since_search += 1
        for p in found:
            if any(_close(p, h.pose, prm) for h in self._pool):
                continue
            h = _Hypothesis(np.asarray(p, dtype=np.float64), [])
            self._refit(xy, h)
            if h.shares[-1] < prm.drop_share or any(
                _close(h.pose, o.pose, prm) for o in self._pool
            ):
                continue
            self._pool.append(h)
        # The pool's best by their recent shares; duplicates that converged together merge.
        self._pool.sort(key=lambda h: (-_mean(h.recent(prm.verify_scans)), -len(h.shares)))
        kept: list[_Hypothesis] = []
        for h in self._pool:
            twin = next((k for k in kept if _close(h.pose, k.pose, prm)), None)
            if twin is None:
                kept.append(h)
            elif len(h.shares) > len(twin.shares):
                twin.shares = h.shares
                twin.hint = twin.hint or h.hint
            else:
                twin.hint = twin.hint or h.hint
        dropped_hint = any(h.hint for h in kept[prm.max_hypotheses :])
        self._pool = kept[: prm.max_hypotheses]
        self._pending_hint_dropped = dropped_hint or self._pending_hint_dropped

    def _decide(self) -> str:
        """Lock on the hypothesis that clearly wins, if one does; the hint's fate."""
        prm = self.params
        n = prm.verify_scans
        ready = [h for h in self._pool if len(h.shares) >= n]
        if not ready:
            return ""
        best = max(ready, key=lambda h: _mean(h.recent(n)))
        others = [h for h in self._pool if h is not best and not _close(h.pose, best.pose, prm)]
        quick = min(best.recent(n)) >= prm.accept_share and all(
            _beats(best, h, prm) for h in others
        )
        if not quick:
            best_or_none = self._patient_winner()
            if best_or_none is None:
                return ""
            best = best_or_none
        hints = any(h.hint for h in self._pool if h is not best)
        event = ACCEPTED if best.hint else (REFUSED if hints else "")
        best.hint = False
        self._tracked = best
        self._pool = [best]
        return event

    def _patient_winner(self) -> _Hypothesis | None:
        """The hypothesis that has led every distinct other scan after scan, for
        `patience_scans`: a small lead (aisles that differ only in a few empty slots) that
        holds that long is evidence too; None if there is none."""
        prm = self.params
        n = prm.patience_scans
        ready = [h for h in self._pool if len(h.shares) >= n]
        if not ready:
            return None
        best = max(ready, key=lambda h: _mean(h.recent(n)))
        if min(best.recent(n)) < prm.accept_share:
            return None
        for h in self._pool:
            if h is best or _close(h.pose, best.pose, prm):
                continue
            k = min(len(h.shares), n)
            if k < prm.verify_scans:
                return None  # too young to be judged against
            mine, theirs = best.recent(k), h.recent(k)
            wins = sum(a > b for a, b in zip(mine, theirs, strict=True))
            miss_a, miss_b = 1.0 - _mean(mine), 1.0 - _mean(theirs)
            if not (
                wins >= prm.patient_wins * k
                and miss_b >= prm.patient_miss_ratio * miss_a
                and miss_b >= miss_a + prm.patient_miss_margin
            ):
                return None
        return best

    def _judge_hints_while_tracking(self, xy: FloatArray) -> str:
        """While localized, a hint replaces the tracked pose only when it clearly beats it."""
        prm = self.params
        tracked = self._tracked
        assert tracked is not None
        event = ""
        keep = [tracked]
        for h in self._pool:
            if h is tracked:
                continue
            if _close(h.pose, tracked.pose, prm):
                event = ACCEPTED  # it agrees with the tracked pose
                continue
            n = prm.verify_scans
            if not h.shares or h.shares[-1] < prm.drop_share:
                event = REFUSED
                continue
            if len(h.shares) < n:
                keep.append(h)
                continue
            if min(h.recent(n)) >= prm.accept_share and _beats(h, tracked, prm):
                h.hint = False
                self._tracked = h
                self._pool = [h]
                return ACCEPTED
            event = REFUSED
        self._pool = keep
        return event


def _beats(a: _Hypothesis, b: _Hypothesis, prm: LocaliserParams) -> bool:
    """Whether `a` clearly explains the recent scans better than `b`: a share `margin`
    higher, or (near saturation, where shares crowd together) `b` leaves at least
    `miss_ratio` times as many points unexplained, and `miss_margin` more."""
    n = prm.verify_scans
    share_a, share_b = _mean(a.recent(n)), _mean(b.recent(n))
    if share_a >= share_b + prm.margin:
        return True
    miss_a, miss_b = 1.0 - share_a, 1.0 - share_b
    return miss_b >= prm.miss_ratio * miss_a and miss_b >= miss_a + prm.miss_margin


def _mean(values: list[float]) -> float:
    return float(sum(values) / len(values)) if values else 0.0


def _close(a: FloatArray, b: FloatArray, prm: LocaliserParams) -> bool:
    return (
        math.hypot(float(a[0] - b[0]), float(a[1] - b[1])) < prm.distinct_m
        and abs(math.remainder(float(a[2] - b[2]), math.tau)) < prm.distinct_rad
    )


def _vec(p: Pose2) -> FloatArray:
    return np.array([p.x_m, p.y_m, p.theta_rad])


def _pose(x: FloatArray) -> Pose2:
    return Pose2(float(x[0]), float(x[1]), math.remainder(float(x[2]), math.tau))
