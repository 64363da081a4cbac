"""`lidarloc bench soak [--scans N]`: push N scans as fast as possible through the whole daemon.

What runs: the daemon as a subprocess (`python -m daemon run`), reading a fake RPLIDAR on a pty
through the production serial driver and decoder (standard scan mode), its estimator, and its
Zenoh publishers; a Zenoh subscriber in this process receives and decodes every pose. The fake is
unthrottled: it answers the driver's start-up dialogue like the drivers' FakeRplidar (it is one),
then writes revolutions back to back without losing a byte (it waits for room in the pty rather
than dropping), so the daemon's reader sets the pace. The revolutions are K distinct simulated
ones rendered once by the production encoder, played forwards then backwards (0..K-1, K-2..1, …)
so that the motion reverses instead of teleporting.

Printed figures:
  * throughput: scans assembled by the daemon per second, poses published and received per second;
  * drops: scans superseded in the latest-only slot (by policy), and drops beyond the policy:
    revolutions written but never assembled, assembled scans neither superseded nor turned into a
    pose (e.g. an estimator exception), poses published but not received (counted by `seq` from
    the first pose received: those published before the subscription reached the daemon were
    sent to nobody);
  * resident memory (VmRSS) of the daemon over time, and its growth after warm-up (the first
    `--warmup` fraction of the scans), against the 5 MB aim.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from daemon.benchmarks.process import free_port, memory_mb, stop

GROWTH_AIM_MB = 5.0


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
        }


def _thin(samples: list[tuple[float, int, float]], n: int) -> list[tuple[float, int, float]]:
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
) -> SoakResult:
    """Run the daemon on the soak device until `n_scans` revolutions are through; measure it.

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

    with tempfile.TemporaryDirectory(prefix="lidarloc-soak-") as tmp:
        config = Path(tmp, "soak.toml")
        config.write_text(
            f'[robot]\nid = "soak"\n[lidar]\nmodel = "rplidar"\nport = "{device.path}"\n'
            f'[zenoh]\nlisten = ["{endpoint}"]\n[log]\nlevel = "warning"\nformat = "json"\n'
        )
        log_path = Path(tmp, "daemon.log")
        with log_path.open("wb") as log:
            proc = subprocess.Popen(
                [sys.executable, "-m", "daemon", "run", "--config", str(config)],
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        session = None
        try:
            client = loopback_defaults("client", connect=[endpoint])
            cfg = zenoh.Config.from_json5(json.dumps(client))
            deadline = time.monotonic() + 30.0
            while session is None:
                try:
                    session = zenoh.open(cfg)
                except zenoh.ZError:
                    if time.monotonic() > deadline or proc.poll() is not None:
                        raise RuntimeError(
                            "the daemon did not come up:\n" + log_path.read_text()[-2000:]
                        ) from None
                    time.sleep(0.1)
            sub = session.declare_subscriber("robots/soak/lidarloc/*", on_sample)
            while not device.streaming:  # the driver's start-up dialogue
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError("the daemon never started the scan")
                time.sleep(0.01)
            started = time.monotonic()
            samples: list[tuple[float, int, float]] = []
            end_by = started + timeout_s
            while not device.done.is_set():
                if proc.poll() is not None:
                    raise RuntimeError("the daemon died:\n" + log_path.read_text()[-2000:])
                if time.monotonic() > end_by:
                    raise RuntimeError(f"soak exceeded {timeout_s} s")
                samples.append((time.monotonic() - started, device.sent, memory_mb(proc.pid)[0]))
                device.done.wait(sample_s)
            elapsed_s = _drain(proc.pid, session, keys.status, codec) - started
            samples.append((time.monotonic() - started, device.sent, memory_mb(proc.pid)[0]))
            final = _query_status(session, keys.status, codec)
            time.sleep(0.3)  # the last poses in flight
            sub.undeclare()  # type: ignore[no-untyped-call]
        finally:
            if session is not None:
                session.close()  # type: ignore[no-untyped-call]
            stop(proc)
            device.stop()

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
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if args.scans < 1 or args.distinct < 2 or not 0.0 <= args.warmup < 1.0:
        parser.error("need --scans ≥ 1, --distinct ≥ 2 and 0 ≤ --warmup < 1")
    result = run_soak(args.scans, distinct=args.distinct, warmup=args.warmup)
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
