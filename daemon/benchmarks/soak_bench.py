"""`lidarloc bench soak [--scans N]`: push N scans as fast as possible through the whole daemon.

What runs: the daemon as a subprocess (`python -m daemon run`), reading a fake RPLIDAR on a pty
through the production serial driver and decoder (standard scan mode), its estimator, and its
Zenoh publishers; a Zenoh subscriber in this process receives and decodes every pose. The fake is
unthrottled: it answers the driver's start-up dialogue like the drivers' FakeRplidar (it is one),
then writes revolutions back to back without losing a byte (it waits for room in the pty rather
than dropping), so the daemon's reader sets the pace. The revolutions are K distinct simulated
ones rendered once by the production encoder, played forwards then backwards (0..K-1, K-2..1, …)
so that the motion reverses instead of teleporting.

Odometry flows as on a robot (`--odometry-hz`, 50 by default; 0 turns it off): a publisher in
this process plays the base, sending `Odometry` samples stamped with this host's clock on the
daemon's `[odometry] key` (`source = "zenoh"`), so the odometry input, its track and the fusion
run for the whole soak. The base drives a slow circle, which the replayed scans do not follow:
the estimator fuses it or rejects it scan by scan, as it would a slipping wheel, and both counts
are printed.

Printed figures:
  * throughput: scans assembled by the daemon per second, poses published and received per second;
  * drops: scans superseded in the latest-only slot (by policy), and drops beyond the policy:
    revolutions written but never assembled, assembled scans neither superseded nor turned into a
    pose (e.g. an estimator exception), poses published but not received (counted by `seq` from
    the first pose received: those published before the subscription reached the daemon were
    sent to nobody);
  * resident memory (VmRSS) of the daemon over time, and its growth after warm-up (the first
    `--warmup` fraction of the scans), against the 5 MB aim;
  * open file descriptors and threads of the daemon over time (aim: flat);
  * odometry samples sent, and what the daemon's odometry input received, accepted, dropped and
    fused.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from daemon.benchmarks.process import (
    DAEMON_UP_S,
    dies_with_us,
    free_port,
    memory_mb,
    stop,
    warm_kernels,
)
from daemon.progress import progress

GROWTH_AIM_MB = 5.0
_T = TypeVar("_T")


def open_fds(pid: int) -> int:
    """Open file descriptors of the process now."""
    return len(os.listdir(f"/proc/{pid}/fd"))


def thread_count(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/task"))


class BasePublisher(threading.Thread):
    """The robot base: `Odometry` samples at `rate_hz`, stamped with this host's clock, on `key`.

    The pose drives a circle of radius 2 m at 0.2 m/s: well inside the daemon's speed limits, so
    every sample is kept by the odometry input (none is "absurd").
    """

    def __init__(self, session: Any, key: str, rate_hz: float) -> None:
        super().__init__(name="soak-base", daemon=True)
        from protocol import Codec

        self._publisher = session.declare_publisher(key)
        self._codec = Codec()
        self._period_s = 1.0 / rate_hz
        self.sent = 0
        self.stop_event = threading.Event()

    def run(self) -> None:
        from protocol.messages import Odometry

        start_s = time.monotonic()
        next_s = start_s
        while not self.stop_event.is_set():
            t_s = time.monotonic() - start_s
            angle_rad = 0.1 * t_s  # 0.2 m/s on a 2 m radius
            sample = Odometry(
                stamp_ns=time.time_ns(),
                x=2.0 * math.sin(angle_rad),
                y=2.0 * (1.0 - math.cos(angle_rad)),
                theta=angle_rad,
                vx=0.2,
                wz=0.1,
            )
            self._publisher.put(self._codec.encode(sample), encoding="application/json")
            self.sent += 1
            next_s += self._period_s
            # Behind (a busy machine): skip ahead rather than burst, as a base's timer would.
            next_s = max(next_s, time.monotonic())
            self.stop_event.wait(max(0.0, next_s - time.monotonic()))

    def close(self) -> None:
        """Stop publishing (idempotent: called when the scans are through and on the way out)."""
        if self.stop_event.is_set():
            return
        self.stop_event.set()
        self.join(5.0)
        self._publisher.undeclare()


@dataclass
class SoakResult:
    """What one soak run measured; `as_dict` gives the printed figures."""

    scans_sent: int
    elapsed_s: float
    scans_assembled: int
    superseded: int
    poses_published: int
    poses_received: int
    not_updated: int
    bad_payloads: int
    frames_bad: int
    device_opens: int
    rss_samples: list[tuple[float, int, float]] = field(default_factory=list)  # (s, scans, MB)
    warmup_scans: int = 0
    before_subscribed: int = 0  # poses published before our subscription reached the daemon
    estimator_ms_median: float = math.nan  # the daemon's own figure at the end of the run
    # (s, scans, open descriptors, threads), sampled with the RSS
    fd_samples: list[tuple[float, int, int, int]] = field(default_factory=list)
    odometry_sent: int = 0
    odometry: dict[str, Any] = field(default_factory=dict)  # the daemon's status.odometry
    daemon_warnings: list[str] = field(default_factory=list)  # its log (level warning)

    @property
    def fds_warm(self) -> int:
        warm = [fds for _, scans, fds, _ in self.fd_samples if scans >= self.warmup_scans]
        return warm[0] if warm else -1

    @property
    def fds_final(self) -> int:
        return self.fd_samples[-1][2] if self.fd_samples else -1

    @property
    def fds_max(self) -> int:
        return max((fds for _, _, fds, _ in self.fd_samples), default=-1)

    @property
    def threads_range(self) -> tuple[int, int]:
        threads = [n for _, _, _, n in self.fd_samples]
        return (min(threads), max(threads)) if threads else (-1, -1)

    @property
    def lost_before_assembly(self) -> int:
        return max(0, self.scans_sent - self.scans_assembled)

    @property
    def lost_in_daemon(self) -> int:
        # a scan still in the slot when the run ended is neither lost nor posed: allow one
        return max(0, self.scans_assembled - self.superseded - self.poses_published - 1)

    @property
    def lost_in_transport(self) -> int:
        # Poses carry their publication number (seq): count from the first one received, as
        # those published before our subscription reached the daemon were sent to nobody.
        return max(0, self.poses_published - self.before_subscribed - self.poses_received)

    @property
    def unexplained_drops(self) -> int:
        return self.lost_before_assembly + self.lost_in_daemon + self.lost_in_transport

    @property
    def rss_warm_mb(self) -> float:
        warm = [mb for _, scans, mb in self.rss_samples if scans >= self.warmup_scans]
        return warm[0] if warm else math.nan

    @property
    def rss_final_mb(self) -> float:
        return self.rss_samples[-1][2] if self.rss_samples else math.nan

    @property
    def rss_max_mb(self) -> float:
        return max((mb for _, _, mb in self.rss_samples), default=math.nan)

    @property
    def growth_mb(self) -> float:
        """RSS at the end minus RSS at the end of warm-up."""
        return self.rss_final_mb - self.rss_warm_mb

    def as_dict(self) -> dict[str, Any]:
        elapsed = max(self.elapsed_s, 1e-9)
        return {
            "scans_sent": self.scans_sent,
            "elapsed_s": round(self.elapsed_s, 2),
            "throughput": {
                "scans_assembled_per_s": round(self.scans_assembled / elapsed, 1),
                "poses_published_per_s": round(self.poses_published / elapsed, 1),
                "poses_received_per_s": round(self.poses_received / elapsed, 1),
                "estimator_ms_median": self.estimator_ms_median,
            },
            "counts": {
                "scans_assembled": self.scans_assembled,
                "superseded_latest_only": self.superseded,
                "poses_published": self.poses_published,
                "poses_received": self.poses_received,
                "poses_before_subscribed": self.before_subscribed,
                "poses_not_updated": self.not_updated,
                "bad_frames": self.frames_bad,
                "device_opens": self.device_opens,
                "bad_payloads": self.bad_payloads,
            },
            "drops_beyond_policy": {
                "total": self.unexplained_drops,
                "lost_before_assembly": self.lost_before_assembly,
                "lost_in_daemon": self.lost_in_daemon,
                "lost_in_transport": self.lost_in_transport,
            },
            "rss_mb": {
                "after_warmup": round(self.rss_warm_mb, 2),
                "final": round(self.rss_final_mb, 2),
                "max": round(self.rss_max_mb, 2),
                "growth_after_warmup": round(self.growth_mb, 2),
                "aim_growth": GROWTH_AIM_MB,
            },
            "rss_over_time": [
                {"t_s": round(t, 1), "scans": n, "rss_mb": round(mb, 2)}
                for t, n, mb in _thin(self.rss_samples, 12)
            ],
            "descriptors": {
                "after_warmup": self.fds_warm,
                "final": self.fds_final,
                "max": self.fds_max,
                "growth_after_warmup": self.fds_final - self.fds_warm,
                "threads_min_max": list(self.threads_range),
            },
            "descriptors_over_time": [
                {"t_s": round(t, 1), "scans": n, "fds": fds, "threads": threads}
                for t, n, fds, threads in _thin(self.fd_samples, 12)
            ],
            "odometry": {"sent": self.odometry_sent, **self.odometry},
            "daemon_warnings": {
                "lines": len(self.daemon_warnings),
                "first": self.daemon_warnings[:10],
                "last": self.daemon_warnings[-10:] if len(self.daemon_warnings) > 10 else [],
            },
        }


def _thin(samples: list[_T], n: int) -> list[_T]:
    if len(samples) <= n:
        return samples
    step = (len(samples) - 1) / (n - 1)
    return [samples[round(i * step)] for i in range(n)]


def soak_device(n_scans: int, distinct: int) -> Any:
    """A FakeRplidar that, once scanning, writes `n_scans` revolutions back to back, losslessly."""
    from drivers.fake.rplidar import FakeRplidar
    from drivers.fake.stream import default_simulator

    class SoakRplidar(FakeRplidar):
        def __init__(self) -> None:
            super().__init__(default_simulator("rplidar"), history=1)
            # Rendered once by the production encoder (standard mode: the fake's default).
            self.revolutions = [
                b"".join(chunk for _, chunk in self.render(self.simulator.scan(i)))
                for i in range(distinct)
            ]
            self.order = list(range(distinct)) + list(range(distinct - 2, 0, -1))
            self.sent = 0
            self.done = threading.Event()

        def poll(self, now_s: float) -> float | None:
            if not self.streaming or self.done.is_set():
                return None
            for _ in range(16):  # a batch per call keeps the device thread responsive
                if self.sent >= n_scans:
                    # the next revolution's start node closes the last one
                    self.send(self.revolutions[0][:5], lossless=True)
                    self.done.set()
                    return None
                self.send(self.revolutions[self.order[self.sent % len(self.order)]], lossless=True)
                self.sent += 1
            return now_s  # due again at once

    return SoakRplidar()


def run_soak(
    n_scans: int,
    *,
    distinct: int = 200,
    warmup: float = 0.1,
    sample_s: float = 0.5,
    timeout_s: float = 3600.0,
    odometry_hz: float = 0.0,
    show_progress: bool = False,
) -> SoakResult:
    """Run the daemon on the soak device until `n_scans` revolutions are through; measure it.

    With `odometry_hz` > 0 a base publishes wheel odometry at that rate throughout.

    Raises:
        RuntimeError: the daemon did not start or died, or the run exceeded `timeout_s`.
    """
    import zenoh

    from daemon.zenoh_session import loopback_defaults
    from protocol import Codec, Pose, Status, robot_keys

    keys = robot_keys("soak")
    codec = Codec()
    device = soak_device(n_scans, distinct)
    device.start()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    lock = threading.Lock()
    received = {"poses": 0, "bad": 0, "first_seq": -1}
    statuses: list[Status] = []

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            message = codec.decode(sample.payload.to_bytes(), str(sample.encoding))
        except Exception:
            with lock:
                received["bad"] += 1
            return
        with lock:
            if isinstance(message, Pose):
                values = [message.x, message.y, message.theta, *message.covariance]
                received["poses"] += 1
                if received["first_seq"] < 0:
                    received["first_seq"] = message.seq
                if not all(math.isfinite(v) for v in values):
                    received["bad"] += 1
            elif isinstance(message, Status):
                statuses.append(message)

    warm_kernels()
    with tempfile.TemporaryDirectory(prefix="lidarloc-soak-") as tmp:
        config = Path(tmp, "soak.toml")
        # The soak pushes poses at ~20× a real lidar's rate: Zenoh's DROP policy (a slow
        # subscriber never stalls the daemon) drops a message its link cannot take within
        # 1 ms, which at that rate loses about one pose in 400 to the machine's scheduling,
        # not to the daemon. The soak lets the link wait 200 ms, so that what it counts as
        # lost is the daemon's (the policy itself is tested in tests/reliability).
        zenoh_cfg = Path(tmp, "zenoh.json5")
        zenoh_cfg.write_text(
            json.dumps(
                {
                    "transport": {
                        "link": {
                            "tx": {
                                "queue": {
                                    "congestion_control": {"drop": {"wait_before_drop": 200_000}}
                                }
                            }
                        }
                    }
                }
            )
        )
        config.write_text(
            f'[robot]\nid = "soak"\n[lidar]\nmodel = "rplidar"\nport = "{device.path}"\n'
            f'[zenoh]\nlisten = ["{endpoint}"]\nconfig_file = "{zenoh_cfg}"\n'
            '[log]\nlevel = "warning"\nformat = "json"\n'
            f'[odometry]\nsource = "{"zenoh" if odometry_hz > 0 else "none"}"\n'
        )
        log_path = Path(tmp, "daemon.log")
        with log_path.open("wb") as log:
            proc = subprocess.Popen(
                dies_with_us([sys.executable, "-m", "daemon", "run", "--config", str(config)]),
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        session = None
        base: BasePublisher | None = None
        try:
            client = loopback_defaults("client", connect=[endpoint])
            cfg = zenoh.Config.from_json5(json.dumps(client))
            deadline = time.monotonic() + DAEMON_UP_S
            while session is None:
                try:
                    session = zenoh.open(cfg)
                except zenoh.ZError:
                    if time.monotonic() > deadline or proc.poll() is not None:
                        raise RuntimeError(
                            "the daemon did not come up:\n" + log_path.read_text()[-2000:]
                        ) from None
                    time.sleep(0.1)
            # A FIFO channel, drained by a thread of ours, not a Python callback on Zenoh's own
            # thread: a callback that waits for the GIL (the main thread sampling /proc, another
            # job on the machine) backs the link up, and the daemon then drops poses (its
            # publishers' congestion control is DROP: a slow subscriber never stalls it).
            sub = session.declare_subscriber(
                "robots/soak/lidarloc/*", zenoh.handlers.FifoChannel(1 << 20)
            )

            def drain() -> None:
                for sample in sub:  # ends when the subscriber is undeclared
                    on_sample(sample)

            drainer = threading.Thread(target=drain, daemon=True)
            drainer.start()
            if odometry_hz > 0:
                base = BasePublisher(session, keys.base_odom, odometry_hz)
                base.start()
            while not device.streaming:  # the driver's start-up dialogue
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError("the daemon never started the scan")
                time.sleep(0.01)
            started = time.monotonic()
            samples: list[tuple[float, int, float]] = []
            fd_samples: list[tuple[float, int, int, int]] = []
            end_by = started + timeout_s
            bar = progress(n_scans, desc="soak", unit="scan", enabled=show_progress)
            with bar:
                while not device.done.is_set():
                    if proc.poll() is not None:
                        raise RuntimeError("the daemon died:\n" + log_path.read_text()[-2000:])
                    if time.monotonic() > end_by:
                        raise RuntimeError(f"soak exceeded {timeout_s} s")
                    now_s, sent = time.monotonic() - started, device.sent
                    samples.append((now_s, sent, memory_mb(proc.pid)[0]))
                    fd_samples.append((now_s, sent, open_fds(proc.pid), thread_count(proc.pid)))
                    bar.update(sent - (samples[-2][1] if len(samples) > 1 else 0))
                    bar.set_postfix(f"RSS {samples[-1][2]:.1f} MB, fds {fd_samples[-1][2]}")
                    device.done.wait(sample_s)
            elapsed_s = _drain(proc.pid, session, keys.status, codec) - started
            now_s = time.monotonic() - started
            samples.append((now_s, device.sent, memory_mb(proc.pid)[0]))
            fd_samples.append((now_s, device.sent, open_fds(proc.pid), thread_count(proc.pid)))
            if base is not None:
                base.close()
            final = _query_status(session, keys.status, codec)
            # The last poses in flight: a subscriber starved of CPU (another job on the machine)
            # can be seconds behind; wait until it has them all, or has stopped receiving.
            wait_until_s, last_count, still_since = time.monotonic() + 10.0, -1, time.monotonic()
            while time.monotonic() < wait_until_s:
                with lock:
                    got, first = received["poses"], max(received["first_seq"], 0)
                if got >= final.counters.poses - first:
                    break
                if got != last_count:
                    last_count, still_since = got, time.monotonic()
                elif time.monotonic() - still_since > 1.0:
                    break  # nothing more is coming: what is missing was lost
                time.sleep(0.05)
            sub.undeclare()  # type: ignore[no-untyped-call]
            drainer.join(2.0)  # the channel ends with the subscriber
        finally:
            if base is not None:
                base.close()
            if session is not None:
                session.close()  # type: ignore[no-untyped-call]
            stop(proc)
            device.stop()
        # The daemon logs at warning level here: every line is worth keeping (a reconnect, a
        # dropped odometry sample), and its temporary folder is about to go.
        warnings = log_path.read_text(errors="replace").splitlines()

    c = final.counters
    with lock:
        poses_received, bad, first_seq = received["poses"], received["bad"], received["first_seq"]
    return SoakResult(
        scans_sent=device.sent,
        elapsed_s=elapsed_s,
        scans_assembled=c.scans,
        superseded=c.dropped,
        poses_published=c.poses,
        poses_received=poses_received,
        not_updated=c.not_updated,
        bad_payloads=bad,
        frames_bad=c.bad_checksum + c.resyncs,
        device_opens=c.device_opens,
        rss_samples=samples,
        warmup_scans=int(warmup * n_scans),
        before_subscribed=max(first_seq, 0),
        estimator_ms_median=final.estimator_ms_median,
        fd_samples=fd_samples,
        daemon_warnings=warnings,
        odometry_sent=base.sent if base is not None else 0,
        odometry={
            k: getattr(final.odometry, k)
            for k in ("state", "received", "accepted", "dropped", "fused", "lidar_rejected")
        }
        | {"dropped_by_reason": dict(final.odometry.dropped_by_reason)},
    )


def _query_status(session: Any, key: str, codec: Any) -> Any:
    for reply in session.get(key, timeout=5.0):
        if reply.ok is not None:
            return codec.decode(reply.ok.payload.to_bytes(), str(reply.ok.encoding))
    raise RuntimeError("no status reply")


def _drain(pid: int, session: Any, key: str, codec: Any) -> float:
    """Wait until the daemon has taken in everything written (its counters stop moving)."""
    last: tuple[int, int] | None = None
    last_change_s = time.monotonic()
    while time.monotonic() - last_change_s < 0.5:
        counters = _query_status(session, key, codec).counters
        now = (counters.scans, counters.poses)
        if now != last:
            last, last_change_s = now, time.monotonic()
        time.sleep(0.05)
    return last_change_s


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="lidarloc bench soak", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--scans", type=int, default=100_000, help="revolutions to push through")
    parser.add_argument("--distinct", type=int, default=200, help="distinct revolutions rendered")
    parser.add_argument(
        "--warmup",
        type=float,
        default=0.1,
        help="fraction of the scans before memory growth is measured",
    )
    parser.add_argument(
        "--odometry-hz",
        type=float,
        default=50.0,
        help="wheel odometry published to the daemon at this rate (0: none)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if args.scans < 1 or args.distinct < 2 or not 0.0 <= args.warmup < 1.0:
        parser.error("need --scans ≥ 1, --distinct ≥ 2 and 0 ≤ --warmup < 1")
    if not 0.0 <= args.odometry_hz <= 1000.0:
        parser.error("need 0 ≤ --odometry-hz ≤ 1000")
    # A million scans take a while: sample memory and descriptors about 200 times in the run.
    sample_s = min(5.0, max(0.5, args.scans / 1700.0 / 200.0))
    result = run_soak(
        args.scans,
        distinct=args.distinct,
        warmup=args.warmup,
        sample_s=sample_s,
        timeout_s=max(3600.0, args.scans / 100.0),
        odometry_hz=args.odometry_hz,
        show_progress=not args.json,
    )
    figures = result.as_dict()
    if args.json:
        print(json.dumps(figures))
        return 0
    t, c = figures["throughput"], figures["counts"]
    d, m = figures["drops_beyond_policy"], figures["rss_mb"]
    print(
        f"soak: {result.scans_sent} revolutions (RPLIDAR standard mode, 360 beams) through the "
        f"daemon in {figures['elapsed_s']} s"
    )
    print(
        f"  throughput: {t['scans_assembled_per_s']} scans/s assembled, "
        f"{t['poses_published_per_s']} poses/s published, {t['poses_received_per_s']} received "
        f"(estimator median {t['estimator_ms_median']} ms/scan)"
    )
    print(
        f"  superseded (latest-only policy): {c['superseded_latest_only']}; "
        f"drops beyond the policy: {d['total']} (before assembly {d['lost_before_assembly']}, "
        f"in the daemon {d['lost_in_daemon']}, in transport {d['lost_in_transport']})"
    )
    print(
        f"  bad frames {c['bad_frames']}, device opens {c['device_opens']}, "
        f"non-finite or undecodable payloads {c['bad_payloads']}"
    )
    print(
        f"  RSS: {m['after_warmup']} MB after warm-up, {m['final']} MB at the end "
        f"(max {m['max']}): growth {m['growth_after_warmup']} MB (aim ≤ {GROWTH_AIM_MB} MB)"
    )
    print(
        "  RSS over time:  "
        + "  ".join(f"{s['scans']}:{s['rss_mb']}" for s in figures["rss_over_time"])
    )
    fd = figures["descriptors"]
    print(
        f"  descriptors: {fd['after_warmup']} after warm-up, {fd['final']} at the end "
        f"(max {fd['max']}): growth {fd['growth_after_warmup']}; threads "
        f"{fd['threads_min_max'][0]}..{fd['threads_min_max'][1]}"
    )
    print(
        "  descriptors over time:  "
        + "  ".join(f"{s['scans']}:{s['fds']}" for s in figures["descriptors_over_time"])
    )
    w = figures["daemon_warnings"]
    if w["lines"]:
        print(f"  the daemon's log: {w['lines']} warning lines; the first ones:")
        for line in w["first"]:
            print(f"    {line[:300]}")
    o = figures["odometry"]
    if o.get("sent"):
        print(
            f"  odometry: {o['sent']} samples sent, {o['received']} received, "
            f"{o['accepted']} accepted, {o['dropped']} dropped {o['dropped_by_reason']}; "
            f"fused on {o['fused']} scans, lidar rejected on {o['lidar_rejected']}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
