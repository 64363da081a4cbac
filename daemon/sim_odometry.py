"""The simulated robot base: wheel odometry of a fake lidar's robot, published like a real base's.

`SimOdometry` follows a running `SimDevice`: its simulated clock (sim seconds, mapped to this
host's monotonic clock by the device's `wall_time`, and from there to the Unix epoch the driver
stamps scans with), so that each odometry sample carries the epoch stamp of the moment the
simulated robot was there and the scans and the odometry agree to within the pty's latency (a
few ms). Samples come from `drivers.sim.odometry.WheelOdometry` (2 % distance and 1.5 % rotation
scale error, random-walk noise, 50 Hz), generated a window at a time (the default route loops
forever) and chained into one continuous pose in the base's own odom frame. A sample is
published when the simulated clock passes its stamp, as a base controller would.

When the device stops streaming (unplugged, the client closed it) nothing is published; when it
streams again its clock has moved on, and so does the odometry (the track sees a gap).

Used by the daemon's embedded default (`lidar.model = "sim"`) and by `lidarloc sim --odometry`.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from estimator.scan import FloatArray
from estimator.types import Pose2
from protocol.codec import Codec
from protocol.messages import Odometry

if TYPE_CHECKING:
    import zenoh

    from drivers.fake import SimDevice
    from drivers.sim import World
    from drivers.sim.trajectory import Motion

WINDOW_S = 20.0  # odometry generated this far ahead at a time (50 Hz: 1000 samples)
TICK_S = 0.01  # publish what is due every 10 ms (the base's own 50 Hz has 20 ms between samples)


def sim_world_and_motion(scenario: str, seed: int) -> tuple[World, Motion]:
    """The world and robot route of a named scenario, or of the default loop for "".

    Raises:
        ValueError: an unknown scenario (the message lists the known ones).
    """
    if not scenario:
        from drivers.sim import default_trajectory, default_warehouse

        return default_warehouse(seed), default_trajectory()
    from drivers.sim.scenarios import make_scenario

    chosen = make_scenario(scenario, seed)
    return chosen.world, chosen.motion


class _Window:
    """One stretch of generated odometry, chained onto the previous one's end."""

    def __init__(self, stamps_s: FloatArray, poses: FloatArray) -> None:
        self.stamps_s = stamps_s
        self.poses = poses  # (n, 3) of x, y, θ in the chained odom frame, θ unwrapped


class SimOdometry:
    """Publishes the wheel odometry of `fake`'s robot with `put(payload)` from a thread.

    Args:
        fake: the simulated lidar whose robot (its simulator's trajectory) the base follows.
        put: sends one encoded sample (e.g. a Zenoh publisher's `put`).
        rate_hz: the base's sample rate.
        seed: seeds the odometry errors.
        codec: the wire (JSON by default).
        stamp_offset_s: added to every stamp: a base whose clock is off (tests).
    """

    def __init__(
        self,
        fake: SimDevice,
        put: Callable[[bytes], None],
        *,
        rate_hz: float = 50.0,
        seed: int = 0,
        codec: Codec | None = None,
        stamp_offset_s: float = 0.0,
    ) -> None:
        if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= 10_000.0):
            raise ValueError(f"odometry rate must be in (0, 10000] Hz, got {rate_hz}")
        self.fake = fake
        self.rate_hz = float(rate_hz)
        self.seed = int(seed)
        self.stamp_offset_s = float(stamp_offset_s)
        self._put = put
        self._codec = codec or Codec()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._windows: list[_Window] = []
        self._generated = 0
        self._origin_s: float | None = None  # monotonic time of sim time 0, this stream
        self._cursor_s = 0.0  # sim time of the last sample published
        self.published = 0
        self.errors = 0
        self.paused = threading.Event()  # set: publish nothing (a base that stopped)

    # -- lifetime -----------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="sim-odometry", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    def _run(self) -> None:
        while not self._stop.wait(TICK_S):
            try:
                self.tick(time.monotonic())
            except Exception:  # a failed put must not end the base's publishing
                self.errors += 1

    # -- one step -----------------------------------------------------------------------------

    def tick(self, now_s: float) -> int:
        """Publish every sample whose simulated time passed by monotonic time `now_s`."""
        fake = self.fake
        if not fake.streaming:
            self._origin_s = None
            return 0
        scale = fake.time_scale
        origin = fake.wall_time(0.0)
        if origin != fake.wall_time(0.0):
            return 0  # the device (re)started its stream meanwhile: next tick
        sim_now = (now_s - origin) * scale
        if self._origin_s is None or abs(origin - self._origin_s) > 1e-6:
            # A new stream: the simulated clock resumed elsewhere; publish from now on.
            self._origin_s = origin
            self._cursor_s = sim_now - 2.0 / self.rate_hz
        if self.paused.is_set():
            self._cursor_s = sim_now
            return 0
        stamps, poses = self._samples_between(self._cursor_s, sim_now)
        if stamps.shape[0] == 0:
            return 0
        self._cursor_s = float(stamps[-1])
        epoch_minus_mono_ns = time.time_ns() - time.monotonic_ns()
        offset_ns = epoch_minus_mono_ns + round(self.stamp_offset_s * 1e9)
        stamp_ns = np.round((origin + stamps / scale) * 1e9).astype(np.int64) + offset_ns
        velocity = self._velocities(stamps, poses)
        for i in range(stamps.shape[0]):
            x, y, theta = poses[i].tolist()
            sample = Odometry(
                stamp_ns=int(stamp_ns[i]),
                x=x,
                y=y,
                theta=math.remainder(theta, math.tau),
                vx=float(velocity[i, 0]),
                wz=float(velocity[i, 1]),
            )
            self._put(self._codec.encode(sample))
            self.published += 1
        return int(stamps.shape[0])

    def pose_at(self, sim_s: float) -> Pose2:
        """The odometry pose (base in its odom frame) at simulation time `sim_s` (interpolated)."""
        stamps, poses = self._samples_between(sim_s - 1.0, sim_s + 1.0)
        x = float(np.interp(sim_s, stamps, poses[:, 0]))
        y = float(np.interp(sim_s, stamps, poses[:, 1]))
        th = float(np.interp(sim_s, stamps, poses[:, 2]))
        return Pose2(x, y, math.remainder(th, math.tau))

    # -- generation ---------------------------------------------------------------------------

    def _samples_between(self, after_s: float, until_s: float) -> tuple[FloatArray, FloatArray]:
        """Samples with after_s < stamp ≤ until_s (sim time), generating windows as needed."""
        while not self._windows or self._windows[-1].stamps_s[-1] < until_s:
            self._extend()
        # Forget windows wholly before the cursor (the route may loop for hours).
        while len(self._windows) > 2 and self._windows[1].stamps_s[-1] < after_s:
            self._windows.pop(0)
        stamps = np.concatenate([w.stamps_s for w in self._windows])
        poses = np.concatenate([w.poses for w in self._windows])
        keep = (stamps > after_s) & (stamps <= until_s)
        return stamps[keep], poses[keep]

    def _extend(self) -> None:
        from drivers.sim.odometry import WheelOdometry

        motion = self.fake.simulator.trajectory
        if self._windows:
            last = self._windows[-1]
            start_s = float(last.stamps_s[-1])
            anchor_t, anchor = start_s, last.poses[-1]
        else:
            start_s, anchor_t, anchor = 0.0, None, np.zeros(3)
        wheel = WheelOdometry(
            motion,
            rate_hz=self.rate_hz,
            jitter_s=min(0.001, 0.25 / self.rate_hz),  # under half a period at any rate
            seed=self.seed * 100_003 + self._generated,
            start_s=start_s,
            duration_s=WINDOW_S,
        )
        self._generated += 1
        stamps, local = wheel.samples()
        if anchor_t is not None:
            # The window's odom frame is the robot at its first sample; the step from the
            # previous window's last sample to it (under one period) is taken from the truth.
            a, b = motion.pose_at(anchor_t), motion.pose_at(float(stamps[0]))
            step = a.between(b)
            anchor = _compose(anchor, np.array([[step.x_m, step.y_m, step.theta_rad]]))[0]
        chained = _compose(anchor, np.asarray(local))
        chained[:, 2] = anchor[2] + np.unwrap(np.asarray(local)[:, 2])
        self._windows.append(_Window(np.array(stamps, dtype=np.float64), chained))

    @staticmethod
    def _velocities(stamps: FloatArray, poses: FloatArray) -> FloatArray:
        """(vx, wz) per sample, body frame, by backward differences (0 for the first)."""
        out = np.zeros((stamps.shape[0], 2))
        if stamps.shape[0] < 2:
            return out
        dt = np.diff(stamps)
        d = np.diff(poses, axis=0)
        th = poses[:-1, 2]
        forward = np.cos(th) * d[:, 0] + np.sin(th) * d[:, 1]
        out[1:, 0] = forward / dt
        out[1:, 1] = d[:, 2] / dt
        return out


def _compose(anchor: FloatArray, local: FloatArray) -> FloatArray:
    """anchor ∘ each row of local: (n, 3) poses in anchor's parent frame (θ not wrapped)."""
    c, s = math.cos(float(anchor[2])), math.sin(float(anchor[2]))
    x = anchor[0] + c * local[:, 0] - s * local[:, 1]
    y = anchor[1] + s * local[:, 0] + c * local[:, 1]
    return np.column_stack((x, y, anchor[2] + local[:, 2]))


def start_sim_odometry(
    session: zenoh.Session,
    fake: SimDevice,
    key: str,
    *,
    rate_hz: float = 50.0,
    seed: int = 0,
    codec: Codec | None = None,
) -> Callable[[], None]:
    """Declare a publisher on `key` and publish `fake`'s wheel odometry; returns the stopper."""
    import zenoh

    codec = codec or Codec()
    publisher = session.declare_publisher(
        key,
        encoding=zenoh.Encoding(codec.encoding),
        congestion_control=zenoh.CongestionControl.DROP,
        express=True,
    )
    sim = SimOdometry(fake, publisher.put, rate_hz=rate_hz, seed=seed, codec=codec)
    sim.start()

    def stop() -> None:
        sim.stop()
        publisher.undeclare()  # type: ignore[no-untyped-call]

    return stop


__all__ = ["SimOdometry", "sim_world_and_motion", "start_sim_odometry"]
