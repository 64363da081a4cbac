"""Corner association and the rotation vote: what the registration starts from.

Corners are matched by nearest neighbour around their predicted position, then a RANSAC over
pairs keeps the largest rigidly consistent set, so one wrong match cannot spoil a pose. The
rotation is voted for by every pair of line directions near the prediction.
"""

from __future__ import annotations

import numpy as np

from estimator import kernels
from estimator.corners import Corners
from estimator.lines import Lines
from estimator.params import MatchParams
from estimator.scan import FloatArray
from estimator.segments import IntArray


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
    ci, ri = kernels.active().match_corners(
        cur.xy,
        cur.alpha_rad,
        cur.angle_rad,
        ref.xy,
        ref.alpha_rad,
        ref.angle_rad,
        np.ascontiguousarray(x_pred, dtype=np.float64),
        float(gate_m),
        float(angle_gate_rad),
    )
    return np.asarray(ci), np.asarray(ri)


def consistent_pairs(src: FloatArray, dst: FloatArray, inlier_m: float) -> np.ndarray:
    """The largest set of pairs agreeing with one rigid transform (RANSAC over all pairs).

    Every two matches propose a transform; the proposal with the most inliers wins (ties: the
    smaller squared error). Exhaustive up to a few dozen matches, which is all a scan holds.

    Returns:
        A boolean inlier mask over the matches; all False with fewer than two matches.
    """
    return np.asarray(
        kernels.active().consistent_pairs(
            np.ascontiguousarray(src, dtype=np.float64).reshape(-1, 2),
            np.ascontiguousarray(dst, dtype=np.float64).reshape(-1, 2),
            float(inlier_m),
        )
    )


def rotation_from_lines(
    cur: Lines, ref: Lines, theta_pred_rad: float, params: MatchParams
) -> float:
    """The rotation that best aligns the two scans' line directions, near a prediction.

    Every (current, reference) line pair votes for the rotation turning one onto the other
    (directions modulo π, so a normal flipped by the side of the origin votes the same), with
    a Gaussian kernel of `params.rotation_sigma_rad` and a weight of the product of the lines'
    lengths (each capped at `params.vote_length_cap_m`); the mode within
    ±`params.rotation_window_rad` of the prediction wins. It is what walls say about rotation
    regardless of translation, so a bad constant-velocity guess (a robot starting to turn) is
    corrected before the point-to-line refinement, whose basin is a few degrees wide.

    Returns:
        The rotation (rad), or `theta_pred_rad` when no pair votes inside the window.
    """
    if len(cur) == 0 or len(ref) == 0:
        return theta_pred_rad
    return float(
        kernels.active().rotation_vote(
            cur.alpha_rad,
            cur.length_m,
            ref.alpha_rad,
            ref.length_m,
            float(theta_pred_rad),
            float(params.rotation_window_rad),
            float(params.rotation_sigma_rad),
            float(params.vote_length_cap_m),
        )
    )
