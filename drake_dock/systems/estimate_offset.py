"""EstimateOffset: the ``estimate_offset`` fault, a wrong station pose that passes every check.

A registration can be wrong and still fit (a twin of a near-symmetric view, a cloud mixed with
clutter). Its pose then reaches the supervisor and the controller as a valid estimate, and only a
guard that does not trust the estimate (:mod:`drake_dock.systems.proximity_guard`) stands between
the robot and the station. This system makes such an estimate on purpose: while the fault is on,
the valid estimates leave it with X_WS moved by the fault's offset (dx, dy, dyaw) in the
estimated station frame, everything else (fitness, validity, timestamps) as it came.
"""

import dataclasses

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import LeafSystem

from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.sim.faults import active


def offset_transform(offset) -> RigidTransform:
    """X_SS' of a planar offset (dx [m], dy [m], dyaw [rad]) in the station frame."""
    dx, dy, dyaw = (float(v) for v in offset)
    return RigidTransform(RollPitchYaw(0.0, 0.0, dyaw), [dx, dy, 0.0])


class EstimateOffset(LeafSystem):
    """Passes the station-pose estimate on, moved by the active ``estimate_offset`` faults.

    .. pydrake_system::

        name: EstimateOffset
        input_ports:
        - station_pose_estimate (StationPoseEstimate)
        output_ports:
        - station_pose_estimate (StationPoseEstimate)

    Invalid estimates pass unchanged (their pose is not used). Offsets of faults on at the same
    time compose in the scenario's order.
    """

    def __init__(self, faults):
        super().__init__()
        self._faults = tuple(f for f in faults if f.kind == "estimate_offset")
        self._input = self.DeclareAbstractInputPort(
            "station_pose_estimate", AbstractValue.Make(StationPoseEstimate())
        )
        self.DeclareAbstractOutputPort(
            "station_pose_estimate",
            lambda: AbstractValue.Make(StationPoseEstimate()),
            self._calc,
        )

    def _calc(self, context, output):
        estimate = self._input.Eval(context)
        on = active(self._faults, "estimate_offset", context.get_time())
        if not on or not estimate.valid:
            output.set_value(estimate)
            return
        X_WS = estimate.X_WS
        for fault in on:
            X_WS = X_WS @ offset_transform(fault.offset)
        output.set_value(dataclasses.replace(estimate, X_WS=X_WS))
