"""Faults as scenario data: the ``faults:`` list (issue 15), one :class:`FaultConfig` per entry.

Each entry names a ``kind``, when it starts and how long it lasts, and the parameters of its kind
(the others keep their defaults). Every fault is applied by the system that owns the faulty
signal (:data:`FAULT_OWNERS`), never by editing the autonomy's inputs after the fact. Numeric
parameters are ranges ``[lo, hi]`` (or ``[value]``) drawn per episode in campaigns and taken at
their midpoint by ``drake-dock dock``, like the other sections of the real world
(:mod:`drake_dock.config.world`); :func:`drake_dock.sim.world.draw_faults` draws them.
"""

import math
from dataclasses import dataclass, field, fields


def _range(lo: float, hi: float | None = None):
    return field(default_factory=lambda: [lo, lo if hi is None else hi])


# kind -> its parameters (besides kind, start_s, duration_s, probability).
FAULT_KINDS = {
    "occlude_fiducial": ("index",),
    "distractor_blobs": ("count",),
    "lighting": ("scale", "flicker_hz"),
    "depth_dropout": ("fraction",),
    "camera_freeze": (),
    "camera_blackout": (),
    "odometry_dropout": (),
    "odometry_jump": ("dx_m", "dy_m", "dyaw_deg"),
    "thruster_failure": ("index", "mode"),
    "station_bump": ("dx_m", "dy_m", "dyaw_deg"),
    "solver_stall": ("extra_ms",),
    "goicp_flip": (),
    "estimate_offset": ("dx_m", "dy_m", "dyaw_deg"),
}
# kind -> the system that applies it.
FAULT_OWNERS = {
    "occlude_fiducial": "camera",
    "distractor_blobs": "camera",
    "lighting": "camera",
    "depth_dropout": "camera",
    "camera_freeze": "camera",
    "camera_blackout": "camera",
    "odometry_dropout": "odometry",
    "odometry_jump": "odometry",
    "thruster_failure": "thrusters",
    "station_bump": "plant",
    "solver_stall": "solver",
    "goicp_flip": "goicp",
    "estimate_offset": "perception",
}
THRUSTER_FAILURE_MODES = ("stuck_off", "stuck_on")
# Index -1 draws the fiducial (0..3) or the thruster (0..7) per episode.
DRAWN_INDEX = -1
N_FIDUCIALS = 4
N_THRUSTERS = 8
MAX_DISTRACTORS = 20


@dataclass
class FaultConfig:
    """One fault of the scenario. Times are from the episode's start [s]."""

    # One of FAULT_KINDS.
    kind: str = ""
    # When it begins and how long it lasts [s] (ranges; .inf = to the end of the episode).
    start_s: list[float] = _range(0.0)
    duration_s: list[float] = _range(math.inf)
    # Chance that the fault happens in an episode (drawn in campaigns; dock applies it if > 0).
    probability: float = 1.0
    # occlude_fiducial: which fiducial (0..3, the order of s_star); thruster_failure: which
    # thruster (0..7: thruster 2i fires for u_i > 0, 2i+1 for u_i < 0); -1 = drawn.
    index: int = 0
    # distractor_blobs: how many light-centred dark disks appear beside the station.
    count: int = 2
    # lighting: brightness of the scene over the nominal [-] (range), and the flicker rate
    # [Hz] (0 = steady; else the light alternates between nominal and scale at that rate).
    scale: list[float] = _range(0.3)
    flicker_hz: float = 0.0
    # depth_dropout: fraction of the depth pixels without return [-] (range).
    fraction: list[float] = _range(0.5)
    # odometry_jump: the motion-capture frame's jump, in the map [m, m, deg]; station_bump:
    # the station's move, in the station frame; estimate_offset: where the station-pose
    # estimate puts the station, in the estimated station frame [m, m, deg] (ranges).
    dx_m: list[float] = _range(0.0)
    dy_m: list[float] = _range(0.0)
    dyaw_deg: list[float] = _range(0.0)
    # thruster_failure: stuck_off (never fires) or stuck_on (always fires, full force).
    mode: str = "stuck_off"
    # solver_stall: extra time every solve takes while it lasts [ms] (range).
    extra_ms: list[float] = _range(100.0)


_RANGE_FIELDS = ("start_s", "duration_s", "scale", "fraction", "dx_m", "dy_m", "dyaw_deg")
_COMMON = ("kind", "start_s", "duration_s", "probability")


def fault_problems(faults: list[FaultConfig]) -> list[tuple[str, str]]:
    """(key, why) of every problem of a ``faults:`` list, keys like ``faults[1].index``."""
    problems = []
    defaults = FaultConfig()
    for i, fault in enumerate(faults):
        where = f"faults[{i}]"

        found = len(problems)

        def bad(key: str, why: str, where=where) -> None:
            problems.append((f"{where}.{key}", why))

        if fault.kind not in FAULT_KINDS:
            bad("kind", f"{fault.kind!r} is not one of {', '.join(FAULT_KINDS)}")
            continue
        for name in _RANGE_FIELDS:
            bounds = getattr(fault, name)
            if len(bounds) not in (1, 2) or any(math.isnan(v) for v in bounds):
                bad(name, f"expected [lo, hi] or [value], got {bounds}")
            elif bounds[0] > bounds[-1]:
                bad(name, f"expected lo <= hi, got {bounds}")
        if len(problems) > found:
            continue
        if fault.start_s[0] < 0 or math.isinf(fault.start_s[-1]):
            bad("start_s", f"must be finite and >= 0, got {fault.start_s}")
        if fault.duration_s[0] <= 0:
            bad("duration_s", f"must be > 0, got {fault.duration_s}")
        if not 0.0 <= fault.probability <= 1.0:
            bad("probability", f"must be in [0, 1], got {fault.probability}")
        params = FAULT_KINDS[fault.kind]
        for item in fields(FaultConfig):
            name = item.name
            if name in _COMMON or name in params:
                continue
            if getattr(fault, name) != getattr(defaults, name):
                known = ", ".join(params) or "none"
                bad(name, f"is not a parameter of {fault.kind} (its parameters: {known})")
        limit = {"occlude_fiducial": N_FIDUCIALS, "thruster_failure": N_THRUSTERS}.get(fault.kind)
        if limit is not None and not DRAWN_INDEX <= fault.index < limit:
            bad("index", f"must be 0..{limit - 1} (or -1: drawn), got {fault.index}")
        if fault.kind == "distractor_blobs" and not 1 <= fault.count <= MAX_DISTRACTORS:
            bad("count", f"must be 1..{MAX_DISTRACTORS}, got {fault.count}")
        if fault.kind == "lighting":
            if fault.scale[0] < 0:
                bad("scale", f"must be >= 0, got {fault.scale}")
            if fault.flicker_hz < 0:
                bad("flicker_hz", f"must be >= 0, got {fault.flicker_hz}")
        if fault.kind == "depth_dropout" and not 0 <= fault.fraction[0] <= fault.fraction[-1] <= 1:
            bad("fraction", f"must lie in [0, 1], got {fault.fraction}")
        if fault.kind == "thruster_failure" and fault.mode not in THRUSTER_FAILURE_MODES:
            bad("mode", f"{fault.mode!r} is not one of {', '.join(THRUSTER_FAILURE_MODES)}")
        if fault.kind == "solver_stall" and fault.extra_ms[0] < 0:
            bad("extra_ms", f"must be >= 0, got {fault.extra_ms}")
    return problems
