"""Child processes that end with their parent (Linux's PR_SET_PDEATHSIG).

A campaign's episode processes, and the X server started for rendering, would otherwise outlive
a parent that was killed (SIGTERM, SIGKILL): an orphaned episode runs to its end, minutes of
both cores for nothing.
"""

from __future__ import annotations

import ctypes
import signal

PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Ask the kernel to send this process SIGTERM when its parent dies (no-op off Linux). For
    ``preexec_fn`` of a subprocess or the initializer of a process pool."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:  # not Linux: the child outlives its parent
        pass
