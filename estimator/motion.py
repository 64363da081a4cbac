"""The constant-velocity motion model that predicts each scan and fills what it cannot see."""

from __future__ import annotations

import math

from estimator.params import MotionParams
from estimator.types import Pose2

# Scan period tracking: an exponential average over about this many scans.
PERIOD_SMOOTHING = 0.1
# Time gaps are trusted for scaling the prediction only within this ratio of the usual period
# (1 = the next scan, 2–3 = one or two scans dropped). Logs whose stamps jitter (Intel's step
# back, or bunch up 1 ms apart) then predict one scan's motion per scan instead of nonsense.
MIN_RATIO, MAX_RATIO = 0.6, 3.5


class ConstantVelocity:
    """Predicts the next scan's motion from the last one, scaled by the time between scans.

    Args:
        params: the robot's physical limits (`max_speed_mps`, `max_yaw_rate_rps`: the velocity
            it keeps never exceeds them, whatever a measurement said), the damping of a lost
            scan (`coast_damping`) and the clip of the period tracking (`period_clip`).
    """

    def __init__(self, params: MotionParams) -> None:
        self.max_speed_mps = params.max_speed_mps
        self.max_yaw_rate_rps = params.max_yaw_rate_rps
        self._damping = params.coast_damping
        self._clip = params.period_clip
        self._increment = Pose2()
        self._period_s = 0.0
        self._stamp_ns: int | None = None

    def reset(self) -> None:
        """Forget the motion: the next prediction is standing still."""
        self._increment = Pose2()
        self._period_s = 0.0
        self._stamp_ns = None

    def _ratio(self, stamp_ns: int) -> float | None:
        """Time since the last scan in units of the usual period, if it is plausible."""
        if self._stamp_ns is None or self._period_s <= 0.0:
            return None
        ratio = (stamp_ns - self._stamp_ns) * 1e-9 / self._period_s
        return ratio if MIN_RATIO <= ratio <= MAX_RATIO else None

    def predict(self, stamp_ns: int) -> Pose2:
        """The expected motion from the last scan to one at `stamp_ns`, in the last laser frame."""
        inc = self._increment
        k = self._ratio(stamp_ns) or 1.0
        return Pose2(inc.x_m * k, inc.y_m * k, inc.theta_rad * k)

    def update(self, increment: Pose2, stamp_ns: int) -> None:
        """Record the measured motion `increment` (last laser frame) that ended at `stamp_ns`."""
        k = self._ratio(stamp_ns) or 1.0
        # Stored per usual period, so that a dropped scan does not double the next prediction.
        self._increment = self._limited(
            Pose2(increment.x_m / k, increment.y_m / k, increment.theta_rad / k)
        )
        self._track_period(stamp_ns)

    def period_s(self, stamp_ns: int) -> float | None:
        """The time the motion since the last scan took, as the prediction counts it (the
        usual period scaled by a plausible gap), or None while the period is unknown."""
        if self._period_s <= 0.0:
            return None
        return (self._ratio(stamp_ns) or 1.0) * self._period_s

    def _limited(self, inc: Pose2) -> Pose2:
        """`inc` (one period's motion) scaled down to the physical limits."""
        if self._period_s <= 0.0:
            return inc
        speed = math.hypot(inc.x_m, inc.y_m) / self._period_s
        k_v = min(1.0, self.max_speed_mps / speed) if speed > 0.0 else 1.0
        rate = abs(inc.theta_rad) / self._period_s
        k_w = min(1.0, self.max_yaw_rate_rps / rate) if rate > 0.0 else 1.0
        return Pose2(inc.x_m * k_v, inc.y_m * k_v, inc.theta_rad * k_w)

    def implied_velocity(self, increment: Pose2, stamp_ns: int) -> tuple[float, float, float]:
        """The velocity that `increment` (since the last scan) ending at `stamp_ns` means, or the
        current one while the period is unknown."""
        if self._period_s <= 0.0:
            return self.velocity
        dt = (self._ratio(stamp_ns) or 1.0) * self._period_s
        return (increment.x_m / dt, increment.y_m / dt, increment.theta_rad / dt)

    def coast(self, stamp_ns: int) -> None:
        """A scan at `stamp_ns` could not be measured: keep the velocity, damped.

        The motion is damped (`MotionParams.coast_damping`: halved) per lost scan so that a
        blind estimator slows to a stop instead of extrapolating an old velocity without bound.
        """
        inc, k = self._increment, self._damping
        self._increment = Pose2(k * inc.x_m, k * inc.y_m, k * inc.theta_rad)
        self._track_period(stamp_ns)

    def _track_period(self, stamp_ns: int) -> None:
        if self._stamp_ns is not None:
            dt = (stamp_ns - self._stamp_ns) * 1e-9
            if dt > 0.0:
                if self._period_s <= 0.0:
                    self._period_s = dt
                else:
                    # Clipped (`MotionParams.period_clip`) so that one odd gap (a drop, a stamp
                    # burst) moves it little.
                    p, (lo, hi) = self._period_s, self._clip
                    self._period_s += PERIOD_SMOOTHING * (min(max(dt, lo * p), hi * p) - p)
        self._stamp_ns = stamp_ns

    @property
    def velocity(self) -> tuple[float, float, float]:
        """(vx m/s, vy m/s, ω rad/s) in the laser frame; zero while the scan period is unknown."""
        if self._period_s <= 0.0:
            return (0.0, 0.0, 0.0)
        inc, dt = self._increment, self._period_s
        return (inc.x_m / dt, inc.y_m / dt, inc.theta_rad / dt)
