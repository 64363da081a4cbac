"""Verifying a relative pose between two keyframes by registration, with its information.

Every edge of the pose graph — the tracker's chain, a nearby keyframe, a loop-closure candidate
from pose proximity or from place recognition — is measured the same way: one keyframe's points
are registered against the other's line index by the estimator's own point-to-line solver
(`estimator.registration.register`), from a few starts. A candidate is kept only if the
registration explains most of the points tightly.

A loop closure's guess comes from a drifted estimate, and the place may repeat (doors, bays,
racks at a regular pitch): the minimum nearest the guess can be an alias of the right one, and
neighbouring closures from the same guess then agree on it. So a loop closure that does not
explain the scan outright is searched for over a grid of starts around the guess; the best
supported minimum wins, and a second minimum nearly as well supported that the first one's
information cannot explain makes the place ambiguous (rejected). One scan of a repeated
structure ranks its minima too closely for that choice to be safe (it then hinges on the
search's grid), so where the caller gives each end's neighbours along the chain the minima are
compared over that wider view: a local submap at each end (measured on ACES: the result no
longer moves with the grid's pitch, radius or finishers). A corridor closure — walls
that fix the heading and the cross-axis but not where along the axis — is kept with the axis
left free: it is what closes the heading of a long loop through corridors (measured: the ACES
log, all corridors, has no other way to close its loops).

The information matrix of the points alone assumes their errors independent, which the
errors of one scan (one deskew, one calibration) are not: it is scaled by `INFO_SCALE` and
capped by a floor of model noise, both the same for every edge so that the graph weighs
sequence and closure edges alike.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from estimator.covariance import LEVER_SCALE, covariance_from_information, eigen
from estimator.keyframe import Keyframe
from estimator.mapping.graph import CHI2_3DOF_999, between, compose
from estimator.matching import rotation_from_lines
from estimator.params import CovarianceParams, MatchParams, RegistrationParams
from estimator.registration import CornerTerms, Registration, register, thinned
from estimator.scan import FloatArray

# A verified closure matches at least this share of the query's points (two 180° scans of one
# place taken 45° apart share about three quarters of their view) ...
MIN_OVERLAP = 0.5
# ... with a weighted RMS point-to-line residual at most this.
MAX_RESIDUAL_M = 0.03
# A direction with less information than this share of the strongest (rotation at the
# covariance's lever of 1 m) is unseen: a sequence or window edge must see all three, a loop
# closure is kept with it left free (the degenerate standard deviation).
MIN_INFORMATION_RATIO = 0.02
# A loop closure's search for the right minimum: starts on a grid of this pitch within this
# radius of the guess (the solver's first, widest steps only, then the best few finish) ...
SEARCH_RADIUS_M = 1.0
SEARCH_STEP_M = 0.25
SEARCH_FINISH = 3
# ... and the place is ambiguous when a second minimum, incompatible with the best at its
# information (χ², 3 dof, 99.9 %), has at least this share of its support.
AMBIGUITY = 0.9
# The points' information is optimistic by about this factor (correlated errors within a scan).
INFO_SCALE = 0.1
# Model noise of any registered edge: its floor.
FLOOR_SIGMA_M = 0.005
FLOOR_SIGMA_RAD = math.radians(0.1)
# The registration's prior: weak, so that the geometry decides (it only keeps the solve
# regular where the geometry is degenerate).
PRIOR_SIGMA_M = 1.0
PRIOR_SIGMA_RAD = math.radians(30.0)
# A sequence edge is never less certain than the tracker's motion prediction over a keyframe.
SEQUENCE_MAX_SIGMA_M = 0.1
# A keyframe and its pose in another keyframe's frame (by the tracker's chain): the wider view
# around one end of a loop closure.
View = Sequence[tuple[Keyframe, FloatArray]]
_NO_CORNERS = CornerTerms(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2)))
_PRIOR_INFO = np.diag([PRIOR_SIGMA_M**-2, PRIOR_SIGMA_M**-2, PRIOR_SIGMA_RAD**-2])


@dataclass(frozen=True, slots=True, eq=False)
class Verified:
    """A registration between two keyframes, judged.

    Attributes:
        x: (3,) the query keyframe's pose in the reference keyframe's frame.
        info: (3, 3) its information for the pose graph.
        overlap: share of the query's points matched.
        residual_m: weighted RMS point-to-line residual.
        min_ratio: weakest direction's information relative to the strongest.
        accepted: it passes the closure tests.
        ambiguous: another minimum explains the scan nearly as well (not accepted).
    """

    x: FloatArray
    info: FloatArray
    overlap: float
    residual_m: float
    min_ratio: float
    accepted: bool
    ambiguous: bool = False


def _register(
    pts: FloatArray,
    ref: Keyframe,
    x_start: FloatArray,
    registration: RegistrationParams,
    range_sigma_m: float,
    steps: range | None = None,
) -> Registration:
    """`pts` (query frame) registered against `ref`'s index from `x_start`, held only by the
    weak prior around it (the geometry decides)."""
    return register(
        pts,
        ref.index,
        x_start,
        x_start,
        _PRIOR_INFO,
        _NO_CORNERS,
        registration,
        range_sigma_m,
        steps,
    )


def verify(
    query: Keyframe,
    ref: Keyframe,
    x0: FloatArray,
    registration: RegistrationParams,
    matching: MatchParams,
    covariance: CovarianceParams,
    range_sigma_m: float,
    *,
    vote: bool = True,
    max_sigma_m: float | None = None,
    loop: bool = False,
    views: tuple[View, View] | None = None,
) -> Verified:
    """Register `query`'s points against `ref`'s index from `x0` (query in ref's frame).

    With `vote`, the walls' rotation vote around `x0` is a second start (an initial guess from
    a drifted pose graph may be a few degrees off, outside the solver's basin). A `loop`
    closure is searched for around `x0` when no start explains the scan outright, and may
    leave a corridor's axis free (see the module doc). `views` (the query's and the
    reference's neighbours along the chain, each in its own end's frame) widen the view by
    which the search's minima are compared: a place that repeats within one scan's view rarely
    repeats over a few metres of both drives. It takes the tracker's parameter groups it uses
    (the registration, the rotation vote, the covariance) and its range noise.
    """
    pts = thinned(query.features.xy, registration)

    def run(x_start: FloatArray, steps: range | None = None) -> Registration:
        return _register(pts, ref, x_start, registration, range_sigma_m, steps)

    starts = [np.asarray(x0, dtype=float)]
    if vote:
        voted = starts[0].copy()
        voted[2] = rotation_from_lines(
            query.features.lines, ref.features.lines, float(x0[2]), matching
        )
        if abs(voted[2] - x0[2]) > matching.rotation_sigma_rad:
            starts.insert(0, voted)
    best: Registration | None = None
    for x_start in starts:
        reg = run(x_start)
        if best is None or reg.support > best.support:
            best = reg
        if _explains(reg, registration):
            break
    assert best is not None
    if loop and not _explains(best, registration):
        score = None
        if views is not None:
            q_view = [(query, np.zeros(3)), *views[0]]
            r_view = [(ref, np.zeros(3)), *views[1]]

            def score(x: FloatArray) -> float:
                pairs = _view_pairs(x, q_view, r_view)
                return _view_support(x, pairs, registration, range_sigma_m)

        best, rival = _search(run, best, registration, covariance, range_sigma_m, score)
        if rival is not None:
            verdict = judge(best, covariance, range_sigma_m, max_sigma_m, loop)
            return dataclasses.replace(verdict, accepted=False, ambiguous=True)
    return judge(best, covariance, range_sigma_m, max_sigma_m, loop)


def _explains(reg: Registration, registration: RegistrationParams) -> bool:
    return reg.matched >= registration.good_overlap * reg.queried


def _search(
    run: Callable[[FloatArray, range | None], Registration],
    first: Registration,
    registration: RegistrationParams,
    covariance: CovarianceParams,
    range_sigma_m: float,
    score: Callable[[FloatArray], float] | None = None,
) -> tuple[Registration, Registration | None]:
    """The best supported minimum on a grid of starts around `first`'s, and a rival: another
    minimum nearly as well supported that the best one's information cannot explain (or
    None). The minima are compared by `score` (default: their own support)."""
    k = int(SEARCH_RADIUS_M / SEARCH_STEP_M)
    offsets = np.arange(-k, k + 1) * SEARCH_STEP_M
    grid = np.array([(dx, dy) for dx in offsets for dy in offsets if math.hypot(dx, dy) > 0])
    grid = grid[np.hypot(grid[:, 0], grid[:, 1]) <= SEARCH_RADIUS_M + 1e-9]
    wide = range(registration.multistart_iterations)
    coarse = [run(first.x + np.array([dx, dy, 0.0]), wide) for dx, dy in grid.tolist()]
    coarse.sort(key=lambda r: r.support, reverse=True)
    found = [first] + [run(r.x, None) for r in coarse[:SEARCH_FINISH]]
    support = [r.support if score is None else score(r.x) for r in found]
    order = np.argsort(support, kind="stable")[::-1].tolist()
    top = found[order[0]]
    info = edge_information(
        top.info_geometry, top.residual_m, covariance, range_sigma_m, free_ratio=True
    )
    for i in order[1:]:
        other = found[i]
        if support[i] < AMBIGUITY * support[order[0]]:
            break
        d = other.x - top.x
        d[2] = math.remainder(d[2], math.tau)
        if float(d @ info @ d) > CHI2_3DOF_999:
            return top, other
    return top, None


def _view_pairs(
    x: FloatArray, q_view: View, r_view: View
) -> list[tuple[Keyframe, FloatArray, Keyframe, FloatArray]]:
    """The pairs of the two views that look at the same stretch: each keyframe of one side
    with the other side's keyframe nearest to it where the closure `x` puts them. Not every
    pair: with a range-limited scanner a pair's overlap depends on how far apart the two
    stand, and summed over all pairs that, not the place, would decide between minima."""
    q_xy = compose(np.repeat(x[None], len(q_view), axis=0), np.array([r for _, r in q_view]))[:, :2]
    r_xy = np.array([r for _, r in r_view])[:, :2]
    d = np.hypot(*(q_xy[:, None, :] - r_xy[None, :, :]).transpose(2, 0, 1))
    chosen = {(i, int(d[i].argmin())) for i in range(len(q_view))}
    chosen |= {(int(d[:, j].argmin()), j) for j in range(len(r_view))}
    return [(*q_view[i], *r_view[j]) for i, j in sorted(chosen)]


def _view_support(
    x: FloatArray,
    pairs: list[tuple[Keyframe, FloatArray, Keyframe, FloatArray]],
    registration: RegistrationParams,
    range_sigma_m: float,
) -> float:
    """The support of the closure `x` (query in ref's frame) over the two ends' wider views:
    each pair's query-side points against its reference-side index, at the pose the closure
    and the chain put them, refined by the solver's narrow steps only: a minimum's error of a
    few tenths of a degree moves a view metres away by centimetres, which the narrow gate
    would count against it, and those steps cannot reach a repeat a bay along."""
    last = range(registration.iterations // 2, registration.iterations)
    total = 0.0
    for q_kf, q_rel, r_kf, r_rel in pairs:
        x_j = between(r_rel[None], compose(x[None], q_rel[None]))[0]
        pts = thinned(q_kf.features.xy, registration)
        total += _register(pts, r_kf, x_j, registration, range_sigma_m, last).support
    return total


def judge(
    reg: Registration,
    covariance: CovarianceParams,
    range_sigma_m: float,
    max_sigma_m: float | None = None,
    loop: bool = False,
) -> Verified:
    """The verdict on a registration, and its information for the graph (a `loop` closure's
    unseen directions left free rather than refused)."""
    overlap = reg.matched / max(reg.queried, 1)
    info = edge_information(
        reg.info_geometry, reg.residual_m, covariance, range_sigma_m, max_sigma_m, loop
    )
    lam, _ = eigen(reg.info_geometry)
    ratio = float(lam[0] / lam[-1]) if lam[-1] > 0 else 0.0
    accepted = (
        bool(np.all(np.isfinite(reg.x)))
        and overlap >= MIN_OVERLAP
        and reg.residual_m <= MAX_RESIDUAL_M
        and (loop or ratio >= MIN_INFORMATION_RATIO)
    )
    return Verified(reg.x, info, overlap, reg.residual_m, ratio, accepted)


def edge_information(
    info_geometry: FloatArray,
    residual_m: float,
    covariance: CovarianceParams,
    range_sigma_m: float,
    max_sigma_m: float | None = None,
    free_ratio: bool = False,
) -> FloatArray:
    """The graph information of a registration: the points' information at their measured
    noise, scaled for correlation, degenerate directions loosened, plus the model floor.

    With `free_ratio`, every direction weaker than `MIN_INFORMATION_RATIO` of the strongest
    is loosened (a corridor closure's axis), not only the estimator's numerically degenerate
    ones: a weak direction's inverse is where repeated structure puts the solution, not a
    measurement.

    `max_sigma_m` caps every direction's standard deviation (rotation at the 1 m lever): a
    sequence edge is also the tracker's motion prediction, which no corridor makes
    arbitrarily uncertain.
    """
    if not np.all(np.isfinite(info_geometry)) or not np.any(info_geometry):
        cv = covariance
        cov = np.diag([cv.lost_sigma_m**2, cv.lost_sigma_m**2, cv.lost_sigma_rad**2])
        return np.asarray(np.linalg.inv(cov))
    noise = max(residual_m / range_sigma_m, 1.0)
    cov, _ = covariance_from_information(
        info_geometry * INFO_SCALE,
        noise,
        MIN_INFORMATION_RATIO if free_ratio else covariance.degenerate_ratio,
        covariance.degenerate_sigma_m,
    )
    if max_sigma_m is not None:
        cov_s = cov * LEVER_SCALE[:, None] * LEVER_SCALE[None, :]
        lam, vec = np.linalg.eigh(0.5 * (cov_s + cov_s.T))
        cov_s = (vec * np.minimum(lam, max_sigma_m**2)[None, :]) @ vec.T
        cov = cov_s / LEVER_SCALE[:, None] / LEVER_SCALE[None, :]
    cov = cov + np.diag([FLOOR_SIGMA_M**2, FLOOR_SIGMA_M**2, FLOOR_SIGMA_RAD**2])
    inv = np.linalg.inv(0.5 * (cov + cov.T))
    return np.asarray(0.5 * (inv + inv.T))
