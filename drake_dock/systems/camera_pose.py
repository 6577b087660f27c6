"""CameraPose: the optical frame's pose X_WO from the robot's planar state."""

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from drake_dock.geometry import X_BO, X_WB_from_planar


class CameraPose(LeafSystem):
    """X_WO = X_WB(x, y, yaw) X_BO, with X_BO of eq. (3.1) and the optical-frame rotation.

    .. pydrake_system::

        name: CameraPose
        input_ports:
        - robot_state (6)
        output_ports:
        - X_WO (RigidTransform)
    """

    def __init__(self):
        super().__init__()
        self._X_BO = X_BO()
        self._state = self.DeclareVectorInputPort("robot_state", 6)
        self.DeclareAbstractOutputPort(
            "X_WO", lambda: AbstractValue.Make(RigidTransform()), self._calc_pose
        )

    def _calc_pose(self, context, output):
        x = self._state.Eval(context)
        output.set_value(X_WB_from_planar(x[0], x[1], x[2]) @ self._X_BO)
