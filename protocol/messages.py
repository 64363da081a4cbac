"""lidarloc's wire messages: frozen, tagged msgspec Structs on one base.

Every message carries `kind` (the tag) and `schema` (the version of this module's layout).
Evolution rules, so that old and new peers keep talking:
  * new fields go last and always have a default (an old sender's message still decodes);
  * unknown fields are ignored on decode (a new sender's message decodes in an old reader);
  * a field is never renamed, retyped or removed without bumping `SCHEMA_VERSION`.

Units: metres, radians, nanoseconds of the Unix epoch, unless a name says otherwise.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

SCHEMA_VERSION = 1

# Bounds for a commanded pose: far beyond any warehouse, well inside float precision.
MAX_POSITION_M = 1.0e5
MAX_THETA_RAD = 1.0e3

Position = Annotated[float, msgspec.Meta(ge=-MAX_POSITION_M, le=MAX_POSITION_M)]
Angle = Annotated[float, msgspec.Meta(ge=-MAX_THETA_RAD, le=MAX_THETA_RAD)]
Covariance = Annotated[list[float], msgspec.Meta(min_length=9, max_length=9)]
State = Literal["starting", "ok", "degraded", "no_device", "stopping"]


def _zero_covariance() -> list[float]:
    return [0.0] * 9


class Message(msgspec.Struct, frozen=True, kw_only=True, tag_field="kind"):
    """Base of every wire message: the `kind` tag and the `schema` version."""

    schema: int = SCHEMA_VERSION


class Pose(Message, frozen=True, kw_only=True, tag="pose"):
    """The robot's pose in the odom frame after one scan.

    Attributes:
        robot: the robot id.
        seq: counts published poses from 0 at daemon start.
        stamp_ns: sensor time of the scan (its first beam), Unix epoch ns.
        frame: the frame the pose is expressed in ("odom": the first pose, or the last set_pose).
        x: robot x in odom, m.
        y: robot y in odom, m.
        theta: robot heading in odom, rad, wrapped to (−π, π].
        vx: forward velocity in the robot frame, m/s.
        vy: lateral velocity in the robot frame, m/s.
        omega: yaw rate, rad/s.
        covariance: 3×3 covariance of (x, y, theta), row-major, odom axes.
        corners_seen: corners found in the scan.
        corners_matched: corners associated with the previous scan.
        residual_m: RMS residual of the estimator's solve, m.
        degenerate: some direction of the motion was unconstrained by the geometry.
        updated: the scan was used; False means the pose is predicted only.
        discontinuity: the first pose after a device gap or a set_pose: do not difference it
            with the previous pose.
        scan_seq: the driver's scan counter (restarts with each device open); a gap between
            consecutive poses' scan_seq means scans were dropped.
    """

    robot: str
    seq: int
    stamp_ns: int
    frame: str = "odom"
    x: float
    y: float
    theta: float
    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0
    covariance: Covariance = msgspec.field(default_factory=_zero_covariance)
    corners_seen: int = 0
    corners_matched: int = 0
    residual_m: float = 0.0
    degenerate: bool = False
    updated: bool = True
    discontinuity: bool = False
    scan_seq: int = 0


class Corner(msgspec.Struct, frozen=True, kw_only=True):
    """One corner in the laser frame: where two neighbouring lines meet.

    Attributes:
        x: m, laser frame.
        y: m, laser frame.
        angle: the angle between the two lines, rad, in (0, π/2].
        matched: associated with a corner of the previous scan.
    """

    x: float
    y: float
    angle: float
    matched: bool = False


class Corners(Message, frozen=True, kw_only=True, tag="corners"):
    """The corners found in one scan, in the laser frame; `seq` equals the matching pose's."""

    robot: str
    seq: int
    stamp_ns: int
    frame: str = "laser"
    corners: list[Corner] = msgspec.field(default_factory=list)


class Counters(msgspec.Struct, frozen=True, kw_only=True):
    """Monotonic counters since the daemon started (they survive device reconnects).

    Attributes:
        frames_good: device frames decoded with a good checksum.
        bad_checksum: frames rejected by their checksum or CRC.
        resyncs: times the decoder lost and found the frame boundary again.
        bytes_skipped: bytes discarded while resynchronising.
        scans: scans assembled by the driver.
        dropped: scans replaced in the latest-only slot before the worker took them.
        poses: poses published.
        not_updated: poses predicted only (the scan was not usable).
        device_opens: successful device opens (1 + reconnects).
        device_errors: device failures (open failed, unplugged, I/O error).
        publish_errors: messages that could not be encoded or sent.
    """

    frames_good: int = 0
    bad_checksum: int = 0
    resyncs: int = 0
    bytes_skipped: int = 0
    scans: int = 0
    dropped: int = 0
    poses: int = 0
    not_updated: int = 0
    device_opens: int = 0
    device_errors: int = 0
    publish_errors: int = 0


class Status(Message, frozen=True, kw_only=True, tag="status"):
    """The daemon's health, published at 1 Hz and answered on query.

    Attributes:
        robot: the robot id.
        stamp_ns: when this status was made, Unix epoch ns.
        state: starting, ok, degraded (scans arrive but are not usable, or arrive late),
            no_device (the lidar is missing; the daemon retries), stopping.
        device: the lidar model and port, e.g. "rplidar:/dev/lidar".
        scan_rate_hz: scans per second over the last seconds.
        estimator_ms_median: the estimator's median time per scan over the recent window.
        estimator_ms_p99: its 99th percentile over the same window.
        uptime_s: seconds since the daemon started.
        version: the lidarloc version.
        last_error: the most recent device or estimator error, "" if none.
        counters: the monotonic counters.
        device_info: what the device told about itself (model, firmware, serial...).
        pipeline_ms_median: the daemon's own latency per scan, from the driver handing the
            scan over to its pose being sent (median over the recent window).
        pipeline_ms_p99: its 99th percentile.
    """

    robot: str
    stamp_ns: int
    state: State
    device: str = ""
    scan_rate_hz: float = 0.0
    estimator_ms_median: float = 0.0
    estimator_ms_p99: float = 0.0
    uptime_s: float = 0.0
    version: str = ""
    last_error: str = ""
    counters: Counters = msgspec.field(default_factory=Counters)
    device_info: dict[str, str] = msgspec.field(default_factory=dict)
    pipeline_ms_median: float = 0.0
    pipeline_ms_p99: float = 0.0


class SetPoseRequest(Message, frozen=True, kw_only=True, tag="set_pose"):
    """Put the robot at (x, y, theta) in odom; the next pose continues from there.

    The `kind` and `schema` fields may be omitted: `{"x": 1, "y": 2, "theta": 0}` is a request.
    Every number must be finite and within bounds (a bound also rejects NaN and infinity).
    """

    x: Position
    y: Position
    theta: Angle


class SetPoseReply(Message, frozen=True, kw_only=True, tag="set_pose_reply"):
    """The accepted pose (theta wrapped to (−π, π]); it applies from the next scan."""

    robot: str
    x: float
    y: float
    theta: float
    ok: bool = True


class ErrorReply(Message, frozen=True, kw_only=True, tag="error"):
    """A query was refused; nothing changed."""

    error: str
    robot: str = ""


AnyMessage = Pose | Corners | Status | SetPoseRequest | SetPoseReply | ErrorReply
MESSAGE_TYPES: tuple[type[Message], ...] = (
    Pose,
    Corners,
    Status,
    SetPoseRequest,
    SetPoseReply,
    ErrorReply,
)

__all__ = [
    "MAX_POSITION_M",
    "MAX_THETA_RAD",
    "MESSAGE_TYPES",
    "SCHEMA_VERSION",
    "AnyMessage",
    "Corner",
    "Corners",
    "Counters",
    "ErrorReply",
    "Message",
    "Pose",
    "SetPoseReply",
    "SetPoseRequest",
    "State",
    "Status",
]
