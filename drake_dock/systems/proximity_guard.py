"""ProximityGuard: how near the robot is to what the depth camera saw: the station and every
other obstacle left after the floor and walls are removed."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from drake_dock.control.proximity import clearance, merge_seen_points
from drake_dock.perception.preprocess import StationCloud
from drake_dock.vehicle.dynamics import VehicleParams

# Points kept (the nearest to the robot when more were seen) [-], one per grid cell [m].
MAX_POINTS = 600
CELL_M = 0.01


class ProximityGuard(LeafSystem):
    """The clearance of the robot from the station clouds seen and the direction to their
    nearest point (:func:`drake_dock.control.proximity.clearance`), for the supervisor's
    braking test near the station (``station_proximity``, ``control.supervisor.proximity_*``).

    .. pydrake_system::

        name: ProximityGuard
        input_ports:
        - station_cloud (StationCloud)
        - robot_state (6)
        output_ports:
        - proximity (3: clearance [m] (inf: no cloud yet), unit vector x, y toward the
          nearest point)

    Every ``period_s`` the planar points of a new cloud (:func:`seen_points_xy`: the station's
    and the other obstacles': a wrong estimate can also mean a wrong cluster was taken for the
    station, envelope seed 41) join the kept ones
    (:func:`~drake_dock.control.proximity.merge_seen_points`: one per CELL_M cell, the newest,
    at most MAX_POINTS nearest the robot). The station does not move in the map, so the points
    stay where they were seen while the robot turns away from them or comes too close for the
    depth camera: the funnel's mouth leaves the cloud when the probe is ~0.3 m from it (sim.yaml,
    ``depth_min_m`` 0.15 m), and a guard that kept only the last cloud measured its clearance
    from the panel behind it, 9 cm too far. The output is computed from the kept points and the
    current robot state.
    """

    def __init__(self, vehicle: VehicleParams, period_s: float):
        super().__init__()
        self._vehicle = vehicle
        self._cloud = self.DeclareAbstractInputPort(
            "station_cloud", AbstractValue.Make(StationCloud())
        )
        self._state = self.DeclareVectorInputPort("robot_state", 6)
        # [count, timestamp of the cloud kept, x0, y0, x1, y1, ...]
        self._kept = self.DeclareDiscreteState(
            np.concatenate([[0.0, -np.inf], np.zeros(2 * MAX_POINTS)])
        )
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "proximity",
            3,
            self._calc,
            prerequisites_of_calc={self.xd_ticket(), self._state.ticket()},
        )

    def _update(self, context, discrete_state):
        if not self._cloud.HasValue(context):
            return
        cloud = self._cloud.Eval(context)
        kept = context.get_discrete_state(self._kept).get_value()
        seen = seen_points_xy(cloud)
        if len(seen) == 0 or cloud.timestamp_s == kept[1]:
            return
        points = merge_seen_points(
            self.kept_points(context),
            seen,
            self._state.Eval(context)[:2],
            MAX_POINTS,
            CELL_M,
        )
        new = np.zeros_like(kept)
        new[0], new[1] = len(points), cloud.timestamp_s
        new[2 : 2 + 2 * len(points)] = points.reshape(-1)
        discrete_state.get_mutable_vector(self._kept).SetFromVector(new)

    def kept_points(self, context) -> np.ndarray:
        """(N, 2) the planar points kept."""
        kept = context.get_discrete_state(self._kept).get_value()
        return kept[2 : 2 + 2 * int(kept[0])].reshape(-1, 2)

    def _calc(self, context, output):
        distance, direction = clearance(
            self.kept_points(context), self._state.Eval(context), self._vehicle
        )
        output.SetFromVector([distance, direction[0], direction[1]])


def seen_points_xy(cloud: StationCloud) -> np.ndarray:
    """(N, 2) planar points of a cloud the guard keeps clear of: the station's (when the cloud
    is valid) and every other obstacle the preprocessing left (``obstacle_points_W``)."""
    parts = [np.asarray(cloud.obstacle_points_W, dtype=float).reshape(-1, 3)[:, :2]]
    if cloud.valid:
        parts.append(np.asarray(cloud.points_W, dtype=float).reshape(-1, 3)[:, :2])
    return np.concatenate(parts)
