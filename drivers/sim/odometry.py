"""The robot base's wheel odometry: the pose its controller integrates from the wheel encoders.

A base controller samples its encoders on its own clock (here 50 Hz, at a random phase against
the lidar's scans and with a little jitter) and integrates the distance and heading increments
into a pose in its own `odom` frame. The increments carry what real wheels get wrong: a
systematic distance scale (worn or mis-measured tyres, ~2 %), a systematic rotation scale (the
effective wheel base, ~1.5 %), and random-walk noise in distance and heading (slip, encoder
quantisation). Nothing corrects it, so it drifts without bound, which is what the lidar
localiser is there to fix.

The encoders only measure motion along the wheels: a lateral (body vy) component of the true
motion never reaches the odometry.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from drivers.sim.trajectory import Motion
from estimator.scan import FloatArray
from estimator.types import Pose2

TWO_PI = 2.0 * math.pi
# 5-point Gauss–Legendre on [0, 1], for ∫ vx dt over one sample interval when the motion has no
# exact odometer.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W


@runtime_checkable
class Odometer(Protocol):
    """A motion that knows the distance it has driven along body x in closed form."""

    def odometer_at(self, t_s: npt.ArrayLike) -> FloatArray: ...


@runtime_checkable
class _Velocities(Protocol):
    """A motion with vectorised body velocities (`Trajectory`, `PathMotion`)."""

    def velocities_at(self, t_s: npt.ArrayLike) -> FloatArray: ...


def _wrap(theta_rad: FloatArray) -> FloatArray:
    return np.asarray(np.pi - np.mod(np.pi - theta_rad, TWO_PI))


class WheelOdometry:
    """Wheel odometry of a robot moving along `motion`, sampled from `start_s` for `duration_s`.

    Args:
        motion: the robot's true motion.
        rate_hz: the base controller's publishing rate.
        scale_error_dist: relative distance error: the odometry reports (1 + this) × the true
            distance driven.
        scale_error_rot: relative rotation error: it reports (1 + this) × the true turn.
        dist_noise_m_per_sqrt_m: random-walk noise in distance, σ after driving 1 m.
        heading_noise_rad_per_sqrt_rad: random-walk noise in heading per turn, σ after 1 rad.
        heading_noise_rad_per_sqrt_m: random-walk noise in heading from driving (unequal wheel
            slip), σ after 1 m.
        jitter_s: sample times are uniformly within ±jitter_s of the nominal 1/rate_hz grid.
        seed: seeds the phase, jitter and noise; a seed gives the same samples every time.
        start_s: earliest sample time, simulation seconds.
        duration_s: length of the sampled run, seconds.

    Attributes: the arguments above, and `phase_s`, the first nominal sample's delay after
    `start_s`, in [0, 1/rate_hz).
    """

    def __init__(
        self,
        motion: Motion,
        *,
        rate_hz: float = 50.0,
        scale_error_dist: float = 0.02,
        scale_error_rot: float = 0.015,
        dist_noise_m_per_sqrt_m: float = 0.003,
        heading_noise_rad_per_sqrt_rad: float = math.radians(0.2),
        heading_noise_rad_per_sqrt_m: float = math.radians(0.05),
        jitter_s: float = 0.001,
        seed: int = 0,
        start_s: float = 0.0,
        duration_s: float,
    ) -> None:
        if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be positive and finite, got {rate_hz}")
        if not (0.0 <= jitter_s < 0.5 / rate_hz):
            raise ValueError(f"jitter_s must be in [0, half a period), got {jitter_s}")
        noises = (dist_noise_m_per_sqrt_m, heading_noise_rad_per_sqrt_rad)
        if min(*noises, heading_noise_rad_per_sqrt_m) < 0.0:
            raise ValueError("noise magnitudes must be >= 0")
        if not (duration_s > 0.0 and math.isfinite(duration_s) and math.isfinite(start_s)):
            raise ValueError(f"need a finite start_s and duration_s > 0, got {duration_s}")
        self.motion = motion
        self.rate_hz = float(rate_hz)
        self.scale_error_dist = float(scale_error_dist)
        self.scale_error_rot = float(scale_error_rot)
        self.dist_noise_m_per_sqrt_m = float(dist_noise_m_per_sqrt_m)
        self.heading_noise_rad_per_sqrt_rad = float(heading_noise_rad_per_sqrt_rad)
        self.heading_noise_rad_per_sqrt_m = float(heading_noise_rad_per_sqrt_m)
        self.jitter_s = float(jitter_s)
        self.seed = int(seed)
        self.start_s = float(start_s)
        self.duration_s = float(duration_s)

        rng = np.random.default_rng(seed)
        period_s = 1.0 / self.rate_hz
        self.phase_s = float(rng.uniform(0.0, period_s))
        n = max(math.floor((self.duration_s - self.phase_s) * self.rate_hz) + 1, 1)
        nominal = self.start_s + self.phase_s + period_s * np.arange(n)
        # Jitter less than half a period keeps the stamps strictly increasing.
        stamps = nominal + rng.uniform(-self.jitter_s, self.jitter_s, n)
        self._stamps = np.asarray(stamps, dtype=np.float64)
        self._poses = self._integrate(rng)
        self._stamps.setflags(write=False)
        self._poses.setflags(write=False)
        self._theta_unwrapped = np.unwrap(self._poses[:, 2])

    def _true_increments(self) -> tuple[FloatArray, FloatArray]:
        """Distance driven along body x and heading change between consecutive samples."""
        t = self._stamps
        heading = self.motion.poses_at(t)[:, 2]
        dtheta = _wrap(np.diff(heading))  # a sample interval never turns by π or more
        if isinstance(self.motion, Odometer):
            return np.diff(self.motion.odometer_at(t)), dtheta
        step = np.diff(t)
        quad_t = t[:-1, None] + step[:, None] * _GL_X[None, :]
        vx = _body_vx(self.motion, quad_t.reshape(-1)).reshape(quad_t.shape)
        return np.asarray((vx @ _GL_W) * step), dtheta

    def _integrate(self, rng: np.random.Generator) -> FloatArray:
        dist, dtheta = self._true_increments()
        m = len(dist)
        noise = rng.standard_normal((3, m))
        sqrt_d, sqrt_th = np.sqrt(np.abs(dist)), np.sqrt(np.abs(dtheta))
        # Random walks: variance grows with the distance (or angle) driven, not with time.
        meas_d = (1.0 + self.scale_error_dist) * dist + (
            self.dist_noise_m_per_sqrt_m * sqrt_d * noise[0]
        )
        meas_th = (
            (1.0 + self.scale_error_rot) * dtheta
            + self.heading_noise_rad_per_sqrt_rad * sqrt_th * noise[1]
            + self.heading_noise_rad_per_sqrt_m * sqrt_d * noise[2]
        )
        # Each increment as a circle arc (constant curvature over 20 ms): the chord is
        # d·sinc(Δθ/2), along the mean heading. Exact for lines, spins and arcs.
        theta = np.concatenate(([0.0], np.cumsum(meas_th)))
        half = 0.5 * meas_th
        small = np.abs(half) < 1e-8
        sinc = np.where(small, 1.0 - half * half / 6.0, np.sin(half) / np.where(small, 1.0, half))
        chord = meas_d * sinc
        mid = theta[:-1] + half
        x = np.concatenate(([0.0], np.cumsum(chord * np.cos(mid))))
        y = np.concatenate(([0.0], np.cumsum(chord * np.sin(mid))))
        return np.column_stack((x, y, _wrap(theta)))

    def samples(self) -> tuple[FloatArray, FloatArray]:
        """(stamps_s (n,), poses (n, 3) of x_m, y_m, theta_rad): base_link in odom.

        The odom frame is the robot's pose at the first sample; theta is wrapped to (−π, π].
        The arrays are read-only.
        """
        return self._stamps, self._poses

    def pose_at(self, t_s: float) -> Pose2:
        """The odometry pose at t_s, interpolated linearly between samples (held at the ends)."""
        t = self._stamps
        x = float(np.interp(t_s, t, self._poses[:, 0]))
        y = float(np.interp(t_s, t, self._poses[:, 1]))
        th = float(_wrap(np.interp([t_s], t, self._theta_unwrapped))[0])
        return Pose2(x, y, th)


def _body_vx(motion: Motion, t_s: FloatArray) -> FloatArray:
    """Forward body velocity of `motion` at t_s, vectorised when the motion offers it."""
    if isinstance(motion, _Velocities):
        return np.asarray(motion.velocities_at(t_s), dtype=np.float64)[:, 0]
    return np.array([motion.velocity_at(float(t))[0] for t in t_s])
