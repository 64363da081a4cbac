"""Key expressions: built in one place from a validated robot id."""

from __future__ import annotations

import pytest

from protocol import FLEET_POSE, InvalidKeyError, robot_keys, robot_of, validate_robot_id


class TestRobotId:
    @pytest.mark.parametrize("robot", ["z250-01", "r1", "A_b-9", "x" * 64])
    def test_valid_ids_pass(self, robot: str) -> None:
        """Letters, digits, '-' and '_' make a robot id."""
        assert validate_robot_id(robot) == robot

    @pytest.mark.parametrize(
        "robot", ["", "a/b", "*", "**", "r1 ", "r$1", "r#", "r?", "ümlaut", "a.b", "x" * 65]
    )
    def test_invalid_ids_are_refused(self, robot: str) -> None:
        """Anything that is not one safe key chunk (or is too long) is refused with a reason."""
        with pytest.raises(InvalidKeyError, match="robot id"):
            validate_robot_id(robot)


class TestKeys:
    def test_keys_follow_the_design(self) -> None:
        """Every key sits under robots/{robot}/lidarloc as DESIGN.md lists."""
        keys = robot_keys("z250-01")
        assert keys.pose == "robots/z250-01/lidarloc/pose"
        assert keys.corners == "robots/z250-01/lidarloc/corners"
        assert keys.status == "robots/z250-01/lidarloc/status"
        assert keys.alive == "robots/z250-01/lidarloc/alive"
        assert keys.set_pose == "robots/z250-01/lidarloc/cmd/set_pose"
        assert keys.all == "robots/z250-01/lidarloc/**"

    def test_robot_of_reads_the_id_back(self) -> None:
        """The robot id is recovered from any of its keys; foreign keys give None."""
        keys = robot_keys("r2")
        assert {robot_of(k) for k in (keys.pose, keys.set_pose, keys.alive)} == {"r2"}
        assert robot_of("robots/r2/other/pose") is None
        assert robot_of(FLEET_POSE) is None

    def test_bad_id_never_builds_keys(self) -> None:
        """robot_keys refuses a wildcard id, which would otherwise address every robot."""
        with pytest.raises(InvalidKeyError):
            robot_keys("*")
