"""The command line in a child process, as a user runs it."""

import subprocess
import sys


def run_cli(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    """``drake-dock ARGS`` (``python -m drake_dock.cli``); its exit code and text output."""
    return subprocess.run(
        [sys.executable, "-m", "drake_dock.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
