"""DisturbanceForce: the forces the controller does not model (floor tilt, air-bearing drag)."""

from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import LeafSystem

from drake_dock.systems.applied_force import applied_force


class DisturbanceForce(LeafSystem):
    """A constant map-frame force (the weight's component along a tilted floor, m g sin(tilt))
    plus viscous drag -c v on the robot's centre.

    .. pydrake_system::

        name: DisturbanceForce
        input_ports:
        - robot_state (6)
        output_ports:
        - spatial_forces (list of ExternallyAppliedSpatialForce)
    """

    def __init__(self, body_index, force_W_n, drag_n_s_m: float):
        super().__init__()
        self._body_index = body_index
        self._force = (float(force_W_n[0]), float(force_W_n[1]))
        self._drag = float(drag_n_s_m)
        self._state = self.DeclareVectorInputPort("robot_state", 6)
        self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc,
        )

    def _calc(self, context, output):
        state = self._state.Eval(context)
        fx = self._force[0] - self._drag * float(state[3])
        fy = self._force[1] - self._drag * float(state[4])
        output.set_value([applied_force(self._body_index, fx, fy, 0.0)])
