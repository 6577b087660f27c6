"""How near is the robot to what its depth camera saw of the station, and could it still stop
before it (#14: a guard that does not trust the station estimate).

The controller flies to poses computed from the station estimate. When that estimate is wrong
(a registration that slid, a lost track re-registered to a wrong pose) a RETREAT or ALIGN can
fly into the real station at full speed, and only the ground-truth judge would notice. The guard
reads what the camera saw instead: the points of the station clouds, in the map frame, where the
station stays (:func:`merge_seen_points`). Outside DOCK (which touches the station on purpose),
a robot moving toward the nearest of them faster than it could stop before it is a failure for
the supervisor (``AbortReason.STATION_PROXIMITY``): it brakes.
"""

from __future__ import annotations

import math

import numpy as np

from drake_dock.station.contact import probe_tip_offset_m
from drake_dock.vehicle.dynamics import VehicleParams


def merge_seen_points(
    kept_xy: np.ndarray, new_xy: np.ndarray, robot_xy, max_points: int, cell_m: float
) -> np.ndarray:
    """The planar points seen of the station after a new cloud: one point per ``cell_m`` grid
    cell of the union of ``new_xy`` and ``kept_xy`` (N, 2), the new cloud's where it has one
    (it is the fresher), at most ``max_points``: those nearest ``robot_xy``. Points stay where
    they were seen: the guide in front of the station leaves the depth camera's range (closer
    than ``preprocess.depth_min_m``) before the robot reaches it."""
    points = np.concatenate(
        [np.asarray(new_xy, float).reshape(-1, 2), np.asarray(kept_xy, float).reshape(-1, 2)]
    )
    if len(points) == 0:
        return points
    cells = np.floor(points / cell_m).astype(np.int64)
    # One integer per cell (x in the high, y in the low 32 bits): a 1-D unique is ~15x faster
    # than np.unique(axis=0) on the rows, with the same first indices.
    keys = cells[:, 0] * (1 << 32) + (cells[:, 1] & 0xFFFFFFFF)
    _, first = np.unique(keys, return_index=True)
    first = np.sort(first)
    if len(first) > max_points:
        distance = np.linalg.norm(points[first] - np.asarray(robot_xy, float)[:2], axis=1)
        first = np.sort(first[np.argsort(distance, kind="stable")[:max_points]])
    return points[first]


def clearance(points_xy: np.ndarray, x6, vehicle: VehicleParams) -> tuple[float, np.ndarray]:
    """(clearance [m], unit vector (2) from the robot toward the nearest point) of the planar
    points ``points_xy`` (N, 2, map frame) from the robot at ``x6``: the least of the hull
    circle's distance (centre distance less the hull radius, negative when inside) and the
    probe tip's distance. (inf, zeros) without points."""
    points = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    if len(points) == 0:
        return math.inf, np.zeros(2)
    centre = np.array([float(x6[0]), float(x6[1])])
    yaw = float(x6[2])
    tip = centre - probe_tip_offset_m(vehicle) * np.array([math.cos(yaw), math.sin(yaw)])
    to_centre = np.linalg.norm(points - centre, axis=1) - vehicle.hull_radius_m
    to_tip = np.linalg.norm(points - tip, axis=1)
    i_hull, i_tip = int(np.argmin(to_centre)), int(np.argmin(to_tip))
    if to_centre[i_hull] <= to_tip[i_tip]:
        nearest, distance = points[i_hull], float(to_centre[i_hull])
    else:
        nearest, distance = points[i_tip], float(to_tip[i_tip])
    direction = nearest - centre
    norm = float(np.linalg.norm(direction))
    return distance, (direction / norm if norm > 0 else np.zeros(2))


def closing_too_fast(
    distance_m: float,
    direction,
    velocity_xy,
    brake_accel_m_s2: float,
    latency_s: float,
    margin_m: float,
    min_speed_m_s: float,
) -> bool:
    """Is the robot, ``distance_m`` from the nearest seen point in ``direction`` (unit, 2) and
    moving at ``velocity_xy``, closing on it faster than ``min_speed`` and nearer than it needs
    to stop: v^2 / (2 brake_accel) + v latency + margin, v its speed toward the point? False
    without points (inf) or with ``brake_accel`` 0 (off)."""
    if brake_accel_m_s2 <= 0 or not math.isfinite(distance_m):
        return False
    v = float(np.dot(np.asarray(direction, dtype=float), np.asarray(velocity_xy, dtype=float)[:2]))
    if v <= min_speed_m_s:
        return False
    return distance_m < v * v / (2.0 * brake_accel_m_s2) + v * latency_s + margin_m
