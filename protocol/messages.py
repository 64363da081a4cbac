"""lidarloc's wire messages: frozen, tagged msgspec Structs on one base.

Every message carries `kind` (the tag) and `schema` (the version of this module's layout).
Evolution rules, so that old and new peers keep talking:
  * new fields go last and always have a default (an old sender's message still decodes);
  * unknown fields are ignored on decode (a new sender's message decodes in an old reader);
  * a field is never renamed, retyped or removed without bumping `SCHEMA_VERSION`.

Units: metres, radians, nanoseconds of the Unix epoch, unless a name says otherwise.
"""

from __future__ import annotations

import functools
import math
import struct
import sys
from array import array
from collections.abc import Iterable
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
OdometryState = Literal["none", "ok", "stale"]
PoseSource = Literal["lidar", "fused", "odometry", "predicted"]

# Bounds for wheel odometry in: a base's integrated pose may wander far (it is never reset) and
# its heading may be unwrapped over many turns, but never this far.
MAX_ODOMETRY_POSITION_M = 1.0e7
MAX_ODOMETRY_THETA_RAD = 1.0e6
MAX_ODOMETRY_SPEED = 100.0  # m/s and rad/s: far beyond any base, well inside float precision
MAX_STAMP_NS = 2**63 - 1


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
        corners_matched: corners associated with the keyframe's (the reference scan).
        residual_m: RMS residual of the estimator's solve, m.
        degenerate: some direction of the motion was unconstrained by the geometry.
        updated: the scan was used; False means the pose is predicted only.
        discontinuity: the first pose after a device gap or a set_pose: do not difference it
            with the previous pose.
        scan_seq: the driver's scan counter (restarts with each device open); a gap between
            consecutive poses' scan_seq means scans were dropped.
        source: what carried this pose: "lidar" (the scan alone), "fused" (the scan and the
            wheel odometry), "odometry" (the wheel odometry: the scan was unusable or disagreed
            with it) or "predicted" (neither: the motion model only).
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
    source: PoseSource = "lidar"
    # With a map ([map] file): "localized", "relocalizing" or "lost" — whether this scan
    # confirmed the pose in `map` (else it is the odometry through the last correction);
    # "" without a map.
    localization: str = ""


class Corner(msgspec.Struct, frozen=True, kw_only=True):
    """One corner in the laser frame: where two neighbouring lines meet.

    Attributes:
        x: m, laser frame.
        y: m, laser frame.
        angle: the angle between the two lines, rad, in (0, π/2].
        matched: associated with a corner of the keyframe (the reference scan).
    """

    x: float
    y: float
    angle: float
    matched: bool = False


class Segment(msgspec.Struct, frozen=True, kw_only=True):
    """A line of a scan, by its end points (m)."""

    x1: float
    y1: float
    x2: float
    y2: float


class Corners(Message, frozen=True, kw_only=True, tag="corners"):
    """What the estimator found in one scan, in the laser frame; `seq` equals the matching
    pose's.

    Attributes:
        corners: the corners (intersections of neighbouring lines), with match flags.
        lines: the lines the scan was grouped into (empty in paper mode).
        points: the scan's points (x, y), thinned to at most 360; only on the messages of at
            most `[daemon] points_hz` scans a second (empty on the others), so that a monitor
            can draw the scan without doubling the traffic.
    """

    robot: str
    seq: int
    stamp_ns: int
    frame: str = "laser"
    corners: list[Corner] = msgspec.field(default_factory=list)
    lines: list[Segment] = msgspec.field(default_factory=list)
    points: list[tuple[float, float]] = msgspec.field(default_factory=list)


# A laser scan's beams on the wire: at most this many (a 2D lidar gives 360 to ~3 200 per
# revolution; 8 192 keeps the largest message, three arrays in base64 JSON, near 130 KiB, well
# inside the codec's payload limit).
MAX_SCAN_BEAMS = 8192
MAX_SCAN_RANGE_M = 1000.0  # no 2D lidar measures a kilometre (estimator.scan says the same)
# Beam angles may be wrapped to (−π, π] or run over [0, 2π): anything within ±4π is accepted.
MAX_BEAM_ANGLE_RAD = 4.0 * math.pi
MAX_INTENSITY = 1.0e9  # whatever unit the sensor uses: only finiteness matters
ScanRange = Annotated[float, msgspec.Meta(ge=0.0, le=MAX_SCAN_RANGE_M)]
SweepSeconds = Annotated[float, msgspec.Meta(ge=0.0, le=10.0)]


def pack_f32(values: Iterable[float]) -> bytes:
    """Numbers as packed float32 little-endian bytes (the layout of a `Scan`'s arrays)."""
    packed = array("f", values)
    if sys.byteorder == "big":
        packed.byteswap()
    return packed.tobytes()


def unpack_f32(data: bytes) -> array[float]:
    """Packed float32 little-endian bytes as an array of numbers.

    Raises:
        ValueError: the length is not a multiple of 4.
    """
    if len(data) % 4:
        raise ValueError(f"{len(data)} bytes is not a whole number of float32")
    values = array("f")
    values.frombytes(data)
    if sys.byteorder == "big":
        values.byteswap()
    return values


def _f32_lanes(n: int, word: int) -> int:
    """`word` repeated in each of n 32-bit lanes of one integer (lane i = float i of a packed
    array read as a little-endian integer)."""
    return int.from_bytes(word.to_bytes(4, "little") * n, "little")


@functools.lru_cache(maxsize=32)
def _f32_masks(n: int, limit: float) -> tuple[int, int, int]:
    (limit_bits,) = struct.unpack("<I", struct.pack("<f", limit))
    return (
        _f32_lanes(n, 0x7FFF_FFFF),  # every bit but the sign
        _f32_lanes(n, 0x7FFF_FFFF - limit_bits),  # carries into the sign bit when above limit
        _f32_lanes(n, 0x8000_0000),  # the sign bits
    )


def _check_f32(name: str, data: bytes, limit: float, *, signed: bool) -> int:
    """The number of float32 in `data`, every one finite with |v| ≤ limit (and v ≥ 0 unless
    `signed`, so −0.0 is refused too); else ValueError.

    The whole array is checked at once as one integer: a finite float32's magnitude bits order
    like its value, and NaN and infinity lie above any finite limit, so |v| > limit exactly when
    adding (0x7FFFFFFF − bits(limit)) to its magnitude bits carries into its lane's sign bit —
    microseconds for a 1 081-beam scan, where a Python loop over the floats takes ~100 µs.
    """
    if len(data) % 4:
        raise ValueError(f"{name}: {len(data)} bytes is not a whole number of float32")
    n = len(data) // 4
    if n == 0:
        return 0
    bits = int.from_bytes(data, "little")
    magnitude, carry, sign = _f32_masks(n, limit)
    if ((bits & magnitude) + carry) & sign or (not signed and bits & sign):
        low = -limit if signed else 0.0
        raise ValueError(f"{name} holds a non-finite number or one outside [{low:g}, {limit:g}]")
    return n


class Scan(Message, frozen=True, kw_only=True, tag="scan"):
    """One laser scan as the sensor gave it, in the laser frame (`[daemon] scan_hz`, opt-in).

    The beams are in acquisition order with their own angles: a spinning lidar (RPLIDAR, LD06)
    reports an angle per beam that is not on a fixed grid, and its beam count varies from one
    revolution to the next, so no (angle_min, angle_increment) pair could say where each beam
    points. The arrays are packed float32 little-endian bytes — a third of the size of JSON
    number lists, and over ten times faster to check and encode (docs/reference.md has the
    figures) — base64 strings on the JSON wire, binary on MessagePack. A third party decodes
    one in Python with `struct.unpack(f"<{len(b) // 4}f", b)` or `numpy.frombuffer(b, "<f4")`.

    No NaN and no infinity: a beam with no usable return (none, too near, beyond the maximum
    range, or refused by the driver) has range 0.0, which no sensor measures. Every number is
    checked when a Scan is built or decoded: one that is not finite, or out of bounds, refuses
    the whole message.

    Attributes:
        robot: the robot id.
        seq: the seq of the pose computed from this scan.
        stamp_ns: sensor time of the scan (its first beam), Unix epoch ns, as the pose's.
        frame: "laser" (x along the sensor's 0° mark, angles counter-clockwise).
        scan_seq: the driver's scan counter, as the pose's `scan_seq`.
        angles_rad: n float32, each beam's angle, rad, laser frame, counter-clockwise.
        ranges_m: n float32, each beam's range, m; 0.0 where there is no usable return.
        intensities: n float32 as the sensor reports them (RPLIDAR quality, LD06 intensity),
            or empty when it reports none.
        range_max_m: the sensor's maximum range, m (0: unknown).
        sweep_s: time from the first beam to the last, s (0: the scan is instantaneous); a
            beam's time is about stamp_ns + its share of the sweep.
    """

    robot: str
    seq: int
    stamp_ns: int
    frame: str = "laser"
    scan_seq: int = 0
    angles_rad: bytes
    ranges_m: bytes
    intensities: bytes = b""
    range_max_m: ScanRange = 0.0
    sweep_s: SweepSeconds = 0.0

    def __post_init__(self) -> None:
        if len(self.angles_rad) > 4 * MAX_SCAN_BEAMS:
            raise ValueError(f"{len(self.angles_rad) // 4} beams; at most {MAX_SCAN_BEAMS}")
        n = _check_f32("angles_rad", self.angles_rad, MAX_BEAM_ANGLE_RAD, signed=True)
        if _check_f32("ranges_m", self.ranges_m, MAX_SCAN_RANGE_M, signed=False) != n:
            raise ValueError("ranges_m and angles_rad hold different numbers of beams")
        if self.intensities and (
            _check_f32("intensities", self.intensities, MAX_INTENSITY, signed=True) != n
        ):
            raise ValueError("intensities and angles_rad hold different numbers of beams")

    @property
    def beams(self) -> int:
        """The number of beams."""
        return len(self.angles_rad) // 4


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


class OdometryStatus(msgspec.Struct, frozen=True, kw_only=True):
    """The wheel odometry input as the daemon sees it (status `odometry`).

    Attributes:
        state: none (no odometry source configured, or nothing received yet), ok (samples
            arrive), stale (no usable sample for `[odometry] stale_s`: the lidar carries on alone).
        key: the key subscribed to, "" when the source is none.
        received: samples received (decoded or not).
        accepted: samples kept for fusion.
        dropped: samples dropped, all reasons together ...
        dropped_by_reason: ... and by reason: malformed (not a valid odometry message),
            non_finite, out_of_order, duplicate, absurd (a jump no robot makes).
        fused: scans whose pose the odometry entered.
        lidar_rejected: scans whose lidar solution disagreed with the odometry, which then
            carried the pose.
        age_s: seconds since the newest accepted sample arrived; −1 when none ever did.
        latency_s: arrival time minus stamp of the newest accepted sample (transport delay plus
            the base's clock offset: a large value means the clocks disagree and the samples
            cannot be aligned with the scans).
        restarts: the base's clock jumped back (the track was restarted).
    """

    state: OdometryState = "none"
    key: str = ""
    received: int = 0
    accepted: int = 0
    dropped: int = 0
    dropped_by_reason: dict[str, int] = msgspec.field(default_factory=dict)
    fused: int = 0
    lidar_rejected: int = 0
    age_s: float = -1.0
    latency_s: float = 0.0
    restarts: int = 0


class ZenohStatus(msgspec.Struct, frozen=True, kw_only=True):
    """The daemon's Zenoh session as it sees it (status `zenoh`).

    Attributes:
        connect: the endpoints the session is configured to connect to (a router, another peer);
            [] for a daemon that only listens (the loopback default).
        connected: the session holds a link it opened to one of `connect` (remotes connecting
            in do not count); always False when `connect` is empty. False with `connect` set
            means they cannot be reached (wrong address, router down, TLS refused): the daemon
            keeps retrying in the background and logs `zenoh_unreachable`.
        routers: routers linked.
        peers: peers linked, either way (clients, such as `lidarloc echo`, are not counted).
    """

    connect: list[str] = msgspec.field(default_factory=list)
    connected: bool = False
    routers: int = 0
    peers: int = 0


class LocalizationStatus(msgspec.Struct, frozen=True, kw_only=True):
    """Localisation in a map (`[map] file`); all defaults without a map.

    Attributes:
        map: the map file, "" for none.
        state: "localized", "relocalizing", "lost", or "" without a map.
        confidence: in [0, 1]: localized, the recent share of the scans' points on the map;
            otherwise how far the best hypothesis leads the next.
        inlier_share: the last scan's share of points on the map.
        hypotheses: poses being verified.
        relocalizations: times the tracked pose was lost since start.
        localizer_ms_median: the localiser's median time per scan (recent window).
    """

    map: str = ""
    state: str = ""
    confidence: float = 0.0
    inlier_share: float = 0.0
    hypotheses: int = 0
    relocalizations: int = 0
    localizer_ms_median: float = 0.0


class MapInfo(Message, frozen=True, kw_only=True, tag="map_info"):
    """The daemon's map, as `robots/{robot}/lidarloc/map` answers (the image itself on
    request: `?image` replies with the map_server PGM bytes).

    Attributes:
        robot: the robot id.
        file: the map file the daemon loaded.
        frame: the frame of the map ("map").
        resolution: m per cell.
        width, height: cells.
        origin: x, y (m), yaw (rad) of the lower-left cell's corner in the map frame.
        lines, corners, keyframes: sizes of the vector layer (0 for a grid-only map).
    """

    robot: str
    file: str
    frame: str = "map"
    resolution: float
    width: int
    height: int
    origin: list[float]
    lines: int = 0
    corners: int = 0
    keyframes: int = 0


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
        odometry: the wheel odometry input.
        zenoh: the Zenoh session's links (is the router reachable?).
        clock_steps: steps of the host's wall clock seen since start (NTP correcting a wrong
            RTC, a date set by hand). Each moved the published stamps once; no pose moved.
        clock_step_s: the size of the last one, s (negative: back), 0.0 if none.
        localization: localisation in a map (`[map] file`).
        laser_mount: the laser's pose on the robot (x m, y m, yaw rad; `[lidar.mount]`): what
            takes the `corners` message's laser frame to the robot frame of `pose`.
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
    odometry: OdometryStatus = msgspec.field(default_factory=OdometryStatus)
    zenoh: ZenohStatus = msgspec.field(default_factory=ZenohStatus)
    clock_steps: int = 0
    clock_step_s: float = 0.0
    localization: LocalizationStatus = msgspec.field(default_factory=LocalizationStatus)
    laser_mount: tuple[float, float, float] = (0.0, 0.0, 0.0)


class SetPoseRequest(Message, frozen=True, kw_only=True, tag="set_pose"):
    """Put the robot at (x, y, theta) in odom; the next pose continues from there.

    The `kind` and `schema` fields may be omitted: `{"x": 1, "y": 2, "theta": 0}` is a request.
    Every number must be finite and within bounds (a bound also rejects NaN and infinity).
    """

    x: Position
    y: Position
    theta: Angle


class SetPoseReply(Message, frozen=True, kw_only=True, tag="set_pose_reply"):
    """The accepted pose (theta wrapped to (−π, π]).

    `applied`: the first pose from it, number `seq`, is already published, so a pose query sent
    after this reply returns that pose or a later one. Not applied (no scan came within the
    daemon's bound, e.g. no device): it stays queued and applies at the next scan, whose pose is
    flagged `discontinuity`; `seq` is then -1.
    """

    robot: str
    x: float
    y: float
    theta: float
    ok: bool = True
    applied: bool = False
    seq: int = -1


class ErrorReply(Message, frozen=True, kw_only=True, tag="error"):
    """A query was refused; nothing changed."""

    error: str
    robot: str = ""


class Odometry(msgspec.Struct, frozen=True, kw_only=True, omit_defaults=True):
    """Wheel odometry **in** (`robots/{robot}/base/odom`): the base's own integrated pose.

    Written by the base controller, not by lidarloc, so it is a plain object with no `kind` tag:
    `{"stamp_ns": 1700000000000000000, "x": 1.0, "y": 2.0, "theta": 0.5}` is a sample. Unknown
    fields (`kind`, `schema`, `frame`, ...) are ignored. Every number must be finite and within
    bounds; a wrong type, a missing field or a bad number refuses the whole sample.

    Attributes:
        stamp_ns: when the base measured this pose, Unix epoch ns (the clock the scans use).
        x: base x in the base's own odom frame, m.
        y: base y, m.
        theta: base heading, rad (wrapped or not: only increments between samples are used).
        vx: forward velocity, m/s (optional, informative).
        wz: yaw rate, rad/s (optional, informative).
        covariance: optional 3×3 (x, y, θ) or 6×6 (x, y, z, roll, pitch, yaw, as ROS) row-major.
    """

    stamp_ns: Annotated[int, msgspec.Meta(ge=0, le=MAX_STAMP_NS)]
    x: float
    y: float
    theta: float
    vx: float | None = None
    wz: float | None = None
    covariance: list[float] | None = None

    def __post_init__(self) -> None:
        for name, value, bound in (
            ("x", self.x, MAX_ODOMETRY_POSITION_M),
            ("y", self.y, MAX_ODOMETRY_POSITION_M),
            ("theta", self.theta, MAX_ODOMETRY_THETA_RAD),
            ("vx", self.vx, MAX_ODOMETRY_SPEED),
            ("wz", self.wz, MAX_ODOMETRY_SPEED),
        ):
            if value is None:
                continue
            if not math.isfinite(value):
                raise ValueError(f"{name} is not a finite number")
            if abs(value) > bound:
                raise ValueError(f"{name} = {value:g} is beyond ±{bound:g}")
        cov = self.covariance
        if cov is not None:
            if len(cov) not in (9, 36):
                raise ValueError(f"covariance has {len(cov)} numbers; expected 9 or 36")
            if not all(math.isfinite(v) for v in cov):
                raise ValueError("covariance holds a non-finite number")


AnyMessage = Pose | Corners | Status | SetPoseRequest | SetPoseReply | ErrorReply | MapInfo | Scan
MESSAGE_TYPES: tuple[type[Message], ...] = (
    Pose,
    Corners,
    Status,
    SetPoseRequest,
    SetPoseReply,
    ErrorReply,
    Scan,
)

__all__ = [
    "MAX_ODOMETRY_POSITION_M",
    "MAX_ODOMETRY_THETA_RAD",
    "MAX_POSITION_M",
    "MAX_SCAN_BEAMS",
    "MAX_THETA_RAD",
    "MESSAGE_TYPES",
    "SCHEMA_VERSION",
    "AnyMessage",
    "Corner",
    "Corners",
    "Counters",
    "ErrorReply",
    "LocalizationStatus",
    "MapInfo",
    "Message",
    "Odometry",
    "OdometryState",
    "OdometryStatus",
    "Pose",
    "PoseSource",
    "Scan",
    "Segment",
    "SetPoseReply",
    "SetPoseRequest",
    "State",
    "Status",
    "ZenohStatus",
    "pack_f32",
    "unpack_f32",
]
