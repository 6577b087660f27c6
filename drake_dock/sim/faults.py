"""One episode's faults: the scenario's ``faults:`` list (drake_dock.config.faults) with every
range drawn, and the questions the systems that apply them ask (is a fault of mine on now?).

Drawn from the scenario's seed with a stream of their own (``default_rng([seed, 12289, i])`` for
entry i), so adding a fault changes no other draw of the world; ``drake-dock dock`` takes the
ranges' midpoints (``world_draw: midpoint``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_dock.config.faults import (
    DRAWN_INDEX,
    FAULT_KINDS,
    N_FIDUCIALS,
    N_THRUSTERS,
    FaultConfig,
)

FAULT_STREAM = 12289


@dataclass(frozen=True)
class DrawnFault:
    """A fault of one episode: its window [start_s, end_s) and its drawn parameters."""

    kind: str
    start_s: float
    end_s: float
    index: int = 0
    count: int = 0
    scale: float = 1.0
    flicker_hz: float = 0.0
    fraction: float = 0.0
    # (dx [m], dy [m], dyaw [rad]): odometry_jump in the map, station_bump in the station frame,
    # estimate_offset in the estimated station frame.
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mode: str = ""
    extra_s: float = 0.0
    # Seed of what the fault draws as it runs (distractor positions, dropped depth pixels).
    seed: int = 0

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s


def _pick(bounds, rng: np.random.Generator | None) -> float:
    """A draw from the range ``bounds`` (its midpoint without ``rng``; an open end stays open)."""
    lo, hi = float(bounds[0]), float(bounds[-1])
    if lo == hi or not math.isfinite(hi):
        return hi
    return 0.5 * (lo + hi) if rng is None else float(rng.uniform(lo, hi))


def draw_fault(config: FaultConfig, seed: int, entry: int, random: bool) -> DrawnFault | None:
    """Entry ``entry`` of the scenario's faults drawn for the episode of ``seed`` (``random``:
    from its ranges; else at their midpoints); None when it does not happen (probability)."""
    rng = np.random.default_rng([int(seed), FAULT_STREAM, entry]) if random else None
    if rng is not None and rng.uniform() >= config.probability:
        return None
    if rng is None and config.probability <= 0:
        return None
    start = _pick(config.start_s, rng)
    duration = _pick(config.duration_s, rng)
    index = config.index
    if index == DRAWN_INDEX:
        n = N_THRUSTERS if config.kind == "thruster_failure" else N_FIDUCIALS
        index = int(rng.integers(0, n)) if rng is not None else 0
    params = FAULT_KINDS[config.kind]
    offset = (0.0, 0.0, 0.0)
    if "dx_m" in params:
        offset = (
            _pick(config.dx_m, rng),
            _pick(config.dy_m, rng),
            math.radians(_pick(config.dyaw_deg, rng)),
        )
    return DrawnFault(
        kind=config.kind,
        start_s=start,
        end_s=start + duration,
        index=index,
        count=config.count if "count" in params else 0,
        scale=_pick(config.scale, rng) if "scale" in params else 1.0,
        flicker_hz=config.flicker_hz,
        fraction=_pick(config.fraction, rng) if "fraction" in params else 0.0,
        offset=offset,
        mode=config.mode if "mode" in params else "",
        extra_s=1e-3 * _pick(config.extra_ms, rng) if "extra_ms" in params else 0.0,
        seed=int(np.random.default_rng([int(seed), FAULT_STREAM, entry, 1]).integers(2**31)),
    )


def draw_faults(faults: list[FaultConfig], seed: int, random: bool) -> tuple[DrawnFault, ...]:
    """The episode's faults (those that happen), in the scenario's order."""
    drawn = (draw_fault(config, seed, i, random) for i, config in enumerate(faults))
    return tuple(fault for fault in drawn if fault is not None)


def of_kind(faults, *kinds: str) -> tuple[DrawnFault, ...]:
    """The faults of these kinds."""
    return tuple(fault for fault in faults if fault.kind in kinds)


def active(faults, kind: str, t: float) -> tuple[DrawnFault, ...]:
    """The faults of ``kind`` on at time ``t``."""
    return tuple(fault for fault in faults if fault.kind == kind and fault.active(t))


def compose_planar(base_xy_yaw, offset_xy_yaw) -> tuple[float, float, float]:
    """The pose ``offset`` (dx, dy, dyaw, in ``base``'s frame) applied to ``base`` (x, y, yaw)."""
    x, y, yaw = (float(v) for v in base_xy_yaw)
    dx, dy, dyaw = offset_xy_yaw
    c, s = math.cos(yaw), math.sin(yaw)
    return (x + c * dx - s * dy, y + s * dx + c * dy, yaw + dyaw)


def station_at(faults, station_xy_yaw, t: float) -> tuple[float, float, float]:
    """Where the station is at time ``t``: its scenario pose moved by every station_bump that
    has happened (a bump is a move that stays; its duration does not matter)."""
    pose = tuple(float(v) for v in station_xy_yaw)
    for fault in of_kind(faults, "station_bump"):
        if t >= fault.start_s:
            pose = compose_planar(pose, fault.offset)
    return pose
