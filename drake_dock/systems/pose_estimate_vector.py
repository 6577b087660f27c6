"""PoseEstimateVector: a station-pose estimate as a loggable vector [x, y, yaw, valid]."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem


class PoseEstimateVector(LeafSystem):
    """Planar (x, y, yaw) of ``X_WS`` and the valid flag, for VectorLogSink and plots.

    .. pydrake_system::

        name: PoseEstimateVector
        input_ports:
        - station_pose (abstract: object with X_WS and valid)
        output_ports:
        - pose (4: x [m], y [m], yaw [rad], valid 0/1)
    """

    def __init__(self):
        super().__init__()
        self._estimate = self.DeclareAbstractInputPort("station_pose", AbstractValue.Make(None))
        self.DeclareVectorOutputPort("pose", 4, self._calc)

    def _calc(self, context, output):
        estimate = self._estimate.Eval(context)
        if estimate is None or not bool(getattr(estimate, "valid", False)):
            output.SetFromVector([np.nan, np.nan, np.nan, 0.0])
            return
        X = estimate.X_WS
        R = X.rotation().matrix()
        p = X.translation()
        output.SetFromVector([p[0], p[1], np.arctan2(R[1, 0], R[0, 0]), 1.0])
