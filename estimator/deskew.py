"""Motion-distortion correction: every beam's point moved into the frame at the scan's stamp."""

from __future__ import annotations

import numpy as np

from estimator.scan import FloatArray


def deskew(
    xy: FloatArray, time_offsets_s: FloatArray, velocity: tuple[float, float, float]
) -> FloatArray:
    """Move each point from the sensor pose at its beam's time to the pose at the stamp.

    With constant velocity (vx, vy, ω) in the laser frame, the sensor at time τ after the
    stamp is at (v τ, ω τ) (first order in τ: a scan lasts 0.1–0.2 s), so a point q seen
    then is R(ω τ) q + v τ in the stamp's frame. A driver stamps a scan at its first beam;
    a log reader may centre the times on the stamp (τ < 0 for the early beams).

    Args:
        xy: (n, 2) points, each in the sensor frame of its own beam.
        time_offsets_s: (n,) each beam's time since the stamp.
        velocity: (vx m/s, vy m/s, ω rad/s) of the laser in its own frame.

    Returns:
        (n, 2) points in the frame at the stamp.
    """
    vx, vy, omega = velocity
    if vx == 0.0 and vy == 0.0 and omega == 0.0:
        return xy
    tau = time_offsets_s
    c, s = np.cos(omega * tau), np.sin(omega * tau)
    return np.column_stack(
        (c * xy[:, 0] - s * xy[:, 1] + vx * tau, s * xy[:, 0] + c * xy[:, 1] + vy * tau)
    )
