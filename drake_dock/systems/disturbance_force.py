"""DisturbanceForce: the forces the controller does not model (floor tilt, air-bearing drag)."""

from pydrake.systems.framework import LeafSystem


class DisturbanceForce(LeafSystem):
    """A constant map-frame force (the weight's component along a tilted floor, m g sin(tilt))
    plus viscous drag -c v on the robot's centre.

    .. pydrake_system::

        name: DisturbanceForce
        input_ports:
        - robot_state (6)
        output_ports:
        - planar_wrench_W (3: fx_W, fy_W [N] in the map, tau_z = 0)
    """

    def __init__(self, force_W_n, drag_n_s_m: float):
        super().__init__()
        self._force = (float(force_W_n[0]), float(force_W_n[1]))
        self._drag = float(drag_n_s_m)
        self._state = self.DeclareVectorInputPort("robot_state", 6)
        self.DeclareVectorOutputPort("planar_wrench_W", 3, self._calc)

    def _calc(self, context, output):
        state = self._state.Eval(context)
        fx = self._force[0] - self._drag * float(state[3])
        fy = self._force[1] - self._drag * float(state[4])
        output.SetFromVector([fx, fy, 0.0])
