"""Contact of the robot's probe cone with the station's funnel: a compliant planar model.

The free-flyer's MultibodyPlant has no contact geometry against the station; these are the only
forces between robot and station, computed in the station frame S in the horizontal plane of
the docking axis (z = ``GUIDE_HEIGHT_M``) and applied where they act, so they carry a yaw torque.

What touches what (numbers for the default geometry, :mod:`drake_dock.station.geometry`, and the
default hull radius 0.15 m):

* the **funnel** (the station's female cone) is the bore ``|y| < r(x)`` with r growing linearly
  from 20 mm at its throat (x_S = 0.11 m, on the stand-off's face) to 60 mm at its mouth
  (x_S = 0.20 m): half-angle 24.0 deg;
* the **probe** (the robot's male cone) runs 0.15 m from the robot's back to a flat tip face of
  radius 12 mm; its tip is L = 0.30 m behind the robot's centre (half-angle 12.4 deg);
* the **seat** is a plane across the bore at x_S = ``DOCKED_OFFSET_M`` - L = 0.158 m, where the
  mated tip sits (bore radius there 41.3 mm, so the tip has 29.3 mm of lateral play). It is not a
  surface of the rendered meshes (their funnel runs on to its throat, 48 mm deeper): it stands
  for the magnets' faces that stop the probe. It acts on the tip face's two edge points, half the
  stiffness each (a flat face on a flat seat), and pushes only (damping while compressing);
* the **funnel wall** pushes each edge point of the tip face that has crossed its side's wall
  back along the wall's inward normal (toward the axis and out of the funnel: the passive
  self-alignment of the guide), with the normal penetration as spring deflection. Because the
  funnel is steeper than the probe, the tip's edge is the first part of the probe to meet the
  wall while |yaw| < 24.0 - 12.4 = 11.6 deg; beyond that the probe's flank would touch the
  mouth's rim first, which is not modelled;
* the **magnet** (``ContactParams.magnet``; the real station has neodymium magnets in both cones,
  thesis ch. 4): a pull of ``magnet_force_n`` at contact falling linearly to zero at
  ``magnet_range_m`` of the tip face's distance to the seat's centre, directed from the probe's
  magnet to the seat's (each sits behind its face, ``magnet_separation_m`` apart when the faces
  touch), so it holds the probe in the seat and draws it toward the axis. Applied at the tip.

Every force acts only while the probe tip's centre is inside the funnel's volume (between throat
and mouth, within the bore's radius): outside the funnel's radius, in front of its mouth or
beyond its throat there is no force at all, at any lateral offset. The two cones' axes lie in
the same horizontal plane (both at the guide's height), so that plane's section is where they
first touch.

Not modelled (a robot can pass through these; the ground-truth judge,
:class:`drake_dock.station.docking.DockingJudge`, ends an episode on the hull or the tip inside
the station's footprint): the hull against the station's frame, stand-off or funnel; the probe's
flank against the funnel's rim or its outside; the camera mast against the fiducial panel;
friction; the probe pushed beyond the funnel's throat. The model has no memory of where the tip
came from: a tip that reached the bore sideways, through the funnel's outside (impossible for the
real wall), is pushed on toward the axis like one that entered by the mouth.
"""

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from drake_dock.station import geometry as sg
from drake_dock.vehicle.dynamics import VehicleParams

# The funnel wall's slope dr/dx and half-angle.
FUNNEL_SLOPE = (sg.GUIDE_MOUTH_RADIUS_M - sg.GUIDE_THROAT_RADIUS_M) / (
    sg.GUIDE_MOUTH_X_M - sg.GUIDE_BASE_X_M
)
FUNNEL_HALF_ANGLE_RAD = math.atan(FUNNEL_SLOPE)
# The farthest a point of the funnel's volume lies from the station origin [m]: a probe tip
# farther than this is outside the funnel (the contact model's quick test).
FUNNEL_REACH_M = math.hypot(
    max(abs(sg.GUIDE_BASE_X_M), abs(sg.GUIDE_MOUTH_X_M)), sg.GUIDE_MOUTH_RADIUS_M
)


@dataclass
class ContactParams:
    """Stiffness [N/m], damping [N s/m] and magnet of the docking interface (module docstring)."""

    # Seat: the total over the tip face (each edge point carries half).
    seat_stiffness_n_m: float = 3000.0
    seat_damping_n_s_m: float = 300.0
    wall_stiffness_n_m: float = 3000.0
    wall_damping_n_s_m: float = 150.0
    # The station's magnet capture (scenario: simulation.magnet_capture).
    magnet: bool = False
    # Magnet pull with the faces touching [N] and the face distance where it has fallen to zero
    # [m] (linear fall-off).
    magnet_force_n: float = 2.0
    magnet_range_m: float = 0.01
    # Distance between the two magnets' centres with the faces touching [m] (each sits behind its
    # face); sets how strongly the pull draws an off-axis tip toward the axis.
    magnet_separation_m: float = 0.005


class ProbeTip(NamedTuple):
    """The centre of the probe's tip face and its velocity, in the station frame S."""

    x: float
    y: float
    vx: float
    vy: float


def probe_tip_offset_m(vehicle: VehicleParams) -> float:
    """Distance from the robot centre to its probe tip along the base's -x [m]."""
    return vehicle.hull_radius_m + sg.PROBE_LENGTH_M


def seat_x_m(vehicle: VehicleParams) -> float:
    """Station-frame x of the seat plane: where the mated probe's tip sits [m]."""
    return sg.DOCKED_OFFSET_M - probe_tip_offset_m(vehicle)


def funnel_radius_m(x_S: float) -> float:
    """Radius of the funnel's bore at station-frame x = x_S [m] (meaningful between the throat
    ``GUIDE_BASE_X_M`` and the mouth ``GUIDE_MOUTH_X_M``)."""
    return sg.GUIDE_THROAT_RADIUS_M + FUNNEL_SLOPE * (x_S - sg.GUIDE_BASE_X_M)


def funnel_clearance_m(tip_x_S: float) -> float:
    """Lateral play of the probe tip's face at station-frame x = tip_x_S inside the funnel [m]."""
    x = min(max(tip_x_S, sg.GUIDE_BASE_X_M), sg.GUIDE_MOUTH_X_M)
    return funnel_radius_m(x) - sg.PROBE_TIP_RADIUS_M


def tip_in_funnel(tip_x_S: float, tip_y_S: float) -> bool:
    """Is the probe tip's centre inside the funnel's volume (between throat and mouth, within
    the bore)?"""
    return sg.GUIDE_BASE_X_M <= tip_x_S <= sg.GUIDE_MOUTH_X_M and abs(tip_y_S) < funnel_radius_m(
        tip_x_S
    )


def tip_near_funnel(x6, station_xy_yaw, vehicle: VehicleParams, margin_m: float) -> bool:
    """Is the probe tip of a robot at ``x6`` (map) within ``margin_m`` of the funnel's volume,
    where the contact model (and the magnet, inside it) can push the robot?"""
    state = sg.state_in_station(x6, station_xy_yaw)
    tip = probe_tip_S(state, probe_tip_offset_m(vehicle))
    if not sg.GUIDE_BASE_X_M - margin_m <= tip.x <= sg.GUIDE_MOUTH_X_M + margin_m:
        return False
    x = min(max(tip.x, sg.GUIDE_BASE_X_M), sg.GUIDE_MOUTH_X_M)
    return abs(tip.y) < funnel_radius_m(x) + margin_m


def probe_tip_S(state_S, tip_offset_m: float) -> ProbeTip:
    """Probe tip of a robot whose planar state in S is ``state_S`` = [x, y, yaw, vx, vy, omega]
    (:func:`drake_dock.station.geometry.state_in_station`); the tip is ``tip_offset_m`` along the
    base's -x."""
    x, y, yaw, vx, vy, omega = (float(v) for v in state_S[:6])
    rx, ry = -tip_offset_m * math.cos(yaw), -tip_offset_m * math.sin(yaw)
    return ProbeTip(x + rx, y + ry, vx - omega * ry, vy + omega * rx)


def contact_wrench_W(x6, station_xy_yaw, vehicle: VehicleParams, params: ContactParams):
    """Planar contact wrench on the robot (fx, fy [N] in the map, yaw torque tau_z [N m] about
    the robot's centre), from the model of the module docstring."""
    L = probe_tip_offset_m(vehicle)
    # Most of an episode the robot is far from the station: its tip (L from its centre) cannot
    # be in the funnel then, and there is no force (the same zeros as the full test below).
    reach = L + FUNNEL_REACH_M
    dx, dy = float(x6[0]) - station_xy_yaw[0], float(x6[1]) - station_xy_yaw[1]
    if dx * dx + dy * dy > reach * reach:
        return np.zeros(3)
    state = sg.state_in_station(x6, station_xy_yaw)
    x_c, y_c, yaw, vx, vy, omega = (float(v) for v in state)
    tip = probe_tip_S(state, L)
    if not tip_in_funnel(tip.x, tip.y):
        return np.zeros(3)
    # Edge points of the tip face: the face is perpendicular to the probe's axis.
    r_tip = sg.PROBE_TIP_RADIUS_M
    ex, ey = -r_tip * math.sin(yaw), r_tip * math.cos(yaw)
    edges = ((tip.x + ex, tip.y + ey), (tip.x - ex, tip.y - ey))

    def velocity(px, py):
        return vx - omega * (py - y_c), vy + omega * (px - x_c)

    f_x = f_y = tau = 0.0

    def apply(px, py, fx, fy):
        nonlocal f_x, f_y, tau
        f_x, f_y = f_x + fx, f_y + fy
        tau += (px - x_c) * fy - (py - y_c) * fx

    seat = seat_x_m(vehicle)
    cos_b, sin_b = math.cos(FUNNEL_HALF_ANGLE_RAD), math.sin(FUNNEL_HALF_ANGLE_RAD)
    for px, py in edges:
        pvx, pvy = velocity(px, py)
        depth = seat - px
        if depth > 0.0:  # seat: pushes out along +x
            push = 0.5 * (
                params.seat_stiffness_n_m * depth - params.seat_damping_n_s_m * min(pvx, 0.0)
            )
            apply(px, py, push, 0.0)
        side = 1.0 if py >= 0.0 else -1.0
        penetration = (side * py - funnel_radius_m(px)) * cos_b  # normal distance into the wall
        if penetration > 0.0 and px <= sg.GUIDE_MOUTH_X_M:
            nx, ny = sin_b, -side * cos_b  # the wall's inward normal
            closing = -(pvx * nx + pvy * ny)
            push = params.wall_stiffness_n_m * penetration
            push += params.wall_damping_n_s_m * max(closing, 0.0)
            apply(px, py, push * nx, push * ny)
    if params.magnet:
        axial = max(tip.x - seat, 0.0)
        distance = math.hypot(axial, tip.y)
        if distance < params.magnet_range_m:
            pull = params.magnet_force_n * (1.0 - distance / params.magnet_range_m)
            dx, dy = -(axial + params.magnet_separation_m), -tip.y
            norm = math.hypot(dx, dy)
            apply(tip.x, tip.y, pull * dx / norm, pull * dy / norm)
    c, s = math.cos(station_xy_yaw[2]), math.sin(station_xy_yaw[2])
    return np.array([c * f_x - s * f_y, s * f_x + c * f_y, tau])


def contact_force_W(x6, station_xy_yaw, vehicle: VehicleParams, params: ContactParams):
    """The force part (fx, fy) [N, map] of :func:`contact_wrench_W`, without its torque."""
    return contact_wrench_W(x6, station_xy_yaw, vehicle, params)[:2]
