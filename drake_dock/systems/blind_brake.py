"""BlindBrake: after the stale-odometry abort, one bounded open-loop brake that cancels the
dead-reckoned momentum, then zero thrust (thin wrapper of :mod:`drake_dock.control.blind_brake`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_dock.control.blind_brake import BrakePlan, DeadReckoner, plan_brake
from drake_dock.control.supervisor_logic import AbortReason, Phase
from drake_dock.vehicle.dynamics import VehicleParams

# Update period [s]: the odometry's rate (sim.yaml 50 Hz); the commands are sampled at it.
BLIND_BRAKE_PERIOD_S = 0.02
# An odometry sample younger than this is fresh: it restarts the dead reckoning [s].
FRESH_AGE_S = 0.1


@dataclass
class BlindBrakeState:
    reckoner: DeadReckoner
    plan: BrakePlan | None = None


class BlindBrake(LeafSystem):
    """Passes the controller's command through; once the supervisor has aborted on stale
    odometry, adds the brake planned at that moment (for at most ``max_duration_s``).

    .. pydrake_system::

        name: BlindBrake
        input_ports:
        - thrust_command (4: the controller's)
        - robot_state (6: the odometry, last sample held)
        - data_age (2: odometry, camera [s])
        - phase (1: supervisor Phase code)
        - abort_reason (1: AbortReason code)
        output_ports:
        - thrust_command (4, in [-1, 1]: the controller's plus the brake's)
        - blind_brake (1: 1 while the brake thrusts, else 0)

    ``max_duration_s`` 0: no brake (zero thrust at the abort, the controller's command only).
    """

    def __init__(self, vehicle: VehicleParams, max_duration_s: float):
        super().__init__()
        self._vehicle = vehicle
        self._max_s = float(max_duration_s)
        self._command = self.DeclareVectorInputPort("thrust_command", 4)
        self._state_port = self.DeclareVectorInputPort("robot_state", 6)
        self._age = self.DeclareVectorInputPort("data_age", 2)
        self._phase = self.DeclareVectorInputPort("phase", 1)
        self._reason = self.DeclareVectorInputPort("abort_reason", 1)
        self._memory = self.DeclareAbstractState(
            AbstractValue.Make(BlindBrakeState(DeadReckoner(vehicle)))
        )
        if self._max_s > 0:
            self.DeclarePeriodicUnrestrictedUpdateEvent(BLIND_BRAKE_PERIOD_S, 0.0, self._update)
        self.DeclareVectorOutputPort("thrust_command", 4, self._calc_command)
        self.DeclareVectorOutputPort("blind_brake", 1, self._calc_active)

    def _active_plan(self, context) -> BrakePlan | None:
        """The brake plan when it thrusts now, else None."""
        plan = context.get_abstract_state(self._memory).get_value().plan
        return plan if plan is not None and plan.active(context.get_time()) else None

    def _calc_command(self, context, output: BasicVector):
        u = np.asarray(self._command.Eval(context), dtype=float)
        plan = self._active_plan(context)
        if plan is not None:
            u = np.clip(u + plan.command(context.get_time(), self._vehicle), -1.0, 1.0)
        output.SetFromVector(u)

    def _calc_active(self, context, output: BasicVector):
        output.SetFromVector([0.0 if self._active_plan(context) is None else 1.0])

    def _update(self, context, state):
        if context.get_abstract_state(self._memory).get_value().plan is not None:
            return  # planned once, at the abort
        last = context.get_abstract_state(self._memory).get_value()
        memory = BlindBrakeState(last.reckoner.copy(), last.plan)
        t = context.get_time()
        age = float(self._age.Eval(context)[0])
        if age <= FRESH_AGE_S:
            memory.reckoner.observe(t - age, self._state_port.Eval(context))
        memory.reckoner.command(t, self._command.Eval(context))
        aborted = int(round(self._phase.Eval(context)[0])) == Phase.ABORT
        stale = int(round(self._reason.Eval(context)[0])) == AbortReason.STALE_DATA
        if aborted and stale:
            x6 = memory.reckoner.predict(t)
            if x6 is not None:
                memory.plan = plan_brake(t, x6, self._vehicle, self._max_s)
        state.get_mutable_abstract_state(self._memory).set_value(memory)
