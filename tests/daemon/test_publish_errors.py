"""The daemon's `publish_errors` counter, counted from the worker and the main thread at once."""

from __future__ import annotations

import json
import threading
from functools import partial

import zenoh

from daemon.config import Config
from daemon.device import Device
from daemon.service import Daemon
from daemon.zenoh_session import loopback_defaults
from drivers.driver import make_driver
from drivers.errors import DeviceError
from estimator import make_estimator
from protocol import Corners, Pose

ROUNDS = 1000


def test_publish_errors_from_two_threads_are_all_counted() -> None:
    """Publishers that fail every put (real ones, undeclared), driven from two threads as the
    worker (pose and corners) and the main thread (status) drive them: each failure counts
    once, none is lost to a race."""
    session = zenoh.open(zenoh.Config.from_json5(json.dumps(loopback_defaults("peer"))))
    try:
        device = Device(
            partial(make_driver, "rplidar", "/dev/lidarloc-test-absent"),
            "/dev/lidarloc-test-absent",
            "rplidar:/dev/lidarloc-test-absent",
            DeviceError,
        )
        # (The paper estimator: quick to build, and no scan is ever processed here.)
        estimator = make_estimator("paper")
        daemon = Daemon(Config(), device, threading.Event(), "test", estimator=estimator)
        dead = session.declare_publisher("lidarloc-test/publish-errors")
        dead.undeclare()  # every put now raises zenoh.ZError
        daemon._pose_pub = daemon._corners_pub = daemon._status_pub = dead
        pose = Pose(robot="r", seq=0, stamp_ns=1, x=0.0, y=0.0, theta=0.0)
        corners = Corners(robot="r", seq=0, stamp_ns=1)
        start = threading.Barrier(2)

        def as_worker() -> None:
            start.wait()
            for _ in range(ROUNDS):
                daemon._publish_scan(pose, corners)

        def as_main() -> None:
            start.wait()
            for _ in range(ROUNDS):
                daemon._publish_status()

        threads = [threading.Thread(target=as_worker), threading.Thread(target=as_main)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(60.0)
        assert not any(thread.is_alive() for thread in threads)
        # The pose put fails first, so a scan counts once; a status once.
        assert daemon.publish_errors == 2 * ROUNDS
        assert daemon.status().counters.publish_errors == 2 * ROUNDS
    finally:
        session.close()  # type: ignore[no-untyped-call]
