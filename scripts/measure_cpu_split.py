"""CPU time of a command on the machine's cores: each of its processes and their busiest threads.

Runs the command (by default a whole ``drake-dock dock`` of diagrams/sim.yaml), samples
``/proc`` every ``--interval`` seconds for the CPU time (user + system) of the command and of
every process it starts, and of their threads (Mesa's llvmpipe renders in threads of the loop's
process; the perception workers are processes of their own), and prints them, busiest first,
with the wall time. On a 2-core machine the loop's real-time factor is bounded by both its main
thread's share and the sum over all of them: the split shows which bound is near.

    python scripts/measure_cpu_split.py
    python scripts/measure_cpu_split.py -- drake-dock dock --scenario diagrams/envelope.yaml

A process's time is its last sample (a process that ends between two samples loses at most one
interval); Linux only.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TICKS_PER_S = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _stat_cpu_s(stat_text: str) -> tuple[str, float]:
    """(name, user + system CPU seconds) of a /proc/.../stat line."""
    name = stat_text.split("(", 1)[1].rsplit(")", 1)[0]
    fields = stat_text.rsplit(")", 1)[1].split()
    return name, (int(fields[11]) + int(fields[12])) / TICKS_PER_S


def descendants(pid: int) -> list[int]:
    """``pid`` and every process below it."""
    found = [pid]
    try:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return found
    for child in children:
        found += descendants(int(child))
    return found


def sample(pid: int) -> tuple[str, float, dict[str, float]] | None:
    """(command line, CPU seconds, {thread: CPU seconds}) of a process, or None if it is gone."""
    try:
        command = Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " ").strip()
        _, total = _stat_cpu_s(Path(f"/proc/{pid}/stat").read_text())
        threads = {}
        for tid in os.listdir(f"/proc/{pid}/task"):
            name, seconds = _stat_cpu_s(Path(f"/proc/{pid}/task/{tid}/stat").read_text())
            threads[f"{name} ({tid})"] = seconds
    except (OSError, IndexError, ValueError):
        return None
    return command, total, threads


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--interval", type=float, default=0.5, help="sampling period [s]")
    parser.add_argument("--min-thread-s", type=float, default=0.3, help="threads shown from [s]")
    parser.add_argument("command", nargs="*", help="the command (after --); default: a dock")
    args = parser.parse_args(argv)
    if not Path("/proc/self/stat").exists():
        print("error: needs Linux's /proc", file=sys.stderr)
        return 2
    out_dir = None
    command = args.command
    if not command:
        out_dir = tempfile.mkdtemp(prefix="cpu_split_")
        dock = shutil.which("drake-dock") or str(Path(sys.executable).with_name("drake-dock"))
        command = [dock, "dock", "--scenario", "diagrams/sim.yaml", "--out", out_dir]
    try:
        process = subprocess.Popen(command)
    except OSError as error:
        print(f"error: cannot run {command[0]}: {error}", file=sys.stderr)
        return 2
    start = time.perf_counter()
    last: dict[int, tuple[str, float, dict[str, float]]] = {}
    while process.poll() is None:
        for pid in descendants(process.pid):
            taken = sample(pid)
            if taken is not None:
                last[pid] = taken
        time.sleep(args.interval)
    wall = time.perf_counter() - start
    total = sum(cpu for _, cpu, _ in last.values())
    cores = os.cpu_count()
    print(f"\nwall {wall:.1f} s, CPU {total:.1f} s over {len(last)} processes ({cores} cores)")
    for pid, (cmd, cpu, threads) in sorted(last.items(), key=lambda kv: -kv[1][1]):
        if cpu < 0.05:
            continue
        print(f"{cpu:7.1f} s  pid {pid}: {cmd[-90:]}")
        for name, seconds in sorted(threads.items(), key=lambda kv: -kv[1]):
            if seconds >= args.min_thread_s and len(threads) > 1:
                print(f"{seconds:15.1f} s  thread {name}")
    if out_dir:
        shutil.rmtree(out_dir, ignore_errors=True)
    return process.returncode


if __name__ == "__main__":
    raise SystemExit(main())
