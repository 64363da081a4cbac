"""Localisation in a map inside the daemon (`[map] file`): frames, status and the map on Zenoh.

With a map the worker hands every scan and the odometry's estimate to `MapLocalisation.process`
(the worker's thread, after the estimator): the published `pose` is then the laser's pose in
the `map` frame (ROS REP 105: it may jump when a relocalisation corrects it) and
`robots/{robot}/lidarloc/odom` carries the odometry's own, continuous pose in `odom`. A
`set_pose` becomes a hint in the map, checked against the scans (`Localiser.set_pose`), and no
longer resets the odometry. The map's metadata is a queryable on `robots/{robot}/lidarloc/map`;
`?image` answers the map_server PGM itself.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from daemon.config import Config, ConfigError
from daemon.logging import get_logger
from daemon.zenoh_session import error_text
from estimator.mapping.localiser import LOCALIZED, Localisation, Localiser, MapReference
from estimator.mapping.model import FREE, OCCUPIED, Map
from estimator.scan import Scan
from estimator.types import Pose2, PoseEstimate
from protocol.codec import Codec, CodecError
from protocol.keys import RobotKeys
from protocol.messages import ErrorReply, LocalizationStatus, MapInfo, Pose

log = get_logger(__name__)

PGM_ENCODING = "image/x-portable-graymap"
# A pose not confirmed by the map: its covariance says it is not known to better than this.
UNCONFIRMED_SIGMA_M = 10.0
UNCONFIRMED_SIGMA_RAD = math.pi


def load_daemon_map(config: Config) -> Map:
    """The map of `[map] file`.

    Raises:
        ConfigError: a missing or malformed map (one line naming it).
    """
    from maps import MapError, load_map

    try:
        the_map = load_map(config.map.file)
    except MapError as exc:
        raise ConfigError(f"map.file: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"map.file {config.map.file}: {exc.strerror or exc}") from None
    if not (the_map.grid.cells == OCCUPIED).any() and not the_map.has_vectors:
        raise ConfigError(f"map.file {config.map.file}: no occupied cell to localise against")
    yaw_rad = float(the_map.grid.origin[2])
    if yaw_rad != 0.0:
        # map_server's origin yaw would turn the image about its lower-left pixel; like much of
        # ROS (map_server's own docs: "many parts of the system currently ignore yaw"), the map
        # frame here is the image's own axes, so that poses and the picture agree.
        log.warning("map_origin_yaw_ignored", yaw_rad=yaw_rad, file=config.map.file)
    return the_map


class MapLocalisation:
    """The daemon's localiser in its map (see the module doc).

    Args:
        config: the effective configuration (`[map] file` set).
        keys: the robot's keys.
        codec: the wire codec.
        the_map: the map, loaded (`load_daemon_map`) by default.
    """

    def __init__(
        self, config: Config, keys: RobotKeys, codec: Codec, the_map: Map | None = None
    ) -> None:
        self._robot = config.robot.id
        self._file = config.map.file
        self._keys = keys
        self._codec = codec
        self.map = the_map if the_map is not None else load_daemon_map(config)
        self.reference = MapReference(self.map)
        self.localiser = Localiser(self.reference)
        log.info(
            "map_loaded",
            file=self._file,
            lines=len(self.map.lines),
            cells=list(self.map.grid.cells.shape),
            index_s=round(self.reference.build_s, 3),
        )
        self._lock = threading.Lock()  # the worker writes, the main and Zenoh threads read
        self._latest: Localisation | None = None
        self._relocalizations = 0
        self._times_s: deque[float] = deque(maxlen=256)
        self._odom_pub: Any = None
        self._to_wall: Callable[[Pose], Pose] = lambda p: p
        self._pgm: bytes | None = None

    # -- the worker's thread -------------------------------------------------------------------

    def hint(self, laser_pose: Pose2) -> None:
        """A set_pose: the laser's pose in the map, to be checked."""
        self.localiser.set_pose(laser_pose)

    def process(self, scan: Scan, est: PoseEstimate) -> PoseEstimate:
        """Localise `scan`: the estimate with its pose in the map (a covariance that says so
        when the map did not confirm it)."""
        out = self.localiser.update(scan, est)
        with self._lock:
            previous = self._latest
            self._latest = out
            self._times_s.append(out.compute_s)
            if previous is not None and previous.state == LOCALIZED and out.state != LOCALIZED:
                self._relocalizations += 1
        if previous is None or previous.state != out.state:
            log.info("localization", state=out.state, confidence=round(out.confidence, 3))
        if out.hint:
            log.info("set_pose_hint", verdict=out.hint)
        cov = np.asarray(est.covariance, dtype=np.float64)
        if out.state != LOCALIZED:
            cov = np.diag(
                [UNCONFIRMED_SIGMA_M**2, UNCONFIRMED_SIGMA_M**2, UNCONFIRMED_SIGMA_RAD**2]
            )
        return dataclasses.replace(est, pose=out.pose, covariance=cov)

    def map_pose(self, pose: Pose) -> Pose:
        """The pose message of `process`'s estimate: frame `map`, and the state."""
        import msgspec

        latest = self._latest
        return msgspec.structs.replace(
            pose, frame="map", localization=latest.state if latest is not None else ""
        )

    def publish_odom(self, pose: Pose) -> None:
        """Publish the odometry's pose (frame `odom`) on the odom key."""
        publisher = self._odom_pub
        if publisher is None:
            return
        try:
            publisher.put(self._codec.encode(self._to_wall(pose)))
        except (CodecError, zenoh.ZError) as exc:
            log.warning("odom_publish_failed", error=error_text(exc), seq=pose.seq)

    # -- the session ---------------------------------------------------------------------------

    def declare(
        self, session: zenoh.Session, to_wall: Callable[[Pose], Pose]
    ) -> Callable[[], None]:
        """Declare the odom publisher and the map queryable; return what undeclares them."""
        self._to_wall = to_wall
        self._odom_pub = session.declare_publisher(
            self._keys.odom,
            encoding=zenoh.Encoding(self._codec.encoding),
            congestion_control=zenoh.CongestionControl.DROP,
            express=True,
        )
        queryable = session.declare_queryable(self._keys.map, self._on_map_query, complete=True)

        def undeclare() -> None:
            queryable.undeclare()  # type: ignore[no-untyped-call]
            publisher, self._odom_pub = self._odom_pub, None
            publisher.undeclare()

        return undeclare

    def status(self) -> LocalizationStatus:
        with self._lock:
            latest, times = self._latest, sorted(self._times_s)
            relocalizations = self._relocalizations
        median_ms = round(1e3 * times[len(times) // 2], 4) if times else 0.0
        if latest is None:
            return LocalizationStatus(map=self._file, state=self.localiser.state)
        return LocalizationStatus(
            map=self._file,
            state=latest.state,
            confidence=round(_finite(latest.confidence), 4),
            inlier_share=round(_finite(latest.inlier_share), 4),
            hypotheses=latest.hypotheses,
            relocalizations=relocalizations,
            localizer_ms_median=median_ms,
        )

    def info(self) -> MapInfo:
        grid = self.map.grid
        rows, cols = grid.cells.shape
        return MapInfo(
            robot=self._robot,
            file=self._file,
            resolution=float(grid.resolution_m),
            width=int(cols),
            height=int(rows),
            origin=[float(v) for v in grid.origin],
            lines=len(self.map.lines),
            corners=len(self.map.corners),
            keyframes=len(self.map.keyframes),
        )

    def pgm(self) -> bytes:
        """The grid as a binary map_server PGM (first row the top; 0 occupied, 254 free,
        205 unknown), made once."""
        if self._pgm is None:
            cells = self.map.grid.cells
            image = np.full(cells.shape, 205, np.uint8)
            image[cells == OCCUPIED] = 0
            image[cells == FREE] = 254
            rows, cols = cells.shape
            self._pgm = f"P5\n{cols} {rows}\n255\n".encode() + image[::-1].tobytes()
        return self._pgm

    def _on_map_query(self, query: zenoh.Query) -> None:
        with query:
            try:
                if "image" in str(query.parameters):
                    query.reply(self._keys.map, self.pgm(), encoding=zenoh.Encoding(PGM_ENCODING))
                else:
                    query.reply(
                        self._keys.map,
                        self._codec.encode(self.info()),
                        encoding=zenoh.Encoding(self._codec.encoding),
                    )
            except (CodecError, zenoh.ZError) as exc:
                log.debug("map_reply_failed", error=error_text(exc))
                with contextlib.suppress(CodecError, zenoh.ZError):
                    query.reply_err(
                        self._codec.encode(ErrorReply(error=str(exc), robot=self._robot)),
                        encoding=zenoh.Encoding(self._codec.encoding),
                    )


def _finite(value: float) -> float:
    return value if math.isfinite(value) else 0.0


__all__ = ["MapLocalisation", "load_daemon_map"]
