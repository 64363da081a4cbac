"""Corner association and the rotation vote: what the registration starts from.

Corners are matched by nearest neighbour around their predicted position, then a RANSAC over
pairs keeps the largest rigidly consistent set, so one wrong match cannot spoil a pose. The
rotation is voted for by every pair of line directions near the prediction.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from estimator.corners import Corners
from estimator.lines import Lines
from estimator.scan import FloatArray
from estimator.segments import IntArray
from estimator.solve import apply, rigid_from_two_pairs


def match_corners(
    cur: Corners, ref: Corners, x_pred: FloatArray, gate_m: float, angle_gate_rad: float
) -> tuple[IntArray, IntArray]:
    """Mutual nearest neighbours within `gate_m` of the prediction, with similar line angles.

    Args:
        cur: corners of the current scan.
        ref: corners of the reference.
        x_pred: predicted transform current → reference.
        gate_m: position gate.
        angle_gate_rad: the corner angle and both line directions (rotated by the
            prediction) must agree within this.

    Returns:
        Indices into `cur` and `ref` of the matched pairs.
    """
    empty = np.zeros(0, np.intp)
    if len(cur) == 0 or len(ref) == 0:
        return empty, empty
    p = apply(x_pred, cur.xy)
    d2 = np.sum((p[:, None, :] - ref.xy[None, :, :]) ** 2, axis=2)
    # Line directions are compared modulo π (a normal may flip with the side of the origin).
    da = cur.alpha_rad[:, None, :] + x_pred[2] - ref.alpha_rad[None, :, :]
    dir_ok = np.all(np.abs(np.sin(da)) < np.sin(angle_gate_rad), axis=2)
    shape_ok = np.abs(cur.angle_rad[:, None] - ref.angle_rad[None, :]) < angle_gate_rad
    d2 = np.where(dir_ok & shape_ok, d2, np.inf)
    best_ref = np.argmin(d2, axis=1)
    best_cur = np.argmin(d2, axis=0)
    i = np.arange(len(cur))
    ok = (best_cur[best_ref] == i) & (d2[i, best_ref] < gate_m * gate_m)
    return i[ok], best_ref[ok]


def consistent_pairs(src: FloatArray, dst: FloatArray, inlier_m: float) -> np.ndarray:
    """The largest set of pairs agreeing with one rigid transform (RANSAC over all pairs).

    Every two matches propose a transform; the proposal with the most inliers wins (ties: the
    smaller squared error). Exhaustive up to a few dozen matches, which is all a scan holds.

    Returns:
        A boolean inlier mask over the matches; all False with fewer than two matches.
    """
    m = src.shape[0]
    mask = np.zeros(m, dtype=bool)
    if m < 2:
        return mask
    ia, ib = _pairs_of(m)
    # Pairs whose two chords differ in length cannot be the same rigid pair.
    len_s = np.hypot(*(src[ib] - src[ia]).T)
    len_d = np.hypot(*(dst[ib] - dst[ia]).T)
    good = (np.abs(len_s - len_d) < 2.0 * inlier_m) & (len_s > 2.0 * inlier_m)
    ia, ib = ia[good], ib[good]
    if ia.size == 0:
        return mask
    theta, t = rigid_from_two_pairs(src[ia], src[ib], dst[ia], dst[ib])
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    px = c * src[None, :, 0] - s * src[None, :, 1] + t[:, 0:1]
    py = s * src[None, :, 0] + c * src[None, :, 1] + t[:, 1:2]
    err2 = (px - dst[None, :, 0]) ** 2 + (py - dst[None, :, 1]) ** 2
    inl = err2 < inlier_m * inlier_m
    count = inl.sum(axis=1)
    score = count - np.sum(np.where(inl, err2, 0.0), axis=1) / (inlier_m * inlier_m * (m + 1))
    return np.asarray(inl[int(np.argmax(score))])


@functools.lru_cache(maxsize=64)
def _pairs_of(m: int) -> tuple[IntArray, IntArray]:
    """Every pair (a, b), a < b, of m items: cached, as `np.triu_indices` costs more than the
    whole consistency check of a few matches. Read-only (shared between calls)."""
    ia, ib = np.triu_indices(m, k=1)
    ia.flags.writeable = ib.flags.writeable = False
    return ia, ib


def rotation_from_lines(
    cur: Lines, ref: Lines, theta_pred_rad: float, window_rad: float, sigma_rad: float
) -> float:
    """The rotation that best aligns the two scans' line directions, near a prediction.

    Every (current, reference) line pair votes for the rotation turning one onto the other
    (directions modulo π, so a normal flipped by the side of the origin votes the same), with
    a Gaussian kernel and a weight of the product of the lines' lengths; the mode within
    ±`window_rad` of the prediction wins. It is what walls say about rotation regardless of
    translation, so a bad constant-velocity guess (a robot starting to turn) is corrected
    before the point-to-line refinement, whose basin is a few degrees wide.

    Returns:
        The rotation (rad), or `theta_pred_rad` when no pair votes inside the window.
    """
    if len(cur) == 0 or len(ref) == 0:
        return theta_pred_rad
    w = np.minimum(cur.length_m, 3.0)[:, None] * np.minimum(ref.length_m, 3.0)[None, :]
    d = ref.alpha_rad[None, :] - cur.alpha_rad[:, None] - theta_pred_rad
    # Offsets from the prediction, wrapped to (−π/2, π/2].
    d = (np.remainder(d + 0.5 * np.pi, np.pi) - 0.5 * np.pi).ravel()
    near = np.abs(d) < window_rad + 3.0 * sigma_rad
    d, w = d[near], w.ravel()[near]
    if d.size == 0:
        return theta_pred_rad
    # The kernel density on a grid of σ/2 steps, as a histogram (votes split linearly between
    # their two grid nodes, which keeps their mean) convolved with the sampled Gaussian: a few
    # small-array calls instead of an exp per (grid node, vote).
    step = 0.5 * sigma_rad
    n_half = round(window_rad / step)
    pad = math.ceil(3.0 * sigma_rad / step)
    pos = d * (1.0 / step) + (n_half + pad)
    i0 = pos.astype(np.intp)  # pos > 0 by the window test above
    frac = pos - i0
    size = 2 * (n_half + pad) + 2
    hist = np.bincount(i0, w * (1.0 - frac), size) + np.bincount(i0 + 1, w * frac, size)
    kernel = np.exp(-0.5 * (np.arange(-pad, pad + 1) * (step / sigma_rad)) ** 2)
    score = np.convolve(hist, kernel, "same")[pad : pad + 2 * n_half + 1]
    k = int(np.argmax(score))
    offset = (k - n_half) * step
    # Parabolic refinement of the peak between its neighbours.
    if 0 < k < score.size - 1:
        s0, s1, s2 = float(score[k - 1]), float(score[k]), float(score[k + 1])
        den = s0 - 2.0 * s1 + s2
        off = 0.5 * (s0 - s2) / den if den < 0.0 else 0.0
        return theta_pred_rad + offset + off * step
    return theta_pred_rad + offset
