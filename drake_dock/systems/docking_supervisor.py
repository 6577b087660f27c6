"""DockingSupervisor: phases SEARCH -> ALIGN -> DOCK -> DOCKED, BRAKE / RETREAT / retry and ABORT
as a LeafSystem (thin wrapper of :class:`drake_dock.control.supervisor_logic.SupervisorLogic`)."""

from __future__ import annotations

import copy

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_dock.config.control import SupervisorConfig
from drake_dock.config.world import RecoveryConfig
from drake_dock.control.supervisor_logic import (
    AbortReason,
    SupervisorInputs,
    SupervisorLogic,
    SupervisorState,
    station_xy_yaw_from_estimate,
)
from drake_dock.control.thruster_monitor import MODE_CODES, STUCK_ON
from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.station.docking import DockingTolerances

NO_FAULT = (-1.0, 0.0, -1.0)


class DockingSupervisor(LeafSystem):
    """Periodic supervisor; its whole memory is a :class:`SupervisorState` in abstract state.

    .. pydrake_system::

        name: DockingSupervisor
        input_ports:
        - robot_state (6)
        - station_pose_estimate (StationPoseEstimate)
        - features_valid (4)
        - solver_failures (1; optional, 0 if unconnected)
        - initial_pose (StationPoseEstimate; optional: GO-ICP's latest registration, whose count
          paces SEARCH's stop-and-look)
        - fov_slack (1; optional)
        - data_age (2: odometry, camera [s]; optional)
        - thruster_fault (3: the ThrusterMonitor's; optional)
        - proximity (3: the ProximityGuard's clearance [m] and direction; optional)
        output_ports:
        - phase (1: Phase code SEARCH 0, ALIGN 1, DOCK 2, DOCKED 3, ABORT 4, BRAKE 5,
          RETREAT 6)
        - reference (6: planar pose + velocity for the controller)
        - abort_reason (1: AbortReason code of the latest failure, kept through BRAKE and
          RETREAT; AbortReason(code).text names it)
        - attempt (1: the try in progress, 1 .. recovery.max_attempts)
    """

    def __init__(
        self,
        cfg: SupervisorConfig,
        tolerances: DockingTolerances | None = None,
        recovery: RecoveryConfig | None = None,
    ):
        super().__init__()
        self._logic = SupervisorLogic(cfg, tolerances, recovery)
        self._state_port = self.DeclareVectorInputPort("robot_state", 6)
        self._station = self.DeclareAbstractInputPort(
            "station_pose_estimate", AbstractValue.Make(StationPoseEstimate())
        )
        self._valid = self.DeclareVectorInputPort("features_valid", 4)
        self._failures = self.DeclareVectorInputPort("solver_failures", 1)
        self._slack = self.DeclareVectorInputPort("fov_slack", 1)
        self._age = self.DeclareVectorInputPort("data_age", 2)
        self._thruster = self.DeclareVectorInputPort("thruster_fault", 3)
        self._proximity = self.DeclareVectorInputPort("proximity", 3)
        self._registration = self.DeclareAbstractInputPort(
            "initial_pose", AbstractValue.Make(StationPoseEstimate())
        )
        self._state = self.DeclareAbstractState(AbstractValue.Make(SupervisorState()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(cfg.period_s, 0.0, self._update)
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareVectorOutputPort("phase", 1, self._calc_phase, prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort(
            "reference", 6, self._calc_reference, prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "abort_reason", 1, self._calc_reason, prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort("attempt", 1, self._calc_attempt, prerequisites_of_calc=ticket)

    def supervisor_state(self, context) -> SupervisorState:
        """The supervisor's memory in ``context`` (this system's context)."""
        return context.get_abstract_state(self._state).get_value()

    def _optional(self, port, context, default):
        return port.Eval(context) if port.HasValue(context) else default

    def _update(self, context, state):
        logic = self._logic
        logic.state = copy.deepcopy(self.supervisor_state(context))
        inputs = SupervisorInputs(
            x6=self._state_port.Eval(context),
            station_xy_yaw=station_xy_yaw_from_estimate(self._station.Eval(context)),
            features_valid=self._valid.Eval(context) > 0.5,
            solver_failures=int(self._optional(self._failures, context, [0.0])[0]),
            fov_slack=float(self._optional(self._slack, context, [0.0])[0]),
            data_age=self._optional(self._age, context, np.zeros(2)),
            thruster_stuck_on=int(round(self._optional(self._thruster, context, NO_FAULT)[1]))
            == MODE_CODES[STUCK_ON],
            registrations=self._registration.Eval(context).registrations
            if self._registration.HasValue(context)
            else None,
            proximity=self._proximity_input(context),
        )
        logic.step(context.get_time(), inputs)
        state.get_mutable_abstract_state(self._state).set_value(logic.state)

    def _proximity_input(self, context):
        if not self._proximity.HasValue(context):
            return None
        distance, nx, ny = self._proximity.Eval(context)
        return float(distance), np.array([nx, ny])

    def _calc_phase(self, context, output: BasicVector):
        output.SetAtIndex(0, float(self.supervisor_state(context).phase))

    def _calc_reference(self, context, output: BasicVector):
        output.SetFromVector(self.supervisor_state(context).reference)

    def _calc_reason(self, context, output: BasicVector):
        output.SetAtIndex(0, float(self.supervisor_state(context).reason))

    def _calc_attempt(self, context, output: BasicVector):
        output.SetAtIndex(0, float(self.supervisor_state(context).attempt))

    def abort_reason_text(self, context) -> str | None:
        """The recorded abort reason as text, or None when not aborted."""
        reason = self.supervisor_state(context).reason
        return None if reason == AbortReason.NONE else reason.text

    def phase_start_times(self, context) -> dict:
        """{Phase: first time entered} (for metrics)."""
        return dict(self.supervisor_state(context).phase_start_time)
