"""OracleStationPose: the TRUE station pose as a valid estimate (ablations and control tuning only).

Not part of the docking system: it replaces GO-ICP + GICP when one wants to separate control
behaviour from perception errors (``build_diagram(..., oracle_station_pose=True)``).
"""

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from drake_dock.perception.pose_estimate import StationPoseEstimate


class OracleStationPose(LeafSystem):
    """Constant output: a valid :class:`StationPoseEstimate` at the true X_WS.

    .. pydrake_system::

        name: OracleStationPose
        output_ports:
        - station_pose_estimate (StationPoseEstimate)
    """

    def __init__(self, X_WS):
        super().__init__()
        self._estimate = StationPoseEstimate(
            X_WS=X_WS,
            fitness=1.0,
            inlier_rmse_m=0.0,
            converged=True,
            valid=True,
            timestamp_s=0.0,
            source="oracle",
            goicp_runtime_s=float("nan"),
        )
        self.DeclareAbstractOutputPort(
            "station_pose_estimate", lambda: AbstractValue.Make(self._estimate), self._calc
        )

    def _calc(self, context, output):
        self._estimate.timestamp_s = context.get_time()
        output.set_value(self._estimate)

    def goicp_runtime_s(self, root_context) -> float | None:
        return None
