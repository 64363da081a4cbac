"""`lidarloc bench daemon`: the whole daemon on a fake device, measured from outside.

For each case (RPLIDAR-like 10 Hz × 360 beams, Hokuyo-like 40 Hz × 1081 beams) this starts a fake
lidar on a pty in this process, the daemon as a subprocess reading it through the real serial
driver, and a Zenoh subscriber on loopback, then prints:

  * latency: from the moment the fake wrote the last byte of a revolution to the pty to the
    arrival of the pose computed from it at the subscriber (median, p99, max);
  * the daemon's CPU share of one core (utime + stime from /proc/PID/stat over the window), and
    that of each of its threads (/proc/PID/task/*/stat, by OS thread name: the reader and the
    worker name theirs, `main` is the process's first thread, the rest are Zenoh's and its
    callbacks');
  * its resident memory (VmRSS from /proc/PID/status, at the end of the window; and VmHWM);
  * drops (scans replaced in the latest-only slot) and the pose error against the simulator's
    truth: the relative motion between the first and the last pose of the window;
  * this machine's cost of idling between scans (`idle_cost`): the estimator's CPU per scan on
    the case's scans in this process, back to back and paced at the scan rate.

`--odometry on` runs each case with the simulated base publishing its wheel odometry at 50 Hz
(from the fake's process, over Zenoh, as `lidarloc sim --odometry` does) and the daemon fusing
it (`[odometry] source = "zenoh"`); `--odometry both` runs each case without and then with it,
so that latency and CPU can be compared in one run. `--scan-hz HZ` (repeatable) sets the
daemon's `[daemon] scan_hz`, its full scans on the `scan` key, which the subscriber also takes:
`--scan-hz 0 --scan-hz 10` runs each case without and then with them.

The fake is instrumented, not changed: it records when each revolution's final chunk is written
(stamped just before the write, so a latency is never negative). The first chunk of each
revolution is split so that its first node (the start flag that closes the previous revolution)
leaves at its own time, as from a real sensor's continuous byte stream rather than after the
fake's 16-node write batching.
"""

from __future__ import annotations

import argparse
import bisect
import contextlib
import itertools
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from daemon.benchmarks.process import (
    DAEMON_UP_S,
    cpu_s,
    dies_with_us,
    free_port,
    memory_mb,
    stop,
    warm_kernels,
)

CASES = {
    "rplidar-10hz": ("rplidar", 10.0, 360),
    "hokuyo-40hz": ("hokuyo", 40.0, 1081),
}


@dataclass
class Result:
    case: str
    odometry: bool
    fused: int
    poses: int
    latency_ms: list[float]
    cpu_share: float
    rss_mb: float
    hwm_mb: float
    dropped: int
    scans: int
    path_m: float
    final_error_m: float
    heading_error_deg: float
    estimator_ms_median: float
    estimator_ms_p99: float
    pipeline_ms_median: float
    pipeline_ms_p99: float
    scan_hz: float = 0.0  # [daemon] scan_hz
    scans_received: int = 0  # `scan` messages at the subscriber in the window
    thread_cpu_share: dict[str, float] = field(default_factory=dict)  # by OS thread name
    # The estimator's CPU per scan on the case's scans in this process, back to back and paced
    # at the scan rate (idle between): what waking costs on this machine (`idle_cost`).
    back_to_back_ms: float = math.nan
    paced_ms: float = math.nan


def main(argv: list[str]) -> int:
    doc = (__doc__ or "").splitlines()[0]
    parser = argparse.ArgumentParser(prog="lidarloc bench daemon", description=doc)
    parser.add_argument("--seconds", type=float, default=20.0, help="measured window per case")
    parser.add_argument("--warmup", type=float, default=4.0, help="seconds before measuring")
    parser.add_argument("--case", choices=sorted(CASES), action="append", help="default: all")
    parser.add_argument("--json", action="store_true", help="print one JSON object per case")
    parser.add_argument(
        "--odometry",
        choices=("off", "on", "both"),
        default="off",
        help="with the simulated base's wheel odometry fused (both: without, then with)",
    )
    parser.add_argument(
        "--scan-hz",
        type=float,
        action="append",
        metavar="HZ",
        help="the daemon's [daemon] scan_hz (full scans published); repeat to compare in one "
        "run, e.g. --scan-hz 0 --scan-hz 10 (default 0)",
    )
    args = parser.parse_args(argv)
    flags = {"off": [False], "on": [True], "both": [False, True]}[args.odometry]
    for case in args.case or list(CASES):
        for odometry in flags:
            for scan_hz in args.scan_hz or [0.0]:
                result = run_case(
                    case, args.seconds, args.warmup, odometry=odometry, scan_hz=scan_hz
                )
                result.back_to_back_ms, result.paced_ms = idle_cost(case)
                print_result(result, as_json=args.json)
    return 0


def idle_cost(case: str, n_scans: int = 120) -> tuple[float, float]:
    """The estimator's median CPU time per scan (ms) on the case's simulated scans, run in this
    process after the daemon has stopped: back to back, then paced at the case's scan rate
    (sleeping until the next scan is due, as the daemon's worker waits for it).

    On a machine whose cores idle between scans (a virtual machine's vCPU handed to another
    guest, a deep C-state) the caches and branch predictors are cold when a scan arrives: the
    same work then costs more CPU. The ratio says how much of `bench daemon`'s CPU is that.
    """
    from estimator.robust import RobustEstimator

    model, rate_hz, beams = CASES[case]
    sim = bench_simulator(model, rate_hz, beams)
    scans = [sim.scan(i).to_scan() for i in range(n_scans)]
    period_s = 1.0 / rate_hz
    medians = []
    for paced in (False, True):
        est = RobustEstimator()
        cpu_ms = []
        due_s = time.monotonic()
        for scan in scans:
            if paced:
                due_s += period_s
                time.sleep(max(due_s - time.monotonic(), 0.0))
            t0 = time.thread_time()
            est.update(scan)
            est.finish()
            cpu_ms.append((time.thread_time() - t0) * 1e3)
        medians.append(statistics.median(cpu_ms[10:]))  # past the first keyframes
    return medians[0], medians[1]


def instrumented_fake(model: str, rate_hz: float, beams: int) -> Any:
    """A fake `model` device recording the epoch ns of each revolution's last byte sent."""
    from drivers.fake.hokuyo import FakeHokuyo
    from drivers.fake.rplidar import FakeRplidar

    base: type[Any] = {"rplidar": FakeRplidar, "hokuyo": FakeHokuyo}[model]

    class Instrumented(base):  # type: ignore[misc]
        def __init__(self, *a: Any, **kw: Any) -> None:
            super().__init__(*a, **kw)
            self.last_byte_ns: dict[int, int] = {}
            # Each revolution's final chunk, in sending order. Matched by content, not identity:
            # the device may join the chunks due at one instant into one write.
            self._marks: deque[tuple[bytes, int]] = deque()

        def render(self, scan: Any) -> list[tuple[float, bytes]]:
            chunks = list(super().render(scan))
            if model == "rplidar" and chunks and len(chunks[0][1]) > 5:
                first_due = float(scan.start_s)
                due, data = chunks[0]
                chunks[0:1] = [(first_due, data[:5]), (due, data[5:])]  # the start node alone
            if chunks:
                due, data = chunks[-1]
                self._marks.append((bytes(data), int(scan.index)))
            return chunks

        def send(self, data: bytes, *, lossless: bool = False, wait_s: float | None = None) -> None:
            # stamped just before the write: a reader on the other core may decode the bytes
            # before a stamp taken after os.write returns, and a negative latency would make
            # the pose-to-revolution matching below pick the wrong revolution
            sent_ns = time.time_ns()
            super().send(data, lossless=lossless, wait_s=wait_s)
            # Marks in order, each after the previous one: two revolutions may end in the same
            # bytes (beams without returns carry only their angle), and must not both match.
            at = 0
            while self._marks and (found := data.find(self._marks[0][0], at)) >= 0:
                mark, index = self._marks.popleft()
                self.last_byte_ns[index] = sent_ns
                at = found + len(mark)

    return Instrumented(bench_simulator(model, rate_hz, beams), history=16)


def bench_simulator(model: str, rate_hz: float, beams: int) -> Any:
    """The benchmark's simulated world and sensor; deterministic, so any process can rebuild
    it to read the truth."""
    import dataclasses

    from drivers.sim import SENSORS, Simulator, default_trajectory, default_warehouse

    sensor = dataclasses.replace(SENSORS[model], rate_hz=rate_hz, n_beams=beams)
    return Simulator(default_warehouse(0), default_trajectory(), sensor, seed=0)


def _serve_fake(
    model: str, rate_hz: float, beams: int, conn: Any, odometry: tuple[str, str] | None = None
) -> None:
    """Child process: serve the instrumented fake; send its path, then last-byte times. With
    `odometry` = (endpoint, key), also publish the simulated base's wheel odometry there."""
    fake = instrumented_fake(model, rate_hz, beams)
    fake.start()
    conn.send(fake.path)
    sent = 0
    session: Any = None
    stop_odometry = None
    if odometry is not None:
        import zenoh

        from daemon.sim_odometry import start_sim_odometry
        from daemon.zenoh_session import loopback_defaults

        endpoint, key = odometry
        cfg = loopback_defaults("peer", connect=[endpoint])
        cfg["connect"] |= {"timeout_ms": -1, "exit_on_failure": False}  # the daemon comes later
        session = zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))
        stop_odometry = start_sim_odometry(session, fake, key)
    try:
        while not conn.poll(0.2):
            items = sorted(fake.last_byte_ns.items())
            conn.send(items[sent:])
            sent = len(items)
    finally:
        if stop_odometry is not None:
            stop_odometry()
        if session is not None:
            session.close()
        fake.stop()
        conn.send(sorted(fake.last_byte_ns.items())[sent:])
        conn.close()


class FakeProcess:
    """The fake device in its own process, so that neither the daemon nor this process's
    subscriber shares an interpreter lock with it (its rendering would delay both)."""

    def __init__(
        self, model: str, rate_hz: float, beams: int, odometry: tuple[str, str] | None = None
    ) -> None:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_serve_fake, args=(model, rate_hz, beams, child, odometry), daemon=True
        )
        self._proc.start()
        if not self._conn.poll(30.0):
            raise RuntimeError("the fake device did not start")
        self.path: str = self._conn.recv()
        self.last_byte_ns: dict[int, int] = {}

    def collect(self) -> None:
        try:
            while self._conn.poll(0):
                self.last_byte_ns.update(self._conn.recv())
        except (EOFError, OSError):
            pass  # the child has finished and closed its end

    def stop(self) -> None:
        self.collect()
        with contextlib.suppress(OSError):
            self._conn.send("stop")
        deadline = time.monotonic() + 10.0
        while self._proc.is_alive() and time.monotonic() < deadline:
            self.collect()
            time.sleep(0.05)
        self.collect()
        self._proc.join(1.0)


def run_case(
    case: str, seconds: float, warmup: float, *, odometry: bool = False, scan_hz: float = 0.0
) -> Result:
    import zenoh

    from daemon.zenoh_session import loopback_defaults
    from estimator.types import Pose2
    from protocol import Codec, Pose, Status, robot_keys
    from protocol.messages import Scan

    model, rate_hz, beams = CASES[case]
    keys = robot_keys("bench")
    codec = Codec()
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    fake = FakeProcess(model, rate_hz, beams, (endpoint, keys.base_odom) if odometry else None)
    warm_kernels()
    with tempfile.TemporaryDirectory(prefix="lidarloc-bench-") as tmp:
        config = Path(tmp, "bench.toml")
        config.write_text(
            f'[robot]\nid = "bench"\n[lidar]\nmodel = "{model}"\nport = "{fake.path}"\nbaud = 0\n'
            f'[zenoh]\nlisten = ["{endpoint}"]\n[log]\nlevel = "warning"\nformat = "json"\n'
            f'[odometry]\nsource = "{"zenoh" if odometry else "none"}"\n'
            f"[daemon]\nscan_hz = {scan_hz}\n"
        )
        log = Path(tmp, "daemon.log").open("wb")  # noqa: SIM115 (closed in the finally below)
        proc = subprocess.Popen(
            dies_with_us([sys.executable, "-m", "daemon", "run", "--config", str(config)]),
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        arrivals: list[tuple[int, Pose]] = []
        statuses: list[Status] = []
        scan_arrivals: list[int] = []
        lock = threading.Lock()

        def on_sample(sample: zenoh.Sample) -> None:
            now_ns = time.time_ns()
            message = codec.decode(sample.payload.to_bytes(), str(sample.encoding))
            with lock:
                if isinstance(message, Pose):
                    arrivals.append((now_ns, message))
                elif isinstance(message, Status):
                    statuses.append(message)
                elif isinstance(message, Scan):
                    scan_arrivals.append(now_ns)

        session = None
        try:
            cfg = json.dumps(loopback_defaults("client", connect=[endpoint]))
            deadline = time.monotonic() + DAEMON_UP_S
            while session is None:
                try:
                    session = zenoh.open(zenoh.Config.from_json5(cfg))
                except zenoh.ZError:
                    if time.monotonic() > deadline or proc.poll() is not None:
                        raise RuntimeError("the daemon did not come up") from None
                    time.sleep(0.1)
            sub = session.declare_subscriber(keys.all, on_sample)
            while not arrivals and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(warmup)
            with lock:
                start_index = len(arrivals)
                status0 = statuses[-1] if statuses else None
                scans_index = len(scan_arrivals)
            threads0 = thread_cpu_s(proc.pid)
            cpu0, wall0 = cpu_s(proc.pid), time.monotonic()
            time.sleep(seconds)
            cpu1, wall1 = cpu_s(proc.pid), time.monotonic()
            threads1 = thread_cpu_s(proc.pid)
            rss_mb, hwm_mb = memory_mb(proc.pid)
            time.sleep(1.2)  # one more status
            with lock:
                window = arrivals[start_index:]
                status1 = statuses[-1] if statuses else None
                scans_received = len(scan_arrivals) - scans_index
            sub.undeclare()  # type: ignore[no-untyped-call]
        finally:
            if session is not None:
                session.close()  # type: ignore[no-untyped-call]
            stop(proc)
            log.close()
            fake.stop()

    # Match each pose to its revolution: the driver's scan_seq and the simulator's index differ
    # by a constant (revolutions streamed before the driver's first complete one). Causality
    # fixes it: with the right offset no pose arrives before its revolution's last byte, with
    # one more some do, with one less every latency grows by a whole period. So the offset is
    # the largest one under which (nearly) every pose arrives after its last byte.
    last_bytes = sorted((t, i) for i, t in fake.last_byte_ns.items())
    last_times = [t for t, _ in last_bytes]

    def completed_before(t_ns: int) -> int | None:
        i = bisect.bisect_right(last_times, t_ns) - 1
        return last_bytes[i][1] if i >= 0 else None

    guesses = [k - p.scan_seq for t, p in window if (k := completed_before(t)) is not None]
    offset = 0
    if guesses:
        guess = statistics.mode(guesses)
        for candidate in range(guess + 3, guess - 4, -1):
            lat = [
                t - fake.last_byte_ns[p.scan_seq + candidate]
                for t, p in window
                if p.scan_seq + candidate in fake.last_byte_ns
            ]
            if lat and sum(1 for x in lat if x < 0) <= 0.01 * len(lat):
                offset = candidate
                break
    sim = bench_simulator(model, rate_hz, beams)
    latencies_ms: list[float] = []
    matched: list[tuple[Pose, float]] = []
    for arrival_ns, pose in window:
        index = pose.scan_seq + offset
        last_ns = fake.last_byte_ns.get(index)
        if last_ns is None:
            continue
        latencies_ms.append((arrival_ns - last_ns) / 1e6)
        if not pose.discontinuity:
            matched.append((pose, sim.start_s(index)))

    path_m = final_m = heading_deg = math.nan
    if len(matched) >= 2:
        truth = [sim.truth_robot_pose(start_s) for _, start_s in matched]
        path_m = sum(
            math.dist((a.x_m, a.y_m), (b.x_m, b.y_m)) for a, b in itertools.pairwise(truth)
        )
        rel_truth = truth[0].between(truth[-1])
        p0, p1 = matched[0][0], matched[-1][0]
        rel_est = Pose2(p0.x, p0.y, p0.theta).between(Pose2(p1.x, p1.y, p1.theta))
        final_m = math.dist((rel_truth.x_m, rel_truth.y_m), (rel_est.x_m, rel_est.y_m))
        heading_deg = math.degrees(
            abs(math.remainder(rel_truth.theta_rad - rel_est.theta_rad, math.tau))
        )
    dropped = scans = fused = 0
    est_ms = est_p99_ms = pipe_ms = pipe_p99_ms = math.nan
    if status0 is not None and status1 is not None:
        dropped = status1.counters.dropped - status0.counters.dropped
        scans = status1.counters.scans - status0.counters.scans
        fused = status1.odometry.fused - status0.odometry.fused
        est_ms, est_p99_ms = status1.estimator_ms_median, status1.estimator_ms_p99
        pipe_ms, pipe_p99_ms = status1.pipeline_ms_median, status1.pipeline_ms_p99
    return Result(
        case,
        odometry,
        fused,
        len(window),
        latencies_ms,
        (cpu1 - cpu0) / (wall1 - wall0),
        rss_mb,
        hwm_mb,
        dropped,
        scans,
        path_m,
        final_m,
        heading_deg,
        est_ms,
        est_p99_ms,
        pipe_ms,
        pipe_p99_ms,
        scan_hz,
        scans_received,
        thread_shares(threads0, threads1, wall1 - wall0),
    )


def thread_cpu_s(pid: int) -> dict[int, tuple[str, float]]:
    """Each thread of process `pid`: its id → (name, user + system CPU seconds). The name is
    the OS one (/proc's comm), `main` for the process's first thread."""
    tick_s = 1.0 / os.sysconf("SC_CLK_TCK")
    threads: dict[int, tuple[str, float]] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            stat = (task / "stat").read_text()
        except OSError:
            continue  # it ended meanwhile
        comm = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat.rsplit(")", 1)[1].split()
        tid = int(task.name)
        used_s = (int(fields[11]) + int(fields[12])) * tick_s
        threads[tid] = ("main" if tid == pid else comm, used_s)
    return threads


def thread_shares(
    before: dict[int, tuple[str, float]], after: dict[int, tuple[str, float]], wall_s: float
) -> dict[str, float]:
    """The share of one core each thread name used between two `thread_cpu_s` readings,
    threads of one name summed (a thread started meanwhile counts from 0), largest first."""
    shares: dict[str, float] = {}
    for tid, (name, cpu1_s) in after.items():
        cpu0_s = before[tid][1] if tid in before else 0.0
        shares[name] = shares.get(name, 0.0) + (cpu1_s - cpu0_s) / wall_s
    return dict(sorted(shares.items(), key=lambda item: -item[1]))


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def _minus(a_ms: float, b_ms: float) -> float | None:
    value = a_ms - b_ms
    return round(value, 3) if math.isfinite(value) else None


def print_result(r: Result, *, as_json: bool) -> None:
    figures = {
        "case": r.case,
        "odometry": r.odometry,
        "scan_hz": r.scan_hz,
        "scans_received": r.scans_received,
        "fused": r.fused,
        "poses": r.poses,
        "latency_ms": {
            "n": len(r.latency_ms),
            "median": round(statistics.median(r.latency_ms), 3) if r.latency_ms else None,
            "p99": round(_percentile(r.latency_ms, 0.99), 3),
            "max": round(max(r.latency_ms), 3) if r.latency_ms else None,
        },
        "cpu_percent_of_one_core": round(100.0 * r.cpu_share, 1),
        "thread_cpu_percent": {k: round(100.0 * v, 1) for k, v in r.thread_cpu_share.items()},
        "rss_mb": round(r.rss_mb, 1),
        "peak_rss_mb": round(r.hwm_mb, 1),
        "scans": r.scans,
        "dropped": r.dropped,
        "estimator_ms_median": r.estimator_ms_median,
        "estimator_ms_p99": r.estimator_ms_p99,
        # what the daemon's own path (driver, hand-over, messages, Zenoh) adds to the estimator
        "latency_minus_estimator_ms": {
            "median": _minus(
                statistics.median(r.latency_ms) if r.latency_ms else math.nan, r.estimator_ms_median
            ),
            "p99": _minus(_percentile(r.latency_ms, 0.99), r.estimator_ms_p99),
        },
        "pipeline_ms": {"median": r.pipeline_ms_median, "p99": r.pipeline_ms_p99},
        "truth_path_m": round(r.path_m, 3),
        "final_error_m": round(r.final_error_m, 3),
        "final_error_percent_of_path": round(100.0 * r.final_error_m / r.path_m, 1)
        if r.path_m and r.path_m > 0
        else None,
        "heading_error_deg": round(r.heading_error_deg, 2),
        "estimator_cpu_ms": {
            "back_to_back": round(r.back_to_back_ms, 3),
            "paced": round(r.paced_ms, 3),
        },
    }
    if as_json:
        print(json.dumps(figures), flush=True)
        return
    lat = figures["latency_ms"]
    assert isinstance(lat, dict)
    with_odometry = f", wheel odometry fused in {r.fused} scans" if r.odometry else ""
    with_scans = f", scan_hz {r.scan_hz:g}: {r.scans_received} scans received" if r.scan_hz else ""
    print(
        f"== {r.case}{' + odometry' if r.odometry else ''}: {r.poses} poses"
        f"{with_odometry}{with_scans}"
    )
    print(
        f"  latency last byte → pose at subscriber: median {lat['median']} ms, "
        f"p99 {lat['p99']} ms, max {lat['max']} ms (n={lat['n']})"
    )
    print(
        f"  daemon CPU {figures['cpu_percent_of_one_core']} % of one core, "
        f"RSS {figures['rss_mb']} MB (peak {figures['peak_rss_mb']} MB)"
    )
    threads = figures["thread_cpu_percent"]
    assert isinstance(threads, dict)
    shown = ", ".join(f"{name} {share}" for name, share in threads.items() if share >= 0.1)
    print(f"  per thread, % of one core: {shown or '-'}")
    print(
        f"  inside the daemon (scan handed over → pose sent): median {r.pipeline_ms_median} ms, "
        f"p99 {r.pipeline_ms_p99} ms; estimator alone: median {r.estimator_ms_median} ms"
    )
    outside = figures["latency_minus_estimator_ms"]
    assert isinstance(outside, dict)
    print(
        f"  the daemon's own path (latency minus estimator time): median − estimator median "
        f"{outside['median']} ms, p99 − estimator p99 {outside['p99']} ms "
        f"(estimator p99 {r.estimator_ms_p99} ms)"
    )
    print(f"  scans {r.scans}, dropped by the latest-only slot {r.dropped}")
    print(
        f"  this machine's cost of idling between scans: the estimator's CPU per scan on these "
        f"scans in one process, back to back {r.back_to_back_ms:.3f} ms, paced at the scan rate "
        f"{r.paced_ms:.3f} ms ({r.paced_ms / r.back_to_back_ms:.1f}×)"
    )
    print(
        f"  pose error vs truth over {figures['truth_path_m']} m of path: "
        f"{figures['final_error_m']} m ({figures['final_error_percent_of_path']} %), "
        f"heading {figures['heading_error_deg']}°",
        flush=True,
    )
