"""The blind brake: when the odometry is lost for good while the robot moves (ABORT, stale_data),
cancel the momentum it had, dead-reckoned from the last fresh odometry sample with the robot's
own commands since, in one bounded open-loop manoeuvre; then zero thrust.

Why it exists: on the frictionless floor zero thrust after an abort means coasting on at the
approach speed (up to 15 cm/s, into the station or a wall), and thrusting on stale odometry is
what the stale-data abort forbids. The brake is neither: it is planned once, at the abort, from
the last fresh sample; its duration is bounded (``RecoveryConfig.blind_brake_max_s``); it is the
only thrust the judge allows on stale odometry (evaluation.metrics.command_violations).

Dead reckoning integrates (3.13) with the controller's nominal model
(:func:`drake_dock.vehicle.dynamics.rk4_step`) from the sample (t_s, x6), with u the commands in
effect since t_s (piecewise constant). The plan decelerates uniformly: a_W = -v_W / T and
alpha = -omega / T over T, the shortest duration whose command stays within ``margin`` of full
thrust (the allocation is linear in the wrench), never longer than the bound.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from drake_dock.vehicle.dynamics import (
    VehicleParams,
    allocation_matrix,
    command_from_body_wrench,
    rk4_step,
)

# Largest share of full thrust the brake's plan asks of any thruster (the rest absorbs the
# plant's mismatch and the yaw turning the body force during the brake).
BRAKE_THRUST_MARGIN = 0.7
# Shortest brake [s] (a valve's pulses need time to average).
MIN_BRAKE_S = 0.3
# Integration step of the dead reckoning [s].
RECKON_STEP_S = 0.01


@dataclass
class DeadReckoner:
    """The planar state from the last fresh odometry sample and the commands since (3.13)."""

    params: VehicleParams
    # Measurement time [s] and state x6 of the last fresh sample (None: none yet).
    sample_time_s: float | None = None
    sample_x6: np.ndarray | None = None
    # (start time [s], command (4)) of every command segment in effect since the sample.
    commands: list = field(default_factory=list)

    def observe(self, sample_time_s: float, x6) -> None:
        """A fresh odometry sample, measured at ``sample_time_s``."""
        self.sample_time_s = float(sample_time_s)
        self.sample_x6 = np.asarray(x6, dtype=float).copy()
        # Keep the segment in effect at the sample time and those after it.
        keep = [i for i, (t, _) in enumerate(self.commands) if t > self.sample_time_s]
        first = keep[0] - 1 if keep else len(self.commands) - 1
        self.commands = self.commands[max(first, 0) :] if self.commands else []

    def copy(self) -> DeadReckoner:
        """A copy to update: a new command list, the rest shared (the vehicle parameters, and
        the sample's state and the commands' arrays, which are replaced, never changed)."""
        return dataclasses.replace(self, commands=list(self.commands))

    def command(self, t: float, u) -> None:
        """The command in effect from ``t`` on."""
        u = np.asarray(u, dtype=float).copy()
        if self.commands and np.array_equal(self.commands[-1][1], u):
            return
        self.commands.append((float(t), u))

    def predict(self, t: float) -> np.ndarray | None:
        """The dead-reckoned state x6 at ``t`` (None without a sample)."""
        if self.sample_x6 is None:
            return None
        x = self.sample_x6.copy()
        now = self.sample_time_s
        # Piecewise-constant commands; before the first one recorded, none (coasting).
        segments = [(-np.inf, np.zeros(4)), *self.commands, (np.inf, None)]
        for (start, u), (end, _) in zip(segments, segments[1:]):
            lo, hi = max(start, now), min(end, t)
            if hi <= lo:
                continue
            steps = max(1, int(np.ceil((hi - lo) / RECKON_STEP_S)))
            for _ in range(steps):
                x = rk4_step(x, u, (hi - lo) / steps, self.params)
            now = hi
        return x


def _world_to_body(yaw: float, vector_W) -> np.ndarray:
    """A planar map-frame vector in the body frame of a robot at ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([c * vector_W[0] + s * vector_W[1], -s * vector_W[0] + c * vector_W[1]])


@dataclass(frozen=True)
class BrakePlan:
    """A uniform deceleration of the dead-reckoned state ``x6`` from ``start_s`` over
    ``duration_s``."""

    start_s: float
    duration_s: float
    x6: np.ndarray
    # Planned world acceleration (2) [m/s^2] and yaw acceleration [rad/s^2].
    accel_W: np.ndarray
    alpha: float

    def active(self, t: float) -> bool:
        """Does the brake thrust at ``t``?"""
        return self.start_s <= t < self.start_s + self.duration_s

    def command(self, t: float, params: VehicleParams) -> np.ndarray:
        """u (4) at ``t``: the planned wrench in the body frame at the dead-reckoned yaw; zero
        outside the plan."""
        if not self.active(t):
            return np.zeros(4)
        tau = t - self.start_s
        psi = self.x6[2] + self.x6[5] * tau + 0.5 * self.alpha * tau * tau
        force_B = _world_to_body(psi, params.mass_kg * self.accel_W)
        inertia = params.inertia_kg_m2[2]
        return command_from_body_wrench([force_B[0], force_B[1], inertia * self.alpha], params)


def plan_brake(
    t: float, x6, params: VehicleParams, max_duration_s: float, margin: float = BRAKE_THRUST_MARGIN
) -> BrakePlan:
    """The brake that brings the (dead-reckoned) state ``x6`` to rest: the shortest uniform
    deceleration whose command stays within ``margin`` of full thrust, at least MIN_BRAKE_S and
    at most ``max_duration_s`` (then it removes what that time allows)."""
    x6 = np.asarray(x6, dtype=float)
    # The wrench of a 1 s brake, in the body frame; a brake of T seconds needs 1/T of it.
    impulse_B = _world_to_body(x6[2], -params.mass_kg * x6[3:5])
    wrench_1s = np.array([impulse_B[0], impulse_B[1], -params.inertia_kg_m2[2] * x6[5]])
    u_1s = np.abs(np.linalg.pinv(allocation_matrix(params)) @ wrench_1s).max()
    duration = min(max(u_1s / margin, MIN_BRAKE_S), max_duration_s)
    return BrakePlan(
        start_s=float(t),
        duration_s=float(duration),
        x6=x6.copy(),
        accel_W=-x6[3:5] / duration,
        alpha=-float(x6[5]) / duration,
    )
