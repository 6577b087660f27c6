"""ThrusterActuator: the controller's command as the thrusters deliver it (valves, force scales)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_dock.config.world import ActuationConfig
from drake_dock.sim.valves import (
    PulsePlan,
    pair_forces,
    pair_scales,
    plan_period,
    thruster_openings,
    valve_thrust,
)

# Timer resolution of the valve drivers and the step of this system's updates [s].
RESOLUTION_S = 0.002

# The state is a plain vector, not a dataclass: this system updates at 500 Hz, and a discrete
# vector update is far cheaper than an unrestricted one. Layout:
APPLIED = slice(0, 4)  # the applied command (4)
CARRY = slice(4, 8)  # opening carried over to the next period [s] (signed, 4)
# The current and the previous period's PulsePlan: start [s], widths (4) [s], signs (4).
PLANS = (slice(8, 17), slice(17, 26))
# The first time [s] after the last update at which the applied command can change (a period
# start, a valve opening or closing, a failure starting or ending); updates before it keep the
# state as it is (PWM only).
NEXT_CHANGE = 26
STATE_SIZE = 27


def _plan_from(vector: np.ndarray) -> PulsePlan:
    return PulsePlan(float(vector[0]), vector[1:5].copy(), vector[5:9].copy())


def _plan_to(plan: PulsePlan) -> np.ndarray:
    return np.concatenate([[plan.start_s], plan.widths_s, plan.signs])


class ThrusterActuator(LeafSystem):
    """Every ``RESOLUTION_S``: the applied command u (4, pair commands in force units of the
    model's F_max) from the commanded one, through PWM valves (``actuation.thrusters: pwm``:
    :mod:`drake_dock.sim.valves`) or as is (``continuous``), times each thruster's force scale.

    .. pydrake_system::

        name: ThrusterActuator
        input_ports:
        - thrust_command (4, in [-1, 1])
        output_ports:
        - applied_command (4)

    The output is piecewise constant between updates, so the plant's integrator never steps
    across a valve switch; a command that changes between updates (a solve finishing, see the
    controller's compute delay) takes effect at the next one. With PWM an update also notes
    when the output can next change (a period start, a valve edge, a failure's start or end);
    the updates before then return at once, the state kept: the valves switch a few times per
    period, and this system updates 50 times per period.

    ``faults``: the episode's DrawnFaults (those of other systems are ignored); a
    ``thruster_failure {index, mode}`` keeps that thruster's valve shut (stuck_off) or open at
    full force (stuck_on) from its start, whatever the command; its pair's other thruster still
    works, so a stuck-on thruster can be cancelled by firing its opposite.
    """

    def __init__(self, config: ActuationConfig, thruster_scales, faults=()):
        super().__init__()
        self._config = config
        self._failures = tuple(f for f in faults if f.kind == "thruster_failure")
        self._scales = np.asarray(thruster_scales, dtype=float)
        self._pwm = config.thrusters == "pwm"
        self._command = self.DeclareVectorInputPort("thrust_command", 4)
        initial = np.zeros(STATE_SIZE)
        initial[PLANS[0].start] = initial[PLANS[1].start] = -np.inf  # no period yet
        initial[NEXT_CHANGE] = -np.inf  # the first update plans
        self._state = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(RESOLUTION_S, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "applied_command", 4, self._calc, prerequisites_of_calc={self.xd_ticket()}
        )

    def _update(self, context, discrete_state):
        t = context.get_time()
        held = context.get_discrete_state(self._state).get_value()
        if self._pwm and t < held[NEXT_CHANGE] - 0.5 * RESOLUTION_S:
            return  # nothing switches before then: the state stays (Drake starts from it)
        u = np.clip(np.asarray(self._command.Eval(context), dtype=float), -1.0, 1.0)
        new = held.copy()
        if not self._pwm:
            new[APPLIED] = self._forces(u, t)
        else:
            c = self._config
            plans = [_plan_from(held[PLANS[0]]), _plan_from(held[PLANS[1]])]
            period_index = t / c.pwm_period_s
            if abs(period_index - round(period_index)) * c.pwm_period_s < 0.5 * RESOLUTION_S:
                plan, carry = plan_period(
                    u, held[CARRY], t, c.pwm_period_s, c.min_pulse_s, RESOLUTION_S
                )
                plans = [plans[1], plan]
                new[CARRY] = carry
                new[PLANS[0]], new[PLANS[1]] = _plan_to(plans[0]), _plan_to(plans[1])
            new[APPLIED] = self._forces(valve_thrust(plans, t, c.valve_delay_s), t)
            new[NEXT_CHANGE] = self._next_change(plans, t)
        discrete_state.get_mutable_vector(self._state).SetFromVector(new)

    def _next_change(self, plans: list[PulsePlan], t: float) -> float:
        """The first time after ``t`` at which the applied command can change: the next period
        start, a valve of ``plans`` opening or closing, a failure starting or ending."""
        c = self._config
        period = c.pwm_period_s
        times = [(np.floor(t / period + 1e-9) + 1.0) * period]
        for plan in plans:
            opens = plan.start_s + c.valve_delay_s
            times.extend(edge for edge in (opens, *(opens + plan.widths_s)) if edge > t + 1e-9)
        for failure in self._failures:
            times.extend(edge for edge in (failure.start_s, failure.end_s) if edge > t + 1e-9)
        return float(min(times))

    def _forces(self, on: np.ndarray, t: float) -> np.ndarray:
        """The pairs' forces of the valve states ``on`` (4, signed) with the failed thrusters."""
        failed = [f for f in self._failures if f.active(t)]
        if not failed:
            return pair_scales(on, self._scales)
        off = [f.index for f in failed if f.mode == "stuck_off"]
        stuck = [f.index for f in failed if f.mode == "stuck_on"]
        return pair_forces(thruster_openings(on, off, stuck), self._scales)

    def _calc(self, context, output: BasicVector):
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[APPLIED])
