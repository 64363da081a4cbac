"""lidarloc's Zenoh key expressions, built and validated in one place.

A robot id is one key chunk of letters, digits, '-' and '_' (Zenoh itself rejects '/', '*', '$',
'#', '?' and empty chunks at declare time; we refuse them earlier with a clear message).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

PREFIX = "robots"
SERVICE = "lidarloc"
MAX_ROBOT_ID_LEN = 64

_ROBOT_ID = re.compile(r"[A-Za-z0-9_-]+")

# What a fleet monitor subscribes to (one wildcard for every robot).
FLEET_ALL = f"{PREFIX}/*/{SERVICE}/**"
FLEET_POSE = f"{PREFIX}/*/{SERVICE}/pose"
FLEET_ALIVE = f"{PREFIX}/*/{SERVICE}/alive"


class InvalidKeyError(ValueError):
    """A robot id or key that cannot name a lidarloc key."""


def validate_robot_id(robot: str) -> str:
    """Return `robot` unchanged if it is a valid robot id.

    Raises:
        InvalidKeyError: empty, too long, or a character outside [A-Za-z0-9_-].
    """
    if not isinstance(robot, str) or not _ROBOT_ID.fullmatch(robot):
        raise InvalidKeyError(
            f"robot id {robot!r} must be one key chunk of letters, digits, '-' or '_'"
        )
    if len(robot) > MAX_ROBOT_ID_LEN:
        raise InvalidKeyError(f"robot id is {len(robot)} characters; at most {MAX_ROBOT_ID_LEN}")
    return robot


@dataclass(frozen=True, slots=True)
class RobotKeys:
    """Every key of one robot's lidarloc service."""

    robot: str
    pose: str
    corners: str
    status: str
    alive: str
    set_pose: str
    base_odom: str = ""  # input: the base's wheel odometry (not under the lidarloc service)
    odom: str = ""  # with a map: the continuous odometry pose (pose is then in `map`)
    map: str = ""  # with a map: its metadata (queryable; `?image` for the picture)
    scan: str = ""  # with `[daemon] scan_hz`: the laser scans as the sensor gave them

    @property
    def all(self) -> str:
        """A key expression matching every key of this robot's service."""
        return f"{PREFIX}/{self.robot}/{SERVICE}/**"


def robot_keys(robot: str) -> RobotKeys:
    """The keys of robot `robot`.

    Raises:
        InvalidKeyError: `robot` is not a valid robot id.
    """
    base = f"{PREFIX}/{validate_robot_id(robot)}/{SERVICE}"
    return RobotKeys(
        robot=robot,
        pose=f"{base}/pose",
        corners=f"{base}/corners",
        status=f"{base}/status",
        alive=f"{base}/alive",
        set_pose=f"{base}/cmd/set_pose",
        base_odom=base_odom_key(robot),
        odom=f"{base}/odom",
        map=f"{base}/map",
        scan=f"{base}/scan",
    )


def base_odom_key(robot: str) -> str:
    """The key a robot's base publishes its wheel odometry on: robots/{robot}/base/odom.

    Raises:
        InvalidKeyError: `robot` is not a valid robot id.
    """
    return f"{PREFIX}/{validate_robot_id(robot)}/base/odom"


def robot_of(key: str) -> str | None:
    """The robot id in a concrete lidarloc key, or None if `key` is not one."""
    parts = key.split("/")
    if len(parts) >= 4 and parts[0] == PREFIX and parts[2] == SERVICE:
        return parts[1] if _ROBOT_ID.fullmatch(parts[1]) else None
    return None


__all__ = [
    "FLEET_ALIVE",
    "FLEET_ALL",
    "FLEET_POSE",
    "InvalidKeyError",
    "RobotKeys",
    "base_odom_key",
    "robot_keys",
    "robot_of",
    "validate_robot_id",
]
