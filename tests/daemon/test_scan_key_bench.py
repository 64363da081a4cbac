"""`lidarloc bench scan-message` runs and backs what docs/reference.md says of the layout: the
packed message is the smallest on both wires (sizes are exact; times are only printed)."""

from __future__ import annotations

import json

import pytest

from daemon.benchmarks.scan_message_bench import main


def test_the_packed_layout_is_the_smallest(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--number", "2", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert {(r["case"], r["wire"]) for r in rows} == {
        (case, wire) for case in ("rplidar-360", "hokuyo-1081") for wire in ("json", "msgpack")
    }
    for case in ("rplidar-360", "hokuyo-1081"):
        for wire in ("json", "msgpack"):
            sizes = {
                r["layout"]: r["bytes"] for r in rows if (r["case"], r["wire"]) == (case, wire)
            }
            assert sizes["packed f32"] < min(sizes["list f64"], sizes["list rounded"])
    hokuyo = {
        r["layout"]: r["bytes"] for r in rows if r["case"] == "hokuyo-1081" and r["wire"] == "json"
    }
    assert hokuyo["packed f32"] * 3 < hokuyo["list f64"]  # "a third of the size"
