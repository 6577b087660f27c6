"""Stuck-thruster detection from the odometry's residual against the commanded wrench (issue 15).

Over a sliding window the measured mean wrench, m dv/dt in the body frame and I_z domega/dt from
the odometry's velocities (each end the mean of a few samples, against their noise), is compared
with the mean wrench of the commands in effect through the model (3.3)-(3.4). The residual, in
units of one thruster's force (F_max, F_max, F_max l_arm), is matched against the signature of
each hypothesis: thruster j stuck on adds (1 - f_j) b_j, stuck off takes away f_j b_j, where f_j
is the thruster's mean commanded opening over the window and b_j its unit wrench. A hypothesis
whose predicted residual is at least ``min_amplitude`` thruster forces and explains at least
``min_explained`` of the measured one, for ``persist_s`` in a row, is declared (and latched).

What is unknown stays out of it: mass, thrust and per-thruster scale errors give residuals
proportional to the command (a tenth of it, far below a thruster); the floor's tilt a few
hundredths of a thruster; the docking contact and the magnet push like a thruster, so no evidence
is gathered near the seat.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from drake_dock.config.control import ThrusterMonitorConfig
from drake_dock.vehicle.dynamics import (
    THRUST_DIRECTIONS_D,
    TORQUE_SIGNS_L,
    VehicleParams,
    body_wrench_from_command,
)

STUCK_OFF, STUCK_ON = "stuck_off", "stuck_on"
# Codes of the monitor's output: 0 none.
MODE_CODES = {STUCK_OFF: 1, STUCK_ON: 2}
MODES_BY_CODE = {code: mode for mode, code in MODE_CODES.items()}


def thruster_unit_wrenches() -> np.ndarray:
    """(8, 3) wrench (Fx, Fy [F_max], tau_z [F_max l_arm]) of each thruster at full force:
    thruster 2i fires pair i's positive direction, 2i+1 its negative one (3.3)-(3.4)."""
    plus = np.column_stack([THRUST_DIRECTIONS_D.T, TORQUE_SIGNS_L])
    return np.stack([plus, -plus], axis=1).reshape(8, 3)


def commanded_openings(u: np.ndarray) -> np.ndarray:
    """(..., 8) opening of each thruster in [0, 1] that the pair commands u (..., 4) ask for."""
    u = np.clip(np.asarray(u, dtype=float), -1.0, 1.0)
    return np.stack([np.maximum(u, 0.0), np.maximum(-u, 0.0)], axis=-1).reshape(*u.shape[:-1], 8)


@dataclass(frozen=True)
class ThrusterFault:
    """A thruster declared failed: which (0..7), how, and when [s]."""

    index: int
    mode: str
    time_s: float

    @property
    def pair(self) -> int:
        return self.index // 2

    @property
    def direction(self) -> float:
        """+1 for the pair's positive thruster, -1 for its negative one."""
        return 1.0 if self.index % 2 == 0 else -1.0


@dataclass
class Hypothesis:
    """The best explanation of one window: thruster, mode, amplitude, explained share."""

    index: int
    mode: str
    amplitude: float
    explained: float


def normalised_residual(samples: np.ndarray, vehicle: VehicleParams, end: int) -> np.ndarray:
    """The residual wrench (3, in thruster forces) of a window of samples, rows
    [t, yaw, vx, vy, omega, u1..u4] (map-frame velocities; u the command in effect from t)."""
    t, yaw, v, omega, u = (
        samples[:, 0],
        samples[:, 1],
        samples[:, 2:4],
        samples[:, 4],
        samples[:, 5:9],
    )
    centre = (end - 1) / 2.0
    t0, t1 = t[:end].mean(), t[-end:].mean()
    dt = t1 - t0
    dv_W = v[-end:].mean(axis=0) - v[:end].mean(axis=0)
    domega = omega[-end:].mean() - omega[:end].mean()
    # Commands in effect between the two ends' centres (zero-order hold from each sample).
    first, last = int(round(centre)), len(samples) - 1 - int(round(centre))
    force_W = np.zeros(2)
    torque = 0.0
    for k in range(first, last):
        f_B, tau = body_wrench_from_command(u[k], vehicle)
        c, s = np.cos(yaw[k]), np.sin(yaw[k])
        force_W += np.array([c * f_B[0] - s * f_B[1], s * f_B[0] + c * f_B[1]])
        torque += tau
    n = max(last - first, 1)
    measured_W = vehicle.mass_kg * dv_W / dt
    residual_W = measured_W - force_W / n
    psi = float(np.mean(yaw[first:last])) if last > first else float(yaw[-1])
    c, s = np.cos(psi), np.sin(psi)
    residual_B = np.array(
        [c * residual_W[0] + s * residual_W[1], -s * residual_W[0] + c * residual_W[1]]
    )
    residual_tau = vehicle.inertia_kg_m2[2] * domega / dt - torque / n
    F = vehicle.max_thrust_n
    return np.array(
        [residual_B[0] / F, residual_B[1] / F, residual_tau / (F * vehicle.lever_arm_m)]
    )


def best_hypothesis(rho: np.ndarray, openings: np.ndarray, cfg: ThrusterMonitorConfig):
    """The hypothesis (Hypothesis) that explains the residual ``rho`` best among those large
    enough, given the thrusters' mean commanded openings (8); None when none qualifies.

    One ambiguity is physical: while a thruster is commanded fully open, "it is dead" (stuck off)
    and "its opposite is stuck open" predict the same residual. Either reading could be wrong
    (a stuck-on thruster taken for a stuck-off one would be flown around with the one thruster
    that could counter it), so when the opposite thruster in the other mode explains within
    ``ambiguity`` (share of the residual) as much, the window declares nothing: the commands
    change (the plan, the valves' pulses) and a later window tells them apart."""
    wrenches = thruster_unit_wrenches()
    total = float(rho @ rho)
    if total <= 0.0:
        return None
    candidates = []
    for j in range(8):
        for mode, amplitude in ((STUCK_ON, 1.0 - openings[j]), (STUCK_OFF, -openings[j])):
            if abs(amplitude) < cfg.min_amplitude:
                continue
            error = rho - amplitude * wrenches[j]
            explained = 1.0 - float(error @ error) / total
            candidates.append(Hypothesis(j, mode, abs(amplitude), explained))
    if not candidates:
        return None
    best = max(candidates, key=lambda h: h.explained)
    rivals = [h.explained for h in candidates if h.index == best.index ^ 1 and h.mode != best.mode]
    if rivals and max(rivals) >= best.explained - cfg.ambiguity:
        return None
    return best if best.explained >= cfg.min_explained else None


class ThrusterMonitor:
    """:meth:`update` every ``cfg.period_s`` with the odometry's state and the command in
    effect; returns the latched :class:`ThrusterFault` (None until one is declared)."""

    def __init__(self, vehicle: VehicleParams, cfg: ThrusterMonitorConfig | None = None):
        self.vehicle = vehicle
        self.cfg = cfg or ThrusterMonitorConfig()
        self.reset()

    def reset(self) -> None:
        n = int(round(self.cfg.window_s / self.cfg.period_s)) + 1
        self.samples: deque = deque(maxlen=n)
        self.candidate: tuple[int, str] | None = None
        self.candidate_since: float | None = None
        self.fault: ThrusterFault | None = None
        self.last: Hypothesis | None = None

    def update(self, t: float, x6, u, excluded: bool = False) -> ThrusterFault | None:
        """One update at time ``t``: odometry state x6 (map frame), command ``u`` in effect
        (4). ``excluded``: gather no evidence now (near the seat; the window restarts)."""
        if self.fault is not None:
            return self.fault
        x6, u = np.asarray(x6, dtype=float), np.asarray(u, dtype=float)
        if excluded or not (np.all(np.isfinite(x6)) and np.all(np.isfinite(u))):
            self.samples.clear()
            self.candidate = self.candidate_since = None
            return None
        self.samples.append(np.concatenate([[t, x6[2], x6[3], x6[4], x6[5]], u]))
        end = max(1, int(self.cfg.end_samples))
        if len(self.samples) < self.samples.maxlen or len(self.samples) < 2 * end + 1:
            return None
        window = np.array(self.samples)
        rho = normalised_residual(window, self.vehicle, end)
        inner = window[(end - 1) // 2 : len(window) - 1 - (end - 1) // 2, 5:9]
        openings = commanded_openings(inner).mean(axis=0)
        self.last = hypothesis = best_hypothesis(rho, openings, self.cfg)
        key = None if hypothesis is None else (hypothesis.index, hypothesis.mode)
        if key != self.candidate:
            self.candidate, self.candidate_since = key, t
        if key is not None and t - self.candidate_since >= self.cfg.persist_s - 1e-9:
            self.fault = ThrusterFault(key[0], key[1], t)
        return self.fault
