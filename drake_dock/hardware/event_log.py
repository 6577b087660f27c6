"""LCM event logs (lcm-logger format, ``lcm.EventLog``) of what a hardware run received and sent.

LCM traffic is logged under its own channel names; MAVLink datagrams go into the same log as raw
bytes on the channels ``MAVLINK_RX`` and ``MAVLINK_TX``, so one file holds the whole run and
``lcm-logplayer`` / ``lcm-spy`` read it. Event times are wall-clock microseconds at receipt or
send, as lcm-logger writes them.
"""

import threading
import time
from datetime import UTC, datetime
from pathlib import Path

import lcm

MAVLINK_RX_CHANNEL = "MAVLINK_RX"
MAVLINK_TX_CHANNEL = "MAVLINK_TX"


def wall_time_us() -> int:
    """Wall-clock time [microseconds since the Unix epoch]."""
    return time.time_ns() // 1000


def resolve_log_path(log_path: str) -> Path | None:
    """The file to write: None for "", a time-stamped name inside a directory ending in '/'."""
    if not log_path:
        return None
    path = Path(log_path)
    if log_path.endswith("/") or path.is_dir():
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
        path = path / f"drake_dock_{stamp}.lcmlog"
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


class HardwareLog:
    """Thread-safe writer of one LCM event log; counts events per channel."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._log = lcm.EventLog(str(self.path), "w", overwrite=True)
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}
        self._closed = False

    def write(self, channel: str, data: bytes, utime: int | None = None) -> None:
        with self._lock:
            if self._closed:
                return
            self._log.write_event(wall_time_us() if utime is None else utime, channel, data)
            self.counts[channel] = self.counts.get(channel, 0) + 1

    def close(self) -> None:
        with self._lock:
            if not self._closed:
                self._log.close()
                self._closed = True


class NullLog:
    """The log of a run that keeps none."""

    path = None
    counts: dict[str, int] = {}

    def write(self, channel: str, data: bytes, utime: int | None = None) -> None:
        pass

    def close(self) -> None:
        pass


def open_log(log_path: str):
    """HardwareLog at :func:`resolve_log_path` of ``log_path``, or a NullLog for ""."""
    path = resolve_log_path(log_path)
    return NullLog() if path is None else HardwareLog(path)


def read_events(path: str | Path):
    """Yield (utime, channel, data) of every event of a log, in file order."""
    log = lcm.EventLog(str(path), "r")
    try:
        for event in log:
            yield event.timestamp, event.channel, event.data
    finally:
        log.close()
