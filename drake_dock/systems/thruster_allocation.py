"""ThrusterAllocation: u in [-1, 1]^4 -> body wrench (3.3)-(3.4), and the planar wrench in the
map that the plant's PlanarJoint takes as its generalized force."""

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_dock.vehicle.dynamics import VehicleParams, body_wrench_from_command


class ThrusterAllocation(LeafSystem):
    """Turns the normalised thrust command into the wrench on the free-flyer's base.

    .. pydrake_system::

        name: ThrusterAllocation
        input_ports:
        - thrust_command (4)
        - robot_state (6: x, y, yaw, vx, vy, omega)
        output_ports:
        - planar_wrench_W (3: fx_W, fy_W [N] in the map, tau_z [N m] about the centre)
        - body_wrench (3: Fx_B, Fy_B, tau_z)

    The command is saturated to [-1, 1]; a NaN or wrong-size command raises (it is a bug upstream,
    not something to turn silently into zero thrust). ``planar_wrench_W`` is the body wrench
    with its force rotated by the current yaw into the map, as (3.10)-(3.11) do: the generalized
    force of the plant's PlanarJoint (x, y, yaw; its child frame is the base's).
    """

    def __init__(self, params: VehicleParams):
        super().__init__()
        self._params = params
        self._last_key, self._last_wrench = None, None
        self._command = self.DeclareVectorInputPort("thrust_command", 4)
        self._state = self.DeclareVectorInputPort("robot_state", 6)
        self.DeclareVectorOutputPort("planar_wrench_W", 3, self._calc_planar_wrench)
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

    def _calc_planar_wrench(self, context, output):
        (fx, fy), torque = self._wrench_B(context)
        yaw = float(self._state.Eval(context)[2])
        c, s = math.cos(yaw), math.sin(yaw)
        output.SetFromVector([c * fx - s * fy, s * fx + c * fy, torque])
