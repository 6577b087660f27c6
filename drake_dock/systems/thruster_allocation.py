"""ThrusterAllocation: u in [-1, 1]^4 -> body wrench (3.3)-(3.4), as spatial force."""

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import LeafSystem

from drake_dock.systems.applied_force import applied_force
from drake_dock.vehicle.dynamics import VehicleParams, body_wrench_from_command


class ThrusterAllocation(LeafSystem):
    """Turns the normalised thrust command into the spatial force on the free-flyer's base.

    .. pydrake_system::

        name: ThrusterAllocation
        input_ports:
        - thrust_command (4)
        - robot_state (6: x, y, yaw, vx, vy, omega)
        output_ports:
        - spatial_forces (list of ExternallyAppliedSpatialForce)
        - body_wrench (3: Fx_B, Fy_B, tau_z)

    The command is saturated to [-1, 1]; a NaN or wrong-size command raises (it is a bug upstream,
    not something to turn silently into zero thrust). F_Bq_W is expressed in the world frame, so
    the body force is rotated by the current yaw, as (3.10)-(3.11) do.
    """

    def __init__(self, body_index, params: VehicleParams):
        super().__init__()
        self._params = params
        self._body_index = body_index
        self._last_key, self._last_wrench = None, None
        self._command = self.DeclareVectorInputPort("thrust_command", 4)
        self._state = self.DeclareVectorInputPort("robot_state", 6)
        self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_spatial_forces,
        )
        self.DeclareVectorOutputPort("body_wrench", 3, self._calc_body_wrench)

    def _wrench_B(self, context) -> tuple[np.ndarray, float]:
        """The body wrench of the command, remembered for the last command seen: the plant's
        integrator evaluates the forces at every stage of every step, while the command (the
        valves') changes only at discrete updates."""
        u = self._command.Eval(context)
        key = u.tobytes()
        if key != self._last_key:
            self._last_wrench = body_wrench_from_command(u, self._params)
            self._last_key = key
        return self._last_wrench

    def _calc_body_wrench(self, context, output):
        force_B, torque = self._wrench_B(context)
        output.SetFromVector([force_B[0], force_B[1], torque])

    def _calc_spatial_forces(self, context, output):
        (fx, fy), torque = self._wrench_B(context)
        yaw = float(self._state.Eval(context)[2])
        c, s = math.cos(yaw), math.sin(yaw)
        output.set_value(
            [applied_force(self._body_index, c * fx - s * fy, s * fx + c * fy, torque)]
        )
