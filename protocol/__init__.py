"""lidarloc's wire protocol: messages, key expressions and their encoding.

This package imports nothing else of lidarloc (only msgspec), so any service that talks to a
lidarloc daemon can depend on it alone:

    from protocol import Codec, robot_keys, Pose
    codec = Codec()                       # one per process
    keys = robot_keys("z250-01")          # keys.pose == "robots/z250-01/lidarloc/pose"
    message = codec.decode(sample.payload.to_bytes(), str(sample.encoding))
"""

from protocol.codec import JSON, MSGPACK, Codec, CodecError, NonFiniteError, to_builtins
from protocol.keys import (
    FLEET_ALIVE,
    FLEET_ALL,
    FLEET_POSE,
    InvalidKeyError,
    RobotKeys,
    base_odom_key,
    robot_keys,
    robot_of,
    validate_robot_id,
)
from protocol.messages import (
    SCHEMA_VERSION,
    AnyMessage,
    Corner,
    Corners,
    Counters,
    ErrorReply,
    Message,
    Odometry,
    OdometryStatus,
    Pose,
    SetPoseReply,
    SetPoseRequest,
    Status,
    ZenohStatus,
)

__all__ = [
    "FLEET_ALIVE",
    "FLEET_ALL",
    "FLEET_POSE",
    "JSON",
    "MSGPACK",
    "SCHEMA_VERSION",
    "AnyMessage",
    "Codec",
    "CodecError",
    "Corner",
    "Corners",
    "Counters",
    "ErrorReply",
    "InvalidKeyError",
    "Message",
    "NonFiniteError",
    "Odometry",
    "OdometryStatus",
    "Pose",
    "RobotKeys",
    "SetPoseReply",
    "SetPoseRequest",
    "Status",
    "ZenohStatus",
    "base_odom_key",
    "robot_keys",
    "robot_of",
    "to_builtins",
    "validate_robot_id",
]
