"""`lidarloc ARGS` run in the test's own process: the CLI's `main` with stdout and stderr
captured, as a `CompletedProcess`.

The same exit codes and lines as the command, without a Python start and a kernel load per
run (1–2 s of CPU each: most of what the command tests cost). Tests that are about the process
itself (signals, a terminal, the entry point, no traceback on the way out) start the real one.
"""

from __future__ import annotations

import contextlib
import io
import subprocess


def cli_in_process(*args: str) -> subprocess.CompletedProcess[str]:
    """(exit code, stdout, stderr) of `lidarloc ARGS`; argparse's exit (usage) is a code too."""
    from daemon.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    return subprocess.CompletedProcess(["lidarloc", *args], code, out.getvalue(), err.getvalue())
