"""The `lidarloc` command line: one subcommand per module, each with `add_arguments` and `run`.

Exit codes: 0 success, 2 usage error (argparse), 78 bad configuration (EX_CONFIG), 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# The one exit code for a bad configuration or input file (sysexits.h EX_CONFIG): every
# command returns it, from here.
EX_CONFIG = 78

# subcommand -> (module, one-line help). Only the chosen command's module is imported (its
# arguments too), so `lidarloc eval` does not pay for Zenoh nor `lidarloc sim` for the estimator.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("daemon.run", "run the localisation daemon (default: on the embedded simulated lidar)"),
    "eval": ("daemon.eval", "score the estimator on a recorded CARMEN log with its relations"),
    "echo": ("daemon.echo", "subscribe to lidarloc keys and print decoded messages"),
    "sim": ("daemon.sim", "serve a simulated lidar on a pty; prints the device path first"),
    "bench": ("daemon.bench", "benchmarks that print figures (estimator, decoders, daemon, soak)"),
    "map": ("daemon.map_cmd", "build a map offline from a recorded log (map build LOG)"),
    "plot": ("daemon.plot", "PNG pictures: a scan (lines, corners, matches), a trajectory, a map"),
    "record": ("daemon.record_cmd", "record a live daemon into an MCAP file that Foxglove opens"),
    "monitor": ("daemon.monitor.command", "a live fleet view in the browser, served on loopback"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; `command`'s module adds its own arguments (all of them when None)."""
    parser = argparse.ArgumentParser(
        prog="lidarloc", description="Lidar localisation daemon for warehouse robots."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        cmd = sub.add_parser(name, help=help_text, description=help_text)
        if command is None or name == command:
            importlib.import_module(module).add_arguments(cmd)
    return parser


def version() -> str:
    """The installed lidarloc version (what `--version` prints and status reports)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as distribution_version

    try:
        return distribution_version("lidarloc")
    except PackageNotFoundError:
        return "0+unknown"


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    chosen = next((a for a in argv if not a.startswith("-")), "")
    args = build_parser(chosen if chosen in COMMANDS else "").parse_args(argv)
    try:
        module = importlib.import_module(COMMANDS[args.command][0])
        return int(module.run(args))
    except KeyboardInterrupt:
        return 130
    except RuntimeError as exc:
        # A bad LIDARLOC_KERNELS is a configuration error, raised where the estimator is first
        # imported (estimator.kernels.KernelsError; not imported here: it would load numba).
        if type(exc).__name__ != "KernelsError":
            raise
        print(f"lidarloc: {exc}", file=sys.stderr)
        return EX_CONFIG


if __name__ == "__main__":
    sys.exit(main())
