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
        self.max_accel_mps2 = params.max_accel_mps2
        self.max_yaw_accel_rps2 = params.max_yaw_accel_rps2
        self._damping = params.coast_damping
        self._clip = params.period_clip
        self._increment = Pose2()
        self._period_s = 0.0
        self._stamp_ns: int | None = None
        self._acceleration = SustainedAcceleration()
        self._measured = False  # the increment held was measured, not damped or reset

    def reset(self) -> None:
        """Forget the motion: the next prediction is standing still."""
        self._increment = Pose2()
        self._period_s = 0.0
        self._stamp_ns = None
        self._acceleration.reset()
        self._measured = False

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
        new = self._limited(Pose2(increment.x_m / k, increment.y_m / k, increment.theta_rad / k))
        if self._period_s > 0.0 and self._measured:  # (a coasted increment was no motion's)
            old, per_s2 = self._increment, self._period_s**-2
            self._acceleration.add(
                (
                    (new.x_m - old.x_m) * per_s2,
                    (new.y_m - old.y_m) * per_s2,
                    (new.theta_rad - old.theta_rad) * per_s2,
                )
            )
        self._increment = new
        self._measured = True
        self._track_period(stamp_ns)

    def sweep_velocity(
        self, stamp_ns: int, mean_tau_s: float, increment: Pose2 | None = None
    ) -> tuple[float, float, float]:
        """The mean velocity over the sweep stamped `stamp_ns`, whose beams lie `mean_tau_s`
        after the stamp on average, for its deskew: the velocity of the last interval measured
        (or, with `increment`, the one this scan's own pose implies since the last), carried
        from that interval's middle to the sweep's middle by the sustained acceleration.

        A velocity measured over an interval is that of its middle; the sweep's middle comes
        one to two intervals later. In a 1.5 rad/s² spin that lag alone is 0.15–0.3 rad/s on a
        10 Hz lidar, and the deskew then turns the scan by up to half a degree.
        """
        if increment is None:
            velocity = self.velocity
            back_s = 0.5 * self._period_s  # the last interval ended at the last stamp
            since_s = (stamp_ns - self._stamp_ns) * 1e-9 if self._stamp_ns is not None else 0.0
        else:
            velocity = self.implied_velocity(increment, stamp_ns)
            since_s = 0.0  # this interval ends at this scan's stamp
            back_s = 0.5 * (stamp_ns - self._stamp_ns) * 1e-9 if self._stamp_ns is not None else 0.0
        ahead_s = back_s + since_s + mean_tau_s
        ax, ay, aw = self._acceleration.sustained()
        vx, vy, w = (
            velocity[0] + ax * ahead_s,
            velocity[1] + ay * ahead_s,
            velocity[2] + aw * ahead_s,
        )
        # Never beyond what the robot can do (the limits `_limited` keeps the increments in).
        speed = math.hypot(vx, vy)
        k_v = min(1.0, self.max_speed_mps / speed) if speed > 0.0 else 1.0
        w = min(max(w, -self.max_yaw_rate_rps), self.max_yaw_rate_rps)
        return (vx * k_v, vy * k_v, w)

    def sweep_acceleration(self) -> tuple[float, float, float]:
        """The acceleration to deskew a sweep with (ax, ay m/s², α rad/s², laser frame): the
        sustained one (`SustainedAcceleration`), within the robot's limits."""
        ax, ay, aw = self._acceleration.sustained()
        accel = math.hypot(ax, ay)
        k = min(1.0, self.max_accel_mps2 / accel) if accel > 0.0 else 1.0
        lim = self.max_yaw_accel_rps2
        return (ax * k, ay * k, min(max(aw, -lim), lim))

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
        self._acceleration.reset()  # a damping is not the robot's acceleration
        self._measured = False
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


class SustainedAcceleration:
    """The robot's acceleration (x, y, θ per s²) as the velocity's changes from scan to scan
    show it, where it is sustained: per component, an average over about the last two changes
    (each new one weighs half), taken only while the last two changes agree in sign with it.
    One scan's velocity is noisy, a difference of two more so: extrapolated, an acceleration
    that is not kept up (the end of a speed ramp, a registration's wobble) would amplify that
    noise. (The last two changes alone, unaveraged, were measured to do that: people crossing
    a straight drive, 95 % → 68 % of the poses inside their 95 % ellipse.)
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget it: after a gap or a reset no change is known."""
        self._average = (0.0, 0.0, 0.0)
        self._last: tuple[tuple[float, float, float], ...] = ()

    def add(self, change_per_s2: tuple[float, float, float]) -> None:
        """One more change of the velocity, divided by the time it took."""
        m0, m1, m2 = self._average
        c0, c1, c2 = change_per_s2
        self._average = (0.5 * (m0 + c0), 0.5 * (m1 + c1), 0.5 * (m2 + c2))
        self._last = (change_per_s2, *self._last[:1])

    def sustained(self) -> tuple[float, float, float]:
        """The average, per component, where the last two changes and it agree in sign; else 0."""
        if len(self._last) < 2:
            return (0.0, 0.0, 0.0)
        (a0, a1, a2), (b0, b1, b2) = self._last
        m0, m1, m2 = self._average
        return (
            m0 if a0 * b0 > 0.0 and a0 * m0 > 0.0 else 0.0,
            m1 if a1 * b1 > 0.0 and a1 * m1 > 0.0 else 0.0,
            m2 if a2 * b2 > 0.0 and a2 * m2 > 0.0 else 0.0,
        )
