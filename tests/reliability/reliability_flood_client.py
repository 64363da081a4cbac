"""A hostile Zenoh client, run as its own process by test_reliability_security.py.

    python reliability_flood_client.py ENDPOINT ROBOT N_GETS SECONDS N_HUGE

Sends queries as fast as it can, round-robin over pose, status and cmd/set_pose (the set_pose
ones malformed, so none may change the pose), in bursts of N_GETS sent without waiting for
replies, burst after burst for SECONDS (at least one burst); then N_HUGE queries carrying 1 MB
payloads on the same keys and N_HUGE 1 MB puts on cmd/set_pose. Prints one JSON line: replies
per key (ok / err / missing), the number of queries and the time taken.
"""

from __future__ import annotations

import json
import os
import sys
import time
from typing import Any

import zenoh

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
from daemon.zenoh_session import loopback_defaults

BAD_SET_POSE = [
    b'{"x": NaN, "y": 0, "theta": 0}',
    b'{"x": "1", "y": 0, "theta": 0}',
    b"\xff\xfe\x00garbage",
    b'{"x": 1e300, "y": 0, "theta": 0}',
    b"",
]
MEGABYTE = b"x" * (1 << 20)


def main(argv: list[str]) -> int:
    endpoint, robot, n_gets = argv[0], argv[1], int(argv[2])
    seconds, n_huge = float(argv[3]), int(argv[4])
    base = f"robots/{robot}/lidarloc"
    keys = [f"{base}/pose", f"{base}/status", f"{base}/cmd/set_pose"]
    session = zenoh.open(
        zenoh.Config.from_json5(json.dumps(loopback_defaults("client", connect=[endpoint])))
    )
    results: dict[str, dict[str, int]] = {}
    started = time.monotonic()
    queries = 0
    while queries == 0 or time.monotonic() - started < seconds:
        pending: list[tuple[str, Any]] = []
        for i in range(n_gets):
            key = keys[i % 3]
            bad = BAD_SET_POSE[(i // 3) % len(BAD_SET_POSE)]
            payload = bad if key.endswith("set_pose") else None
            pending.append((key, session.get(key, payload=payload, timeout=20.0)))
        queries += n_gets
        tally_replies(pending, results)
    pending = []
    for i in range(n_huge):
        key = keys[i % 3]
        pending.append((f"{key} (1 MB)", session.get(key, payload=MEGABYTE, timeout=20.0)))
        session.put(f"{base}/cmd/set_pose", MEGABYTE)
    tally_replies(pending, results)
    elapsed_s = time.monotonic() - started
    session.close()  # type: ignore[no-untyped-call]
    print(json.dumps({"results": results, "queries": queries, "elapsed_s": elapsed_s}), flush=True)
    return 0


def tally_replies(pending: list[tuple[str, Any]], results: dict[str, dict[str, int]]) -> None:
    """Wait for every reply of `pending` and count them per key into `results`."""
    for key, replies in pending:
        tally = results.setdefault(key, {"sent": 0, "ok": 0, "err": 0, "missing": 0})
        tally["sent"] += 1
        got = 0
        for reply in replies:
            got += 1
            tally["ok" if reply.ok is not None else "err"] += 1
        if got == 0:
            tally["missing"] += 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
