"""`lidarloc bench world`: how fast the world simulator renders scans, per sensor model.

Prints, for each sensor in the default warehouse along the default trajectory: the wall time
per `Simulator.scan` (median and p99 over scans spread along the loop) and its CPU time, how
many times faster than the sensor's real scan period the median wall time is, and the peak
memory a scan allocates.
"""

from __future__ import annotations

import argparse
import json
import time
import tracemalloc


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="lidarloc bench world", description=__doc__)
    parser.add_argument("--scans", type=int, default=400, help="scans per sensor (default 400)")
    parser.add_argument("--model", action="append", help="sensor model(s); default: all")
    parser.add_argument("--no-people", action="store_true", help="leave the people out")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)

    import numpy as np

    from drivers.sim import SENSORS, Simulator, default_trajectory, default_warehouse

    world = default_warehouse()
    trajectory = default_trajectory()
    models = args.model or list(SENSORS)
    unknown = sorted(set(models) - set(SENSORS))
    if unknown:
        parser.error(f"unknown model(s) {unknown}; choose from {sorted(SENSORS)}")
    results: dict[str, dict[str, float]] = {}
    for name in models:
        sensor = SENSORS[name]
        sim = Simulator(world, trajectory, sensor, people=not args.no_people)
        # Spread the scans over one loop so that open areas and aisles both count.
        n_loop = int(trajectory.loop_s * sensor.rate_hz)
        indices = np.linspace(0, n_loop, args.scans, endpoint=False).astype(int)
        sim.scan(int(indices[0]))  # warm-up: first-call allocations
        times_s = np.empty(len(indices))
        cpu_s = np.empty(len(indices))
        for k, index in enumerate(indices):
            t0, c0 = time.perf_counter(), time.thread_time()
            sim.scan(int(index))
            times_s[k] = time.perf_counter() - t0
            cpu_s[k] = time.thread_time() - c0
        tracemalloc.start()
        sim.scan(int(indices[len(indices) // 2]))
        _, peak_bytes = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        median_ms = float(np.median(times_s) * 1e3)
        results[name] = {
            "beams": sensor.n_beams,
            "rate_hz": sensor.rate_hz,
            "segments": len(world.segments),
            "scan_ms_median": round(median_ms, 3),
            "scan_ms_p99": round(float(np.percentile(times_s, 99) * 1e3), 3),
            # CPU time of the rendering thread: what the figure is on a machine shared with
            # other work, where wall time also counts waiting for a core.
            "cpu_ms_median": round(float(np.median(cpu_s) * 1e3), 3),
            "x_real_time": round(1e3 / sensor.rate_hz / median_ms, 1),
            "peak_alloc_kb": round(peak_bytes / 1024, 1),
        }
    if args.json:
        print(json.dumps({"bench": "world", "scans": args.scans, "models": results}))
        return 0
    print(
        f"world: {len(world.segments)} segments, {len(world.movers)} people, "
        f"{args.scans} scans per model along the default loop"
    )
    print(
        f"{'model':8} {'beams':>6} {'Hz':>5} {'median ms':>10} {'p99 ms':>8} "
        f"{'CPU ms':>7} {'× real time':>12} {'peak kB':>8}"
    )
    for name, r in results.items():
        print(
            f"{name:8} {r['beams']:>6} {r['rate_hz']:>5g} {r['scan_ms_median']:>10.3f} "
            f"{r['scan_ms_p99']:>8.3f} {r['cpu_ms_median']:>7.3f} {r['x_real_time']:>12.1f} "
            f"{r['peak_alloc_kb']:>8.1f}"
        )
    return 0
