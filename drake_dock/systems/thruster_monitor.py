"""ThrusterMonitor: a stuck thruster, detected from the odometry's residual against the command
(thin wrapper of :class:`drake_dock.control.thruster_monitor.ThrusterMonitor`)."""

from __future__ import annotations

import copy

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_dock.config.control import ThrusterMonitorConfig
from drake_dock.control.supervisor_logic import station_xy_yaw_from_estimate
from drake_dock.control.thruster_monitor import MODE_CODES, MODES_BY_CODE, ThrusterFault
from drake_dock.control.thruster_monitor import ThrusterMonitor as MonitorLogic
from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.station.contact import tip_near_funnel
from drake_dock.vehicle.dynamics import VehicleParams

NO_FAULT = (-1.0, 0.0, -1.0)


def fault_from_vector(vector) -> ThrusterFault | None:
    """The ThrusterFault of a ``thruster_fault`` port value, or None."""
    index, code, time_s = (float(v) for v in vector)
    if index < 0 or int(round(code)) not in MODES_BY_CODE:
        return None
    return ThrusterFault(int(round(index)), MODES_BY_CODE[int(round(code))], time_s)


class ThrusterMonitor(LeafSystem):
    """Every ``period_s``: is a thruster stuck on or off? Latched once declared.

    .. pydrake_system::

        name: ThrusterMonitor
        input_ports:
        - robot_state (6: the odometry)
        - thrust_command (4: the command in effect)
        - station_pose_estimate (StationPoseEstimate; optional: no evidence near the seat)
        output_ports:
        - thruster_fault (3: thruster index 0..7 or -1, mode code 1 stuck_off / 2 stuck_on or 0,
          time declared [s] or -1)
    """

    def __init__(self, vehicle: VehicleParams, config: ThrusterMonitorConfig):
        super().__init__()
        self._config = config
        self._vehicle = vehicle
        self._logic = MonitorLogic(vehicle, config)
        self._state_port = self.DeclareVectorInputPort("robot_state", 6)
        self._command = self.DeclareVectorInputPort("thrust_command", 4)
        self._station = self.DeclareAbstractInputPort(
            "station_pose_estimate", AbstractValue.Make(StationPoseEstimate())
        )
        self._memory = self.DeclareAbstractState(AbstractValue.Make(copy.deepcopy(self._logic)))
        if config.enabled:
            self.DeclarePeriodicUnrestrictedUpdateEvent(config.period_s, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "thruster_fault",
            3,
            self._calc,
            prerequisites_of_calc={self.abstract_state_ticket(self._memory)},
        )

    def monitor(self, context) -> MonitorLogic:
        """The monitor's memory in ``context`` (this system's context)."""
        return context.get_abstract_state(self._memory).get_value()

    def _near_seat(self, context, x6) -> bool:
        if not self._station.HasValue(context):
            return False
        station = station_xy_yaw_from_estimate(self._station.Eval(context))
        if station is None:
            return False
        return tip_near_funnel(x6, station, self._vehicle, self._config.contact_exclusion_m)

    def _update(self, context, state):
        logic = copy.deepcopy(self.monitor(context))
        x6 = np.asarray(self._state_port.Eval(context), dtype=float)
        u = np.asarray(self._command.Eval(context), dtype=float)
        logic.update(context.get_time(), x6, u, excluded=self._near_seat(context, x6))
        state.get_mutable_abstract_state(self._memory).set_value(logic)

    def _calc(self, context, output: BasicVector):
        fault = self.monitor(context).fault
        if fault is None:
            output.SetFromVector(NO_FAULT)
        else:
            output.SetFromVector([fault.index, MODE_CODES[fault.mode], fault.time_s])
