"""Motion-distortion correction: every beam's point moved into the frame at the scan's stamp."""

from __future__ import annotations

import numpy as np

from estimator.scan import FloatArray


def deskew(
    xy: FloatArray,
    time_offsets_s: FloatArray,
    velocity: tuple[float, float, float],
    acceleration: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> FloatArray:
    """Move each point from the sensor pose at its beam's time to the pose at the stamp.

    The sensor moves at `velocity` (vx, vy, ω) in the laser frame on average over the sweep,
    changing at `acceleration` (m/s², rad/s²) about the beams' mean time τ̄: at time τ after
    the stamp it has moved by v τ + a q(τ), turned by ω τ + α q(τ), with q(τ) = ½ τ (τ − 2τ̄)
    (first order in the turn: a scan lasts 0.1–0.2 s). A point q seen then is R(θ(τ)) q + p(τ)
    in the stamp's frame. Ignoring a 1.5 rad/s² spin-up would bend a 0.1 s sweep by α T² / 8,
    0.1°, in its middle. A driver stamps a scan at its first beam; a log reader may centre the
    times on the stamp (τ < 0 for the early beams).

    Args:
        xy: (n, 2) points, each in the sensor frame of its own beam.
        time_offsets_s: (n,) each beam's time since the stamp.
        velocity: (vx m/s, vy m/s, ω rad/s) of the laser in its own frame, the sweep's mean.
        acceleration: (ax m/s², ay m/s², α rad/s²), about the beams' mean time.

    Returns:
        (n, 2) points in the frame at the stamp.
    """
    vx, vy, omega = velocity
    ax, ay, alpha = acceleration
    accelerating = ax != 0.0 or ay != 0.0 or alpha != 0.0
    if not accelerating and vx == 0.0 and vy == 0.0 and omega == 0.0:
        return xy
    tau = time_offsets_s
    theta, px, py = omega * tau, vx * tau, vy * tau
    if accelerating:
        q = 0.5 * tau * (tau - 2.0 * float(tau.mean()))
        theta, px, py = theta + alpha * q, px + ax * q, py + ay * q
    c, s = np.cos(theta), np.sin(theta)
    return np.column_stack((c * xy[:, 0] - s * xy[:, 1] + px, s * xy[:, 0] + c * xy[:, 1] + py))
