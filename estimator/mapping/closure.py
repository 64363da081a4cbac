"""Verifying a relative pose between two keyframes by registration, with its information.

Every edge of the pose graph — the tracker's chain, a nearby keyframe, a loop-closure candidate
from pose proximity or from place recognition — is measured the same way: one keyframe's points
are registered against the other's line index by the estimator's own point-to-line solver
(`estimator.registration.register`), from a few starts. A candidate is kept only if the
registration explains most of the points tightly and constrains all three directions: a
closure along a featureless corridor could slide anywhere and would pull the graph with it.

The information matrix of the points alone assumes their errors independent, which the
errors of one scan (one deskew, one calibration) are not: it is scaled by `INFO_SCALE` and
capped by a floor of model noise, both the same for every edge so that the graph weighs
sequence and closure edges alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimator.covariance import LEVER_SCALE, covariance_from_information, eigen
from estimator.features import Features
from estimator.keyframe import Keyframe
from estimator.matching import rotation_from_lines
from estimator.params import RobustParams
from estimator.registration import CornerTerms, Registration, register
from estimator.scan import FloatArray

# A verified closure matches at least this share of the query's points ...
MIN_OVERLAP = 0.6
# ... with a weighted RMS point-to-line residual at most this ...
MAX_RESIDUAL_M = 0.03
# ... and information in every direction at least this share of the strongest (rotation at
# the covariance's lever of 1 m): a corridor closure, free along the axis where doors and bays
# repeat, is no closure (measured: accepting them with the axis left free costs Intel 8 mm).
MIN_INFORMATION_RATIO = 0.02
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
_NO_CORNERS = CornerTerms(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2)))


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
    """

    x: FloatArray
    info: FloatArray
    overlap: float
    residual_m: float
    min_ratio: float
    accepted: bool


def query_points(features: Features, params: RobustParams) -> FloatArray:
    """The query side of a registration, thinned as the tracker thins it."""
    xy = features.xy
    return xy[:: -(-xy.shape[0] // params.registration.max_query_points)] if xy.shape[0] else xy


def verify(
    query: Keyframe,
    ref: Keyframe,
    x0: FloatArray,
    params: RobustParams,
    *,
    vote: bool = True,
    max_sigma_m: float | None = None,
) -> Verified:
    """Register `query`'s points against `ref`'s index from `x0` (query in ref's frame).

    With `vote`, the walls' rotation vote around `x0` is a second start (an initial guess from
    a drifted pose graph may be a few degrees off, outside the solver's basin).
    """
    pts = query_points(query.features, params)
    prior_info = np.diag([PRIOR_SIGMA_M**-2, PRIOR_SIGMA_M**-2, PRIOR_SIGMA_RAD**-2])
    starts = [np.asarray(x0, dtype=float)]
    if vote:
        voted = starts[0].copy()
        voted[2] = rotation_from_lines(
            query.features.lines, ref.features.lines, float(x0[2]), params.matching
        )
        if abs(voted[2] - x0[2]) > params.matching.rotation_sigma_rad:
            starts.insert(0, voted)
    best: Registration | None = None
    for x_start in starts:
        reg = register(
            pts,
            ref.index,
            x_start,
            x_start,
            prior_info,
            _NO_CORNERS,
            params.registration,
            params.range_sigma_m,
        )
        if best is None or reg.support > best.support:
            best = reg
        if reg.matched >= params.registration.good_overlap * reg.queried:
            break
    assert best is not None
    return judge(best, params, max_sigma_m)


def judge(reg: Registration, params: RobustParams, max_sigma_m: float | None = None) -> Verified:
    """The verdict on a registration, and its information for the graph."""
    overlap = reg.matched / max(reg.queried, 1)
    info = edge_information(reg.info_geometry, reg.residual_m, params, max_sigma_m)
    lam, _ = eigen(reg.info_geometry)
    ratio = float(lam[0] / lam[-1]) if lam[-1] > 0 else 0.0
    accepted = (
        bool(np.all(np.isfinite(reg.x)))
        and overlap >= MIN_OVERLAP
        and reg.residual_m <= MAX_RESIDUAL_M
        and ratio >= MIN_INFORMATION_RATIO
    )
    return Verified(reg.x, info, overlap, reg.residual_m, ratio, accepted)


def edge_information(
    info_geometry: FloatArray,
    residual_m: float,
    params: RobustParams,
    max_sigma_m: float | None = None,
) -> FloatArray:
    """The graph information of a registration: the points' information at their measured
    noise, scaled for correlation, degenerate directions loosened, plus the model floor.

    `max_sigma_m` caps every direction's standard deviation (rotation at the 1 m lever): a
    sequence edge is also the tracker's motion prediction, which no corridor makes
    arbitrarily uncertain.
    """
    if not np.all(np.isfinite(info_geometry)) or not np.any(info_geometry):
        cv = params.covariance
        cov = np.diag([cv.lost_sigma_m**2, cv.lost_sigma_m**2, cv.lost_sigma_rad**2])
        return np.asarray(np.linalg.inv(cov))
    noise = max(residual_m / params.range_sigma_m, 1.0)
    cov, _ = covariance_from_information(
        info_geometry * INFO_SCALE,
        noise,
        params.covariance.degenerate_ratio,
        params.covariance.degenerate_sigma_m,
    )
    if max_sigma_m is not None:
        cov_s = cov * LEVER_SCALE[:, None] * LEVER_SCALE[None, :]
        lam, vec = np.linalg.eigh(0.5 * (cov_s + cov_s.T))
        cov_s = (vec * np.minimum(lam, max_sigma_m**2)[None, :]) @ vec.T
        cov = cov_s / LEVER_SCALE[:, None] / LEVER_SCALE[None, :]
    cov = cov + np.diag([FLOOR_SIGMA_M**2, FLOOR_SIGMA_M**2, FLOOR_SIGMA_RAD**2])
    inv = np.linalg.inv(0.5 * (cov + cov.T))
    return np.asarray(0.5 * (inv + inv.T))
