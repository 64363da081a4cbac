"""Names the daemon's threads for the operating system too, not only for Python.

Python 3.11 names a thread for itself only: `top -H`, `ps -L`, py-spy and /proc show each of the
daemon's threads as the process's name. With the OS name set (the thread's `comm`, at most 15
bytes), the reader's and the worker's CPU can be told apart from outside (`lidarloc bench daemon`
prints it per thread). It is set by prctl(PR_SET_NAME), a system call the unit's filter allows
(@process), rather than by writing /proc/thread-self/comm, which the unit's sandbox keeps out of
the paths the daemon writes.
"""

from __future__ import annotations

import ctypes
import sys
import threading

COMM_BYTES = 15  # the kernel keeps this much of a thread's name
PR_SET_NAME = 15  # <linux/prctl.h>


def name_os_thread(name: str | None = None) -> None:
    """Give the calling thread `name` (default: its Python name) as its OS name; best effort
    (elsewhere than on Linux, or where the call is refused, the thread keeps its old name)."""
    if not sys.platform.startswith("linux"):
        return
    text = (name or threading.current_thread().name).encode("utf-8", "replace")[:COMM_BYTES]
    try:
        # the process's own symbols, libc's among them (no library search: find_library runs
        # ldconfig or a compiler)
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_NAME, ctypes.c_char_p(text), 0, 0, 0)
    except (OSError, AttributeError):
        pass  # no libc to be found: the name is only a convenience
