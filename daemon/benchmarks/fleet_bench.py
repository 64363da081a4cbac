"""`lidarloc bench fleet --robots N --seconds S [--json]`: a fleet of robots on one Zenoh router.

What runs, all on loopback:
  * one router: a Python Zenoh session in `mode: "router"` in its own process (zenohd has no
    package on PyPI; the Python session runs the same Rust router), so that its CPU and memory
    are its own and it can be killed and restarted (`--restart-router-at S`);
  * `--daemons` real daemons (`python -m daemon run`), each on a fake RPLIDAR on a pty served
    from this process at its real 10 Hz, clients of the router, publishing their real poses,
    corners and status;
  * the other robots as lightweight publishers, ten per process: a client session each, a
    liveliness token, and `protocol.messages` Pose and Corners at `--rate-hz` (10: a scan rate)
    and Status at 1 Hz (the daemon's rate), encoded by `protocol.Codec` like the daemon's own;
    each pose carries its send time as `stamp_ns`;
  * a monitor in this process: one wildcard subscription `robots/*/lidarloc/**` that decodes
    every sample (latency = arrival − the pose's `stamp_ns`, same host clock);
  * the `zenoh` command-line tool (zenoh-cli) subscribed to `robots/*/lidarloc/pose`, its lines
    counted and parsed;
  * with `--slow-monitor`, a second monitor whose callback takes `--slow-ms` per sample: it
    cannot keep up, and the figures show what it gets and whether the others notice.

Delivery is counted per lightweight robot by `seq` (sent: what its publisher put in the window;
received: distinct seqs the monitor decoded); the daemons' poses are counted by the `seq` span
the monitor saw in the window. With `--restart-router-at S` the router is killed (SIGKILL, as a
crash) S seconds into the window and started again on the same port; the poses sent while it
was down are lost by design (Zenoh does not queue for an absent router), so delivery is also
given outside the outage, with the time each robot's poses took to come back.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from daemon.benchmarks.process import cpu_s, dies_with_us, free_port, memory_mb, stop, warm_kernels

ROOT = Path(__file__).resolve().parents[2]
SELF = (sys.executable, "-m", "daemon.benchmarks.fleet_bench")  # the router and robot processes
ROBOTS_PER_PROCESS = 10
SETUP_S = 20.0  # the longest the sessions may take to come up
DAEMON_START_S = 90.0  # and the daemons to publish a first pose (a loaded machine is slow)


def _session_config(mode: str, endpoint: str) -> Any:
    import zenoh

    from daemon.zenoh_session import loopback_defaults

    if mode == "router":
        config = loopback_defaults("router", listen=[endpoint])
    else:
        config = loopback_defaults("client", connect=[endpoint])
    return zenoh.Config.from_json5(json.dumps(config))


def open_client(endpoint: str, deadline_s: float) -> Any:
    """A client session of the router at `endpoint`, retried until `deadline_s` (monotonic)."""
    import zenoh

    while True:
        try:
            return zenoh.open(_session_config("client", endpoint))
        except zenoh.ZError:
            if time.monotonic() > deadline_s:
                raise
            time.sleep(0.1)


# -- the router process ----------------------------------------------------------------------------


def router_main(endpoint: str) -> int:
    """Run a router session on `endpoint` until SIGTERM."""
    import zenoh

    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    session = zenoh.open(_session_config("router", endpoint))
    print("ready", flush=True)
    done.wait()
    session.close()  # type: ignore[no-untyped-call]
    return 0


class Router:
    """The router subprocess: start, kill, restart on the same port; its CPU and memory."""

    def __init__(self, endpoint: str) -> None:
        self.endpoint = endpoint
        self.proc: subprocess.Popen[bytes] | None = None
        self.cpu_before_s = 0.0  # CPU of routers already gone (restarts)

    def start(self) -> None:
        self.proc = subprocess.Popen(
            dies_with_us([*SELF, "--role", "router", "--endpoint", self.endpoint]),
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
        )
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()  # "ready" once it listens
        if not line.startswith(b"ready"):
            raise RuntimeError("the router did not start")

    def kill(self) -> None:
        assert self.proc is not None
        self.cpu_before_s += cpu_s(self.proc.pid)
        self.proc.kill()
        self.proc.wait(5.0)

    def cpu_s(self) -> float:
        assert self.proc is not None
        return self.cpu_before_s + cpu_s(self.proc.pid)

    def rss_mb(self) -> float:
        assert self.proc is not None
        return memory_mb(self.proc.pid)[0]

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            stop(self.proc)


# -- the lightweight robots ------------------------------------------------------------------------


def _corners(seq: int) -> list[Any]:
    from protocol.messages import Corner

    return [
        Corner(x=1.0 + 0.1 * i, y=-2.0 + 0.3 * i, angle=math.pi / 2, matched=i % 2 == 0)
        for i in range(6 + seq % 3)
    ]


def robots_main(
    endpoint: str, robots: list[str], start_at_ns: int, seconds: float, rate_hz: float
) -> int:
    """Publish as `robots` from `start_at_ns` (epoch) for `seconds`; print what was sent (JSON)."""
    from protocol import Codec, Corners, Pose, Status, robot_keys
    from protocol.messages import Counters

    codec = Codec()
    deadline_s = time.monotonic() + SETUP_S
    sessions = [open_client(endpoint, deadline_s) for _ in robots]
    keys = [robot_keys(robot) for robot in robots]
    publishers = [
        (s.declare_publisher(k.pose), s.declare_publisher(k.corners), s.declare_publisher(k.status))
        for s, k in zip(sessions, keys, strict=True)
    ]
    tokens = [s.liveliness().declare_token(k.alive) for s, k in zip(sessions, keys, strict=True)]
    sent = {robot: {"poses": 0, "corners": 0, "status": 0, "errors": 0} for robot in robots}
    period_ns = int(1e9 / rate_hz)
    end_ns = start_at_ns + int(seconds * 1e9)
    # robot i publishes at phase i/n of the period, as independent robots would
    phases = [i * period_ns // len(robots) for i in range(len(robots))]
    ticks = [0] * len(robots)
    cpu_start = time.process_time()
    while True:
        # the next robot due, and when
        i = min(range(len(robots)), key=lambda j: ticks[j] * period_ns + phases[j])
        due_ns = start_at_ns + ticks[i] * period_ns + phases[i]
        if due_ns >= end_ns:
            break
        wait_s = (due_ns - time.time_ns()) / 1e9
        if wait_s > 0:
            time.sleep(wait_s)
        robot, seq = robots[i], ticks[i]
        ticks[i] += 1
        now_ns = time.time_ns()
        pose = Pose(
            robot=robot,
            seq=seq,
            stamp_ns=now_ns,
            x=0.01 * seq,
            y=1.0,
            theta=0.001 * seq,
            covariance=[1e-4, 0, 0, 0, 1e-4, 0, 0, 0, 1e-5],
            corners_seen=8,
            corners_matched=6,
            scan_seq=seq,
        )
        pose_pub, corners_pub, status_pub = publishers[i]
        try:
            pose_pub.put(codec.encode(pose), encoding=codec.encoding)
            sent[robot]["poses"] += 1
            corners = Corners(robot=robot, seq=seq, stamp_ns=now_ns, corners=_corners(seq))
            corners_pub.put(codec.encode(corners), encoding=codec.encoding)
            sent[robot]["corners"] += 1
            if seq % max(1, round(rate_hz)) == 0:
                status = Status(
                    robot=robot,
                    stamp_ns=now_ns,
                    state="ok",
                    device="fleet-bench",
                    scan_rate_hz=rate_hz,
                    uptime_s=seq / rate_hz,
                    counters=Counters(scans=seq, poses=seq),
                )
                status_pub.put(codec.encode(status), encoding=codec.encoding)
                sent[robot]["status"] += 1
        except Exception:
            sent[robot]["errors"] += 1
    cpu_used_s = time.process_time() - cpu_start
    for token in tokens:
        token.undeclare()
    for session in sessions:
        session.close()
    print(json.dumps({"sent": sent, "cpu_s": cpu_used_s}), flush=True)
    return 0


# -- the monitors ----------------------------------------------------------------------------------


@dataclass
class Arrivals:
    """What one monitor decoded: per robot, the pose seqs with arrival time and latency."""

    slow_s: float = 0.0
    poses: dict[str, list[tuple[int, float, float]]] = field(
        default_factory=lambda: defaultdict(list)
    )  # robot → [(seq, arrival monotonic s, latency ms)]
    others: dict[str, int] = field(default_factory=lambda: defaultdict(int))  # kind → count
    bad: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def callback(self) -> Any:
        from protocol import Codec, Pose

        codec = Codec()

        def on_sample(sample: Any) -> None:
            now_ns = time.time_ns()
            arrival_s = time.monotonic()
            try:
                message = codec.decode(sample.payload.to_bytes(), str(sample.encoding))
            except Exception:
                with self.lock:
                    self.bad += 1
                return
            with self.lock:
                if isinstance(message, Pose):
                    latency_ms = (now_ns - message.stamp_ns) / 1e6
                    self.poses[message.robot].append((message.seq, arrival_s, latency_ms))
                else:
                    self.others[type(message).__name__.lower()] += 1
            if self.slow_s:
                time.sleep(self.slow_s)  # a monitor that cannot keep up (a slow UI, a disk)

        return on_sample


def _percentile(values: list[float], q: float) -> float:
    """The nearest-rank `q`th percentile (a value that occurred), NaN for none."""
    import numpy as np

    return float(np.percentile(values, q, method="inverted_cdf")) if values else math.nan


class CliSubscriber:
    """`zenoh subscribe -k robots/*/lidarloc/pose` with the shipped loopback client config."""

    def __init__(self, endpoint: str) -> None:
        import shutil

        cli = shutil.which("zenoh", path=str(Path(sys.executable).parent)) or shutil.which("zenoh")
        self.available = cli is not None
        self.lines: list[tuple[float, str]] = []
        if cli is None:
            return
        self.proc = subprocess.Popen(
            [
                cli,
                "--config",
                str(ROOT / "deploy/zenoh/cli-client.json5"),
                "--cfg",
                f'connect/endpoints:["{endpoint}"]',
                "subscribe",
                "-k",
                "robots/*/lidarloc/pose",
                "--decoder",
                "text",
                "--line",
                "{value}",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        self._reader = threading.Thread(target=self._read, name="zenoh-cli", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append((time.monotonic(), line))

    def poses(self) -> dict[str, list[tuple[int, float]]]:
        """robot → [(seq, arrival)] of the lines that parse as poses."""
        out: dict[str, list[tuple[int, float]]] = defaultdict(list)
        for arrival_s, line in list(self.lines):
            try:
                obj = json.loads(line)
                out[obj["robot"]].append((int(obj["seq"]), arrival_s))
            except (ValueError, KeyError, TypeError):
                continue
        return out

    def cpu_s(self) -> float:
        return cpu_s(self.proc.pid) if self.available and self.proc.poll() is None else math.nan

    def stop(self) -> None:
        if self.available:
            self.proc.terminate()
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)


# -- the benchmark ---------------------------------------------------------------------------------


def _daemon_config(robot: str, endpoint: str, port: str) -> str:
    return (
        f'[robot]\nid = "{robot}"\n[lidar]\nmodel = "rplidar"\nport = "{port}"\n'
        f'[zenoh]\nmode = "client"\nlisten = []\nconnect = ["{endpoint}"]\n'
        '[log]\nformat = "json"\nlevel = "info"\n'
    )


def run_fleet(
    robots: int,
    seconds: float,
    *,
    daemons: int = 2,
    rate_hz: float = 10.0,
    restart_router_at_s: float | None = None,
    slow_monitor: bool = False,
    slow_ms: float = 20.0,
    cli: bool = True,
) -> dict[str, Any]:
    """Run the fleet for `seconds` and return the figures (see the module docstring)."""
    daemons = min(daemons, robots)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    if daemons:
        warm_kernels()
    router = Router(endpoint)
    router.start()
    names = [f"fleet-{i:03d}" for i in range(robots)]
    daemon_names, light_names = names[:daemons], names[daemons:]
    procs: list[subprocess.Popen[bytes]] = []
    fakes: list[Any] = []
    publishers: list[subprocess.Popen[str]] = []
    monitor_session = slow_session = None
    cli_sub: CliSubscriber | None = None
    deadline_s = time.monotonic() + SETUP_S
    with tempfile.TemporaryDirectory(prefix="lidarloc-fleet-") as tmp:
        try:
            from drivers.fake import make_fake

            for i, robot in enumerate(daemon_names):
                fake = make_fake("rplidar", seed=i)  # 10 Hz, in real time, on a pty
                fake.start()
                fakes.append(fake)
                config = Path(tmp, f"{robot}.toml")
                config.write_text(_daemon_config(robot, endpoint, fake.path))
                with Path(tmp, f"{robot}.log").open("wb") as log:
                    procs.append(
                        subprocess.Popen(
                            dies_with_us(
                                [sys.executable, "-m", "daemon", "run", "--config", str(config)]
                            ),
                            cwd=ROOT,
                            stdout=log,
                            stderr=subprocess.STDOUT,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"},
                        )
                    )
            monitor = Arrivals()
            monitor_session = open_client(endpoint, deadline_s)
            monitor_session.declare_subscriber("robots/*/lidarloc/**", monitor.callback())
            slow = Arrivals(slow_s=slow_ms / 1000.0)
            if slow_monitor:
                slow_session = open_client(endpoint, deadline_s)
                slow_session.declare_subscriber("robots/*/lidarloc/**", slow.callback())
            if cli:
                cli_sub = CliSubscriber(endpoint)
            # the daemons' poses reach the monitor (and the CLI): everyone is connected
            while not all(monitor.poses.get(r) for r in daemon_names) or (
                cli_sub is not None and cli_sub.available and daemons and not cli_sub.lines
            ):
                if time.monotonic() > deadline_s + DAEMON_START_S:
                    missing = [r for r in daemon_names if not monitor.poses.get(r)]
                    logs = "".join(
                        Path(tmp, f"{r}.log").read_text(errors="replace")[-1500:] for r in missing
                    )
                    raise RuntimeError(
                        f"no pose of {missing or 'the daemons'} reached the monitor"
                        f"{'' if missing else ' through the zenoh CLI'}:\n{logs}"
                    )
                if any(p.poll() is not None for p in procs):
                    raise RuntimeError("a daemon exited during start-up")
                time.sleep(0.1)
            if not daemons:
                time.sleep(1.0)  # the CLI's subscription reaches the router
            # the lightweight robots start together, once every process has its sessions
            start_at_ns = time.time_ns() + int(max(2.0, 0.08 * len(light_names)) * 1e9)
            for first in range(0, len(light_names), ROBOTS_PER_PROCESS):
                group = light_names[first : first + ROBOTS_PER_PROCESS]
                publishers.append(
                    subprocess.Popen(
                        dies_with_us(
                            [
                                *SELF,
                                "--role=robots",
                                f"--endpoint={endpoint}",
                                f"--names={','.join(group)}",
                                f"--start-at-ns={start_at_ns}",
                                f"--seconds={seconds}",
                                f"--rate-hz={rate_hz}",
                            ]
                        ),
                        cwd=ROOT,
                        stdout=subprocess.PIPE,
                        text=True,
                    )
                )
            time.sleep(max(0.0, (start_at_ns - time.time_ns()) / 1e9))
            window_start_s = time.monotonic()
            router_cpu0 = router.cpu_s()
            rss_start = router.rss_mb()
            cli_cpu0 = cli_sub.cpu_s() if cli_sub is not None else math.nan
            restart: dict[str, Any] = {}
            if restart_router_at_s is not None:
                time.sleep(restart_router_at_s)
                killed_s = time.monotonic()
                router.kill()
                router.start()
                up_s = time.monotonic()
                restart = {"at_s": round(killed_s - window_start_s, 2), "down_s": up_s - killed_s}
                restart["_killed"], restart["_up"] = killed_s, up_s
            window_end_s = window_start_s + seconds
            while time.monotonic() < window_end_s:
                time.sleep(0.05)
            router_cpu_s = router.cpu_s() - router_cpu0
            rss_end = router.rss_mb()
            cli_cpu_s = (cli_sub.cpu_s() - cli_cpu0) if cli_sub is not None else math.nan
            outputs = []
            for pub in publishers:
                out, _ = pub.communicate(timeout=SETUP_S + seconds + 30.0)
                outputs.append(json.loads(out.strip().splitlines()[-1]))
            time.sleep(1.0)  # the last samples in flight (and a slow monitor's backlog)
        finally:
            for pub in publishers:
                if pub.poll() is None:
                    pub.kill()
            for proc in procs:
                stop(proc)
            for fake in fakes:
                fake.stop()
            if cli_sub is not None:
                cli_sub.stop()
            for session in (monitor_session, slow_session):
                if session is not None:
                    session.close()
            router.stop()
    return _figures(
        robots=robots,
        seconds=seconds,
        daemon_names=daemon_names,
        light_names=light_names,
        outputs=outputs,
        monitor=monitor,
        slow=slow if slow_monitor else None,
        cli_sub=cli_sub,
        window=(window_start_s, window_start_s + seconds),
        router_cpu_s=router_cpu_s,
        router_rss=(rss_start, rss_end),
        cli_cpu_s=cli_cpu_s,
        restart=restart,
        rate_hz=rate_hz,
    )


def _delivery(
    arrivals: dict[str, list[tuple[int, float, float]]] | dict[str, list[tuple[int, float]]],
    sent: dict[str, int],
    outage: tuple[float, float] | None = None,
) -> tuple[int, int]:
    """(received, sent) over the lightweight robots: distinct seqs below each robot's count."""
    received = 0
    for robot, n in sent.items():
        received += len({a[0] for a in arrivals.get(robot, []) if 0 <= a[0] < n})
    return received, sum(sent.values())


def _figures(
    *,
    robots: int,
    seconds: float,
    daemon_names: list[str],
    light_names: list[str],
    outputs: list[dict[str, Any]],
    monitor: Arrivals,
    slow: Arrivals | None,
    cli_sub: CliSubscriber | None,
    window: tuple[float, float],
    router_cpu_s: float,
    router_rss: tuple[float, float],
    cli_cpu_s: float,
    restart: dict[str, Any],
    rate_hz: float,
) -> dict[str, Any]:
    sent_by_robot: dict[str, dict[str, int]] = {}
    publisher_cpu_s = 0.0
    for out in outputs:
        sent_by_robot.update(out["sent"])
        publisher_cpu_s += out["cpu_s"]
    poses_sent = {r: v["poses"] for r, v in sent_by_robot.items()}
    with monitor.lock:
        light = {r: list(monitor.poses.get(r, [])) for r in light_names}
        daemon = {r: list(monitor.poses.get(r, [])) for r in daemon_names}
        others = dict(monitor.others)
    received, sent = _delivery(light, poses_sent)
    latencies = [lat for arr in light.values() for _, _, lat in arr]
    # when the lost poses were sent (s into the window): a burst is a stall, spread is steady loss
    lost_at_s = sorted(
        seq / rate_hz
        for robot, n in poses_sent.items()
        for seq in set(range(n)) - {a[0] for a in light.get(robot, [])}
    )
    # the daemons: their seq span within the window, and what arrived of it
    start_s, end_s = window
    d_sent = d_received = 0
    d_latency: list[float] = []
    for arr in daemon.values():
        inside = [a for a in arr if start_s <= a[1] <= end_s]
        if inside:
            seqs = {a[0] for a in inside}
            d_sent += max(seqs) - min(seqs) + 1
            d_received += len(seqs)
            d_latency += [a[2] for a in inside]
    figures: dict[str, Any] = {
        "robots": robots,
        "daemons": len(daemon_names),
        "lightweight": len(light_names),
        "seconds": seconds,
        "rate_hz": rate_hz,
        "poses_sent": sent,
        "poses_received": received,
        "delivery_pct": round(100.0 * received / max(sent, 1), 3),
        "latency_ms": {
            "p50": round(_percentile(latencies, 50), 2),
            "p99": round(_percentile(latencies, 99), 2),
            "max": round(max(latencies, default=math.nan), 2),
        },
        "lost_sent_at_s": _spans(lost_at_s, 1.0 / rate_hz),
        "messages_per_s": round(
            sum(sum(v.values()) for v in sent_by_robot.values()) / max(seconds, 1e-9)
        ),
        "monitor_other_messages": others,
        "monitor_bad_payloads": monitor.bad,
        "daemon_poses": {
            "sent_in_window": d_sent,
            "received": d_received,
            "delivery_pct": round(100.0 * d_received / max(d_sent, 1), 3),
            "latency_from_scan_ms": {
                "p50": round(_percentile(d_latency, 50), 2),
                "p99": round(_percentile(d_latency, 99), 2),
            },
        },
        "router": {
            "cpu_pct_of_core": round(100.0 * router_cpu_s / max(seconds, 1e-9), 1),
            "rss_mb_start": round(router_rss[0], 1),
            "rss_mb_end": round(router_rss[1], 1),
        },
        "publishers_cpu_pct_of_core": round(100.0 * publisher_cpu_s / max(seconds, 1e-9), 1),
        "publish_errors": sum(v["errors"] for v in sent_by_robot.values()),
    }
    if cli_sub is not None and cli_sub.available:
        cli_poses = cli_sub.poses()
        cli_received, _ = _delivery(cli_poses, poses_sent)
        figures["zenoh_cli"] = {
            "poses_received": cli_received,
            "delivery_pct": round(100.0 * cli_received / max(sent, 1), 3),
            "cpu_pct_of_core": round(100.0 * cli_cpu_s / max(seconds, 1e-9), 1),
        }
    if slow is not None:
        with slow.lock:
            slow_light = {r: list(slow.poses.get(r, [])) for r in light_names}
            slow_others = sum(slow.others.values())
        slow_received, _ = _delivery(slow_light, poses_sent)
        slow_lat = [lat for arr in slow_light.values() for _, _, lat in arr]
        figures["slow_monitor"] = {
            "ms_per_sample": round(slow.slow_s * 1000.0, 1),
            "poses_received": slow_received,
            "other_messages": slow_others,
            "delivery_pct": round(100.0 * slow_received / max(sent, 1), 3),
            "latency_ms": {
                "p50": round(_percentile(slow_lat, 50), 2),
                "p99": round(_percentile(slow_lat, 99), 2),
            },
        }
    if restart:
        killed, up = restart.pop("_killed"), restart.pop("_up")
        # each robot's first pose after the router came back, and the poses sent meanwhile
        back = []
        for arr in light.values():
            after = [a[1] for a in arr if a[1] >= up]
            if after:
                back.append(min(after) - up)
        outside = {
            r: {a[0] for a in arr if not killed <= a[1] < up + 1.0} for r, arr in light.items()
        }
        lost = sent - received
        figures["router_restart"] = {
            "at_s": restart["at_s"],
            "down_s": round(restart["down_s"], 3),
            "robots_back": len(back),
            "back_after_s": {
                "median": round(_percentile(back, 50), 3),
                "max": round(max(back, default=math.nan), 3),
            },
            "poses_lost": lost,
            "poses_lost_per_robot": round(lost / max(len(light_names), 1), 1),
            "received_outside_outage": sum(len(s) for s in outside.values()),
        }
    return figures


def _spans(times_s: list[float], gap_s: float) -> list[list[float]]:
    """Sorted times grouped into [first, last, count] runs no more than `gap_s` apart."""
    spans: list[list[float]] = []
    for t in times_s:
        if spans and t - spans[-1][1] <= gap_s + 1e-9:
            spans[-1][1] = t
            spans[-1][2] += 1
        else:
            spans.append([t, t, 1])
    return [[round(a, 1), round(b, 1), n] for a, b, n in spans]


def _print(figures: dict[str, Any]) -> None:
    f = figures
    print(
        f"fleet: {f['robots']} robots ({f['daemons']} daemons, {f['lightweight']} lightweight) "
        f"on one router for {f['seconds']} s at {f['rate_hz']} Hz, {f['messages_per_s']} msg/s"
    )
    print(
        f"  poses: {f['poses_received']}/{f['poses_sent']} delivered to the monitor "
        f"({f['delivery_pct']} %); latency p50 {f['latency_ms']['p50']} ms, "
        f"p99 {f['latency_ms']['p99']} ms, max {f['latency_ms']['max']} ms"
    )
    if f["lost_sent_at_s"]:
        print(
            "  lost poses, by when they were sent (s into the window: first, last, count): "
            + ", ".join(f"{a}–{b}: {n}" for a, b, n in f["lost_sent_at_s"][:8])
        )
    d = f["daemon_poses"]
    if f["daemons"]:
        print(
            f"  daemons: {d['received']}/{d['sent_in_window']} poses ({d['delivery_pct']} %), "
            f"scan-to-monitor p50 {d['latency_from_scan_ms']['p50']} ms, "
            f"p99 {d['latency_from_scan_ms']['p99']} ms"
        )
    r = f["router"]
    print(
        f"  router: {r['cpu_pct_of_core']} % of a core, RSS {r['rss_mb_start']} → "
        f"{r['rss_mb_end']} MB; publishers {f['publishers_cpu_pct_of_core']} % of a core; "
        f"other messages {f['monitor_other_messages']}, bad payloads {f['monitor_bad_payloads']}"
    )
    if "zenoh_cli" in f:
        c = f["zenoh_cli"]
        print(
            f"  zenoh CLI: {c['poses_received']} poses ({c['delivery_pct']} %), "
            f"{c['cpu_pct_of_core']} % of a core"
        )
    if "slow_monitor" in f:
        s = f["slow_monitor"]
        print(
            f"  slow monitor ({s['ms_per_sample']} ms/sample): {s['poses_received']} poses "
            f"({s['delivery_pct']} %), latency p50 {s['latency_ms']['p50']} ms, "
            f"p99 {s['latency_ms']['p99']} ms"
        )
    if "router_restart" in f:
        x = f["router_restart"]
        print(
            f"  router killed at {x['at_s']} s, listening again after {x['down_s']} s: "
            f"{x['robots_back']} robots back after median {x['back_after_s']['median']} s "
            f"(max {x['back_after_s']['max']} s); {x['poses_lost']} poses lost "
            f"({x['poses_lost_per_robot']} per robot)"
        )


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="lidarloc bench fleet", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--robots", type=int, default=50, help="robots on the router")
    parser.add_argument("--seconds", type=float, default=20.0, help="the measured window")
    parser.add_argument("--daemons", type=int, default=2, help="of them, real daemons")
    parser.add_argument("--rate-hz", type=float, default=10.0, help="poses per robot per second")
    parser.add_argument(
        "--restart-router-at", type=float, default=None, metavar="S", help="kill and restart it"
    )
    parser.add_argument("--slow-monitor", action="store_true", help="add a monitor that lags")
    parser.add_argument("--slow-ms", type=float, default=20.0, help="its time per sample")
    parser.add_argument("--no-cli", action="store_true", help="without the zenoh CLI")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    # internal: the router and robot processes
    parser.add_argument("--role", choices=("router", "robots"), help=argparse.SUPPRESS)
    parser.add_argument("--endpoint", help=argparse.SUPPRESS)
    parser.add_argument("--names", default="", help=argparse.SUPPRESS)
    parser.add_argument("--start-at-ns", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == "router":
        return router_main(args.endpoint)
    if args.role == "robots":
        names = args.names.split(",")
        return robots_main(args.endpoint, names, args.start_at_ns, args.seconds, args.rate_hz)
    if args.robots < 1 or args.seconds <= 0 or args.daemons < 0 or not 0 < args.rate_hz <= 100:
        parser.error("need --robots ≥ 1, --seconds > 0, --daemons ≥ 0, 0 < --rate-hz ≤ 100")
    if args.restart_router_at is not None and not 0 < args.restart_router_at < args.seconds:
        parser.error("--restart-router-at must be inside the window (0 < S < --seconds)")
    figures = run_fleet(
        args.robots,
        args.seconds,
        daemons=args.daemons,
        rate_hz=args.rate_hz,
        restart_router_at_s=args.restart_router_at,
        slow_monitor=args.slow_monitor,
        slow_ms=args.slow_ms,
        cli=not args.no_cli,
    )
    if args.json:
        print(json.dumps(figures))
    else:
        _print(figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
