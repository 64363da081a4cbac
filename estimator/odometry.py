"""Wheel odometry as the estimator sees it: a validated, time-ordered track of the base's poses.

A base controller publishes its own integrated pose (x, y, θ in its own frame) at 20–100 Hz on
its own clock. Only increments between stamps mean anything, so the track keeps a short window of
samples and answers "how did the laser move between t₀ and t₁" by interpolation, and the noise
model says how far to trust that. Samples that cannot be fused — out of order, duplicated, with a
jump no robot makes, not finite — are counted and dropped; a long silence breaks the track (no
interpolation across it), and a clock that jumped back is detected and the track restarted.

Not thread-safe: a producer on another thread hands the estimator a `snapshot()`.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from estimator.scan import FloatArray
from estimator.types import Pose2

# Drop reasons, the keys of `OdometryTrack.dropped`.
NON_FINITE = "non_finite"
OUT_OF_ORDER = "out_of_order"
DUPLICATE = "duplicate"
ABSURD = "absurd"


@dataclass(frozen=True, slots=True)
class OdometryNoise:
    """Noise of a wheel-odometry increment: a typical differential drive on a warehouse floor.

    Standard deviations grow with the motion (wheel slip and scale errors are proportional to
    it) and have a floor (encoder quantisation, timing). Odometry errors are systematic over
    short increments, so the σ is proportional to the motion, not to its square root.

    Attributes:
        sigma_m_per_m: translation σ per metre travelled (scale error, slip).
        sigma_rad_per_rad: heading σ per radian turned (the wheel base's uncertainty).
        sigma_rad_per_m: heading σ per metre travelled (unequal wheel radii, uneven floor).
        sigma_m_per_rad: translation σ per radian turned (a spin in place is not exactly in place).
        sigma_across_m_per_m: σ across the path per metre travelled (side slip: castors, tyres
            deforming in a turn); the heading's error accrued on the way adds to it.
        floor_m: translation σ of any increment ...
        floor_rad: ... and rotation σ.
    """

    # Wide enough for the shared logs' robots, whose wheels and lidar disagree per scan by
    # 5 mm / 0.1–0.3° in the median and 2 cm / 1–3° at the 95th percentile.
    sigma_m_per_m: float = 0.1
    sigma_rad_per_rad: float = 0.1
    sigma_rad_per_m: float = 0.035
    sigma_m_per_rad: float = 0.05
    sigma_across_m_per_m: float = 0.02
    floor_m: float = 0.01
    floor_rad: float = math.radians(0.5)

    def covariance(self, increment: Pose2) -> FloatArray:
        """3×3 covariance of (x, y, θ) of `increment`, in the increment's start frame.

        A differential drive does not slip sideways: along its path the error is the wheels'
        scale and slip, across it the heading error accrued on the way (on average half the
        path's length times it), which is therefore correlated with the final heading's error.
        Built along the chord, then turned into the start frame.
        """
        x, y, a = increment.x_m, increment.y_m, abs(increment.theta_rad)
        d = math.hypot(x, y)
        s_along = self.floor_m + self.sigma_m_per_m * d + self.sigma_m_per_rad * a
        s_across = self.floor_m + self.sigma_across_m_per_m * d + self.sigma_m_per_rad * a
        s_path = self.sigma_rad_per_rad * a + self.sigma_rad_per_m * d  # accrued on the way
        lever = 0.5 * d
        v_path = s_path * s_path
        v_r = (self.floor_rad + s_path) ** 2
        v_across = s_across * s_across + lever * lever * v_path
        c_across_r = lever * v_path
        if d > 0.0:
            c, s = x / d, y / d
        else:
            c, s = 1.0, 0.0
        v_along = s_along * s_along
        return np.array(
            [
                [c * c * v_along + s * s * v_across, c * s * (v_along - v_across), -s * c_across_r],
                [c * s * (v_along - v_across), s * s * v_along + c * c * v_across, c * c_across_r],
                [-s * c_across_r, c * c_across_r, v_r],
            ]
        )


@dataclass(frozen=True, slots=True)
class OdometryLimits:
    """What a sample may imply before it is absurd, and when the track is stale or broken.

    Attributes:
        max_speed_mps: a sample implying a faster motion since the last one is absurd ...
        max_yaw_rate_rps: ... or a faster turn.
        max_gap_s: samples farther apart than this are not interpolated across.
        extrapolate_s: a query this far past the newest sample extends its last velocity.
        clock_jump_s: samples this far behind the newest mean the clock jumped back: restart.
    """

    max_speed_mps: float = 6.0
    max_yaw_rate_rps: float = 12.0
    max_gap_s: float = 0.5
    extrapolate_s: float = 0.05
    clock_jump_s: float = 1.0


class OdometryTrack:
    """The base's recent poses, validated as they arrive, interpolated on demand.

    Args:
        mount: the laser frame on the robot; `laser_*` answers are for the laser.
        noise: the increments' noise model.
        limits: plausibility and staleness.
        horizon_s: samples older than this behind the newest are forgotten.
    """

    def __init__(
        self,
        mount: Pose2 = Pose2(),  # noqa: B008 (Pose2 is frozen)
        noise: OdometryNoise | None = None,
        limits: OdometryLimits | None = None,
        horizon_s: float = 10.0,
    ) -> None:
        self.mount = mount
        self.noise = noise if noise is not None else OdometryNoise()
        self.limits = limits if limits is not None else OdometryLimits()
        self._horizon_ns = round(horizon_s * 1e9)
        # Plain lists: a scan asks for a few poses, and numpy's cost per call (microseconds)
        # would be most of the work. θ is unwrapped, so that it interpolates.
        self._t: list[int] = []
        self._xyt: list[tuple[float, float, float]] = []
        self._last: tuple[int, float, float, float] | None = None
        self.received = 0
        self.accepted = 0
        self.restarts = 0
        self.dropped: Counter[str] = Counter()

    # --- input -------------------------------------------------------------------------------

    def add(self, stamp_ns: int, pose: Pose2) -> str | None:
        """Take one sample of the base's integrated pose; None if kept, else why it was dropped."""
        self.received += 1
        reason = self._check(int(stamp_ns), pose)
        if reason is not None:
            self.dropped[reason] += 1
            return reason
        theta = pose.theta_rad
        if self._last is not None:
            # Unwrapped: the nearest turn to the last heading, so interpolation never spins.
            theta = self._last[3] + math.remainder(pose.theta_rad - self._last[3], math.tau)
        self._last = (int(stamp_ns), pose.x_m, pose.y_m, theta)
        self._t.append(int(stamp_ns))
        self._xyt.append((pose.x_m, pose.y_m, theta))
        if len(self._t) % 64 == 0:  # forget what is past the horizon, now and then
            old = bisect.bisect_left(self._t, self._t[-1] - self._horizon_ns)
            del self._t[:old], self._xyt[:old]
        self.accepted += 1
        return None

    def _check(self, stamp_ns: int, pose: Pose2) -> str | None:
        if not pose.is_finite() or max(abs(pose.x_m), abs(pose.y_m)) > 1e7:
            return NON_FINITE
        last = self._last
        if last is None:
            return None
        t0, x0, y0, th0 = last
        if stamp_ns == t0:
            return DUPLICATE
        if stamp_ns < t0:
            if t0 - stamp_ns > self.limits.clock_jump_s * 1e9:
                # The clock jumped back: what we hold is in the old time. Start again.
                self.clear()
                self.restarts += 1
                return None
            return OUT_OF_ORDER
        dt = (stamp_ns - t0) * 1e-9
        if dt <= self.limits.max_gap_s:
            lim = self.limits
            dist = math.hypot(pose.x_m - x0, pose.y_m - y0)
            turn = abs(math.remainder(pose.theta_rad - th0, math.tau))
            # A small allowance over the limits for jitter in the base's own stamps.
            if dist > lim.max_speed_mps * dt + 0.05 or turn > lim.max_yaw_rate_rps * dt + 0.05:
                return ABSURD
        return None

    def clear(self) -> None:
        """Forget every sample (the counters stay)."""
        self._t, self._xyt = [], []
        self._last = None

    def snapshot(self) -> OdometryTrack:
        """A copy holding the same samples, for another thread to query."""
        out = OdometryTrack(self.mount, self.noise, self.limits)
        out._horizon_ns = self._horizon_ns
        out._t, out._xyt, out._last = list(self._t), list(self._xyt), self._last
        out.received, out.accepted, out.restarts = self.received, self.accepted, self.restarts
        out.dropped = Counter(self.dropped)
        return out

    # --- queries -----------------------------------------------------------------------------

    @property
    def newest_ns(self) -> int | None:
        """Stamp of the newest sample kept, or None when there is none."""
        return self._last[0] if self._last is not None else None

    def __len__(self) -> int:
        return len(self._t)

    def samples(self) -> tuple[np.ndarray, FloatArray]:
        """The samples kept: stamps (n,) in ns and poses (n, 3; θ unwrapped)."""
        return np.array(self._t, dtype=np.int64), np.array(self._xyt).reshape(-1, 3)

    def _span(self, lo_ns: int, hi_ns: int) -> tuple[int, int] | None:
        """Indices [i, j] of the samples that bracket [lo, hi], or None if not covered: before
        the oldest sample, more than `extrapolate_s` past the newest, or across a gap longer
        than `max_gap_s` (a query at a sample's own stamp needs no interpolation)."""
        t, lim = self._t, self.limits
        n = len(t)
        if n < 2 or lo_ns < t[0] or hi_ns > t[-1] + lim.extrapolate_s * 1e9:
            return None
        i = min(max(bisect.bisect_right(t, lo_ns) - 1, 0), n - 2)
        j = min(max(bisect.bisect_left(t, hi_ns), i + 1), n - 1)
        gap_ns = lim.max_gap_s * 1e9
        for k in range(i, j):
            if t[k + 1] - t[k] > gap_ns and not (lo_ns == hi_ns and lo_ns in (t[k], t[k + 1])):
                return None
        return i, j

    def _base_pose_at(self, stamp_ns: int) -> tuple[float, float, float] | None:
        """The base's pose (θ unwrapped) at one stamp, or None if not covered."""
        span = self._span(stamp_ns, stamp_ns)
        if span is None:
            return None
        k = span[0]
        t0, t1 = self._t[k], self._t[k + 1]
        u = (stamp_ns - t0) / (t1 - t0)
        (x0, y0, h0), (x1, y1, h1) = self._xyt[k], self._xyt[k + 1]
        return (x0 + u * (x1 - x0), y0 + u * (y1 - y0), h0 + u * (h1 - h0))

    def laser_between(self, t0_ns: int, t1_ns: int) -> Pose2 | None:
        """The laser's motion from t₀ to t₁, in its frame at t₀, or None if not covered."""
        p0, p1 = self._base_pose_at(int(t0_ns)), self._base_pose_at(int(t1_ns))
        if p0 is None or p1 is None:
            return None
        (x0, y0, th0), (x1, y1, th1) = p0, p1
        c, s = math.cos(th0), math.sin(th0)
        dx, dy = x1 - x0, y1 - y0
        # Unwrapped θ keeps a full turn a full turn; `Pose2` wraps it (a scan never turns 180°).
        base = Pose2(c * dx + s * dy, -s * dx + c * dy, th1 - th0)
        m = self.mount
        return m.inverse().compose(base).compose(m)

    def laser_motion_during(self, stamp_ns: int, offsets_s: FloatArray) -> FloatArray | None:
        """The laser's pose at each beam time `stamp + offset` in its frame at the stamp:
        (n, 3) of x, y, θ, or None if not covered. For the deskew.

        The few samples around the sweep are moved into the laser's frame at the stamp (plain
        floats), then interpolated at the beams' times: three numpy calls for any beam count.
        """
        lo = stamp_ns + round(float(offsets_s.min()) * 1e9)
        hi = stamp_ns + round(float(offsets_s.max()) * 1e9)
        span = self._span(min(lo, stamp_ns), max(hi, stamp_ns))
        origin = self._base_pose_at(stamp_ns)
        if span is None or origin is None:
            return None
        x0, y0, th0 = origin
        c0, s0 = math.cos(th0), math.sin(th0)
        m = self.mount
        cm, sm = math.cos(m.theta_rad), math.sin(m.theta_rad)
        rel_s, xs, ys, ths = [], [], [], []
        i, j = span
        for k in range(i, j + 1):
            x, y, th = self._xyt[k]
            dx, dy, dth = x - x0, y - y0, th - th0
            bx, by = c0 * dx + s0 * dy, -s0 * dx + c0 * dy  # the base, in its frame at the stamp
            # Laser = mount⁻¹ ∘ base ∘ mount: p_l = R(−m)(b + R(dθ) m_t − m_t).
            cd, sd = math.cos(dth), math.sin(dth)
            px = bx + cd * m.x_m - sd * m.y_m - m.x_m
            py = by + sd * m.x_m + cd * m.y_m - m.y_m
            rel_s.append((self._t[k] - stamp_ns) * 1e-9)
            xs.append(cm * px + sm * py)
            ys.append(-sm * px + cm * py)
            ths.append(dth)
        end_s = (hi - stamp_ns) * 1e-9
        if end_s > rel_s[-1]:  # past the newest sample: its last piece, extended
            u = (end_s - rel_s[-2]) / (rel_s[-1] - rel_s[-2])
            for v in (xs, ys, ths):
                v.append(v[-2] + u * (v[-1] - v[-2]))
            rel_s.append(end_s)
        return np.column_stack(
            (
                np.interp(offsets_s, rel_s, xs),
                np.interp(offsets_s, rel_s, ys),
                np.interp(offsets_s, rel_s, ths),
            )
        )

    def covariance(self, increment: Pose2) -> FloatArray:
        """The noise model's covariance of a laser increment. The model is built along the
        increment's own chord, so a laser mounted turned on the base gets it turned; one mounted
        off the axle sees a turn as a short arc of its own (`sigma_m_per_rad`)."""
        return self.noise.covariance(increment)
