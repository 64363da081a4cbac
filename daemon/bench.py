"""`lidarloc bench NAME [ARGS...]`: benchmarks that print figures (not timed tests).

Each entry names a `module:function` taking the remaining arguments and returning an exit code;
modules are imported only when their benchmark runs.
"""

from __future__ import annotations

import argparse
import importlib

BENCHMARKS: dict[str, str] = {
    "world": "world_bench:main",
    "estimator": "estimator_bench:main",
    "decode": "decode_bench:main",
    "daemon": "daemon_bench:main",
    "soak": "soak_bench:main",
    "fuzz": "fuzz_bench:main",
    "fleet": "fleet_bench:main",
    "tracking": "tracking_bench:main",
    "localise": "localise_bench:main",
    "startup": "startup_bench:main",
    "scan-message": "scan_message_bench:main",
    "reference": "reference_bench:main",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=sorted(BENCHMARKS), help="which benchmark to run")
    parser.add_argument("args", nargs=argparse.REMAINDER, help="options of that benchmark")


def run(args: argparse.Namespace) -> int:
    module_name, func_name = BENCHMARKS[args.name].split(":")
    module = importlib.import_module(f"daemon.benchmarks.{module_name}")
    return int(getattr(module, func_name)(list(args.args)))
