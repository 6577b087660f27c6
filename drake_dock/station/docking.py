"""When is the robot docked? The docking tolerances (one home for the supervisor, which applies
them to its estimate, and the ground-truth judge) and the judge itself: the cones mated, from
true geometry, never from image error (docs/architecture.md).

The contact window (geometry of :mod:`drake_dock.station.contact`, default robot): the cones
touch when the probe tip's centre is inside the funnel's bore and the axial gap to the mated
position is within [``min_gap_m``, ``gap_m``] = [-5 mm, +5 mm]. The upper bound is the docking
tolerance on the gap (docs/architecture.md); the lower bound lies beyond anything a contact the
judge accepts can press the compliant seat (3000 N/m): full axial thrust (3 N) and the magnet
(2 N) compress it 1.7 mm at rest, and a 5 cm/s contact with both pushing 2.6 mm at its peak
(tests/test_docking_contact.py). Deeper means the probe has gone through the seat: the real
interface is rigid there, and in the model only a contact faster than about 12 cm/s gets there;
the funnel's throat (the stand-off's face) lies 48 mm below the seat. That is not contact but a
failure (``through_seat``). A robot beside the station (tip outside the bore) is never in
contact, whatever its gap.
"""

import math
from dataclasses import dataclass

import numpy as np

from drake_dock.station import geometry as sg
from drake_dock.station.contact import (
    FUNNEL_REACH_M,
    probe_tip_offset_m,
    probe_tip_S,
    tip_in_funnel,
)
from drake_dock.vehicle.dynamics import VehicleParams


@dataclass
class DockingTolerances:
    """The cones are mated when, at contact, every error is within these (scenario key
    ``docking``)."""

    # Offset across the docking axis [m].
    lateral_m: float = 0.01
    # Yaw error to the station's heading [deg].
    yaw_deg: float = 2.0
    # Axial gap to the mated position [m]: the upper bound of the contact window.
    gap_m: float = 0.005
    # Lower bound of the contact window [m] (negative: the seat pressed in); below it the probe
    # has gone through the seat (module docstring).
    min_gap_m: float = -0.005
    # Speed of the probe tip relative to the station at contact [m/s], every planar direction
    # (closing and lateral, the robot's rotation included).
    closing_speed_m_s: float = 0.05
    # Docking is declared once the cones have stayed mated this long [s] (a dock that bounces
    # off is not a dock).
    dwell_s: float = 2.0


# Station parts the hull or the probe tip can hit that the contact model does not push back
# (station.contact: not modelled), as (name, convex polygon in S (x, y) [m]).
_HALF_W, _HALF_D = sg.FRAME_WIDTH_M / 2, sg.FRAME_DEPTH_M / 2
_SO_X, _SO_Y = sg.GUIDE_STANDOFF.centre[0], sg.GUIDE_STANDOFF.centre[1]
_SO_HX, _SO_HY = sg.GUIDE_STANDOFF.size[0] / 2, sg.GUIDE_STANDOFF.size[1] / 2
STATION_FOOTPRINT_S = (
    ("frame", ((-_HALF_D, -_HALF_W), (_HALF_D, -_HALF_W), (_HALF_D, _HALF_W), (-_HALF_D, _HALF_W))),
    (
        "guide stand-off",
        (
            (_SO_X - _SO_HX, _SO_Y - _SO_HY),
            (_SO_X + _SO_HX, _SO_Y - _SO_HY),
            (_SO_X + _SO_HX, _SO_Y + _SO_HY),
            (_SO_X - _SO_HX, _SO_Y + _SO_HY),
        ),
    ),
    (
        "funnel",
        (
            (sg.GUIDE_BASE_X_M, -sg.GUIDE_THROAT_RADIUS_M),
            (sg.GUIDE_MOUTH_X_M, -sg.GUIDE_MOUTH_RADIUS_M),
            (sg.GUIDE_MOUTH_X_M, sg.GUIDE_MOUTH_RADIUS_M),
            (sg.GUIDE_BASE_X_M, sg.GUIDE_THROAT_RADIUS_M),
        ),
    ),
)


def _bounding_circle(parts) -> tuple[float, float, float]:
    """(x, y, radius) [m] of a circle in S that holds every vertex of ``parts``' polygons (the
    centre of their bounding box and the farthest vertex from it)."""
    vertices = np.array([vertex for _, polygon in parts for vertex in polygon], dtype=float)
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    radius = float(np.max(np.linalg.norm(vertices - centre, axis=1)))
    return float(centre[0]), float(centre[1]), radius


# A circle around the whole footprint: a point farther than its radius from its centre is outside
# every part, and at least (distance - radius) from each (the polygons are convex, inside it).
FOOTPRINT_CIRCLE_S = _bounding_circle(STATION_FOOTPRINT_S)


def _distance_to_polygon(x: float, y: float, polygon) -> float:
    """Distance from (x, y) to a convex polygon (counter-clockwise vertices); 0 inside."""
    inside, best = True, math.inf
    for (ax, ay), (bx, by) in zip(polygon, polygon[1:] + polygon[:1]):
        ex, ey = bx - ax, by - ay
        if ex * (y - ay) - ey * (x - ax) < 0.0:
            inside = False
        t = min(max(((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey), 0.0), 1.0)
        best = min(best, math.hypot(x - ax - t * ex, y - ay - t * ey))
    return 0.0 if inside else best


def station_collision(state_S, vehicle: VehicleParams, tip_in_bore: bool) -> str | None:
    """The station part that the hull (a circle of the hull's radius) overlaps, or that the
    probe tip is inside of while not in the funnel's bore; None when clear. Parts are looked at
    only when the hull or the tip reaches the footprint's bounding circle (FOOTPRINT_CIRCLE_S):
    what the judge asks at every step while the robot is away."""
    x, y = float(state_S[0]), float(state_S[1])
    cx, cy, radius = FOOTPRINT_CIRCLE_S
    if math.hypot(x - cx, y - cy) - radius < vehicle.hull_radius_m:
        for name, polygon in STATION_FOOTPRINT_S:
            if _distance_to_polygon(x, y, polygon) < vehicle.hull_radius_m:
                return f"hull against the {name}"
    if not tip_in_bore:
        tip = probe_tip_S(state_S, probe_tip_offset_m(vehicle))
        if math.hypot(tip.x - cx, tip.y - cy) > radius:
            return None
        for name, polygon in STATION_FOOTPRINT_S:
            if _distance_to_polygon(tip.x, tip.y, polygon) == 0.0:
                return f"probe tip inside the {name}"
    return None


@dataclass(frozen=True)
class DockingErrors:
    """The robot's docking errors relative to the mated pose, in the station frame."""

    # Offset of the robot's centre across the docking axis [m] (station y).
    lateral_m: float
    # Yaw error to the station's heading [deg].
    yaw_deg: float
    # Axial gap to the mated position [m]; <= 0 once the probe has reached its seat.
    gap_m: float
    # The probe tip's speed toward the station along its axis [m/s] (positive when closing).
    closing_speed_m_s: float
    # The probe tip's speed across the axis [m/s] (station y).
    lateral_speed_m_s: float
    # The probe tip's offset across the axis [m] (station y).
    tip_lateral_m: float
    # Is the probe tip's centre inside the funnel's volume (station.contact.tip_in_funnel)?
    probe_in_funnel: bool
    # The station part the robot overlaps (station_collision), or None.
    collision: str | None = None

    @property
    def contact_speed_m_s(self) -> float:
        """The probe tip's planar speed relative to the station [m/s]."""
        return math.hypot(self.closing_speed_m_s, self.lateral_speed_m_s)

    def in_contact(self, tolerances: DockingTolerances) -> bool:
        """The cones touch: the tip in the funnel's bore, the gap within the contact window."""
        return self.probe_in_funnel and tolerances.min_gap_m <= self.gap_m <= tolerances.gap_m

    def through_seat(self, tolerances: DockingTolerances) -> bool:
        """The tip in the funnel's bore, pushed deeper than the contact window."""
        return self.probe_in_funnel and self.gap_m < tolerances.min_gap_m

    def aligned(self, tolerances: DockingTolerances) -> bool:
        """Lateral offset and yaw within tolerance."""
        lateral, yaw = abs(self.lateral_m), abs(self.yaw_deg)
        return lateral <= tolerances.lateral_m and yaw <= tolerances.yaw_deg

    def too_fast(self, tolerances: DockingTolerances) -> bool:
        """The probe tip moves faster than the contact speed tolerance, in any direction."""
        return self.contact_speed_m_s > tolerances.closing_speed_m_s

    def mated(self, tolerances: DockingTolerances) -> bool:
        """Contact with every tolerance met: docked."""
        return (
            self.in_contact(tolerances)
            and self.aligned(tolerances)
            and not self.too_fast(tolerances)
        )

    def failed_criteria(self, tolerances: DockingTolerances) -> list[str]:
        """Names of the tolerances that are not met (empty when mated)."""
        failed = []
        if not self.probe_in_funnel:
            failed.append(f"probe outside the funnel (tip {1000 * self.tip_lateral_m:.1f} mm)")
        if not tolerances.min_gap_m <= self.gap_m <= tolerances.gap_m:
            failed.append(
                f"gap {1000 * self.gap_m:.1f} mm (window {1000 * tolerances.min_gap_m:.0f}"
                f" to {1000 * tolerances.gap_m:.0f} mm)"
            )
        if abs(self.lateral_m) > tolerances.lateral_m:
            failed.append(f"lateral {1000 * self.lateral_m:.1f} mm")
        if abs(self.yaw_deg) > tolerances.yaw_deg:
            failed.append(f"yaw {self.yaw_deg:.2f} deg")
        if self.too_fast(tolerances):
            failed.append(
                f"contact speed {100 * self.contact_speed_m_s:.1f} cm/s (closing"
                f" {100 * self.closing_speed_m_s:.1f}, lateral"
                f" {100 * self.lateral_speed_m_s:.1f})"
            )
        return failed


def docking_errors(robot_x6, station_xy_yaw, vehicle: VehicleParams | None = None) -> DockingErrors:
    """Docking errors of the planar robot state x6 against the true station pose (x, y, yaw);
    the probe's tip and the hull from ``vehicle`` (default: the thesis's vehicle)."""
    vehicle = vehicle or _DEFAULT_VEHICLE
    state = sg.state_in_station(robot_x6, station_xy_yaw)
    tip = probe_tip_S(state, probe_tip_offset_m(vehicle))
    in_bore = tip_in_funnel(tip.x, tip.y)
    return DockingErrors(
        lateral_m=float(state[1]),
        yaw_deg=float(np.degrees(state[2])),
        gap_m=float(state[0] - sg.DOCKED_OFFSET_M),
        closing_speed_m_s=-tip.vx,
        lateral_speed_m_s=tip.vy,
        tip_lateral_m=tip.y,
        probe_in_funnel=in_bore,
        collision=station_collision(state, vehicle, in_bore),
    )


_DEFAULT_VEHICLE = VehicleParams()


# A contact ends when the probe has left the bore or backed this far beyond the contact window
# [m]: a retry, not a bounce (a bounce stays one contact, judged at its first touch).
SEPARATION_M = 0.02


@dataclass
class ContactEvent:
    """One contact of the cones, from the first touch to the separation."""

    # When it began [s] and the errors at that first touch.
    start_s: float
    errors: DockingErrors
    # Every tolerance met at the first touch (only such a contact can become a dock).
    accepted: bool
    # The robot was attempting to mate (the supervisor in DOCK) when it touched.
    mating_attempt: bool
    # Why it was rejected ("hard_contact: ..." or "contact_misaligned: ..."), "" if accepted.
    why: str = ""
    # When the cones separated again [s] (None: still touching).
    end_s: float | None = None


class DockingJudge:
    """Follows the ground truth over an episode: contacts, the mated dwell, or a failure.

    Feed :meth:`update` with (time, x6) at every step, and whether the robot is attempting to
    mate (the supervisor in DOCK). A contact begins with the first sample that has the probe tip
    in the funnel's bore and the gap at or below the window's top (a sample already through the
    window counts too: a contact too fast for the sampling) and ends when the probe has left the
    bore or backed off ``SEPARATION_M`` beyond the window. A contact is accepted when every
    tolerance holds at its first touch; a rejected one (too fast in any direction:
    ``hard_contact``, misaligned: ``contact_misaligned``) is a missed mating, and the robot may
    back off and try again. ``docked_time_s`` is set once an accepted contact has stayed mated
    (in the window, aligned) for the tolerances' dwell. ``failure`` is set, and ends the
    judging, on the probe through the seat (``through_seat``) and on the robot inside the
    station's footprint, which the contact model cannot stop (``station_collision``).
    """

    def __init__(
        self,
        station_xy_yaw,
        tolerances: DockingTolerances | None = None,
        vehicle: VehicleParams | None = None,
    ):
        self._station = station_xy_yaw
        self.tolerances = tolerances or DockingTolerances()
        self._vehicle = vehicle
        self.contacts: list[ContactEvent] = []
        self.mated_since_s: float | None = None
        self.docked_time_s: float | None = None
        self.failure: str | None = None
        # Beyond this distance of the station's origin [m] the robot touches nothing: the probe
        # tip (probe_tip_offset_m from the centre) beyond the funnel's reach, the hull and the
        # tip beyond the footprint's bounding circle.
        tip = probe_tip_offset_m(vehicle or _DEFAULT_VEHICLE)
        hull = (vehicle or _DEFAULT_VEHICLE).hull_radius_m
        cx, cy, radius = FOOTPRINT_CIRCLE_S
        footprint = math.hypot(cx, cy) + radius + max(hull, tip)
        self._reach_m = max(footprint, FUNNEL_REACH_M + tip) + 0.01

    @property
    def station_xy_yaw(self):
        """The station pose the judge measures against (x, y, yaw)."""
        return self._station

    def move_station(self, station_xy_yaw) -> None:
        """The station now stands at (x, y, yaw) (a station_bump fault moved it)."""
        self._station = tuple(float(v) for v in station_xy_yaw)

    @property
    def finished(self) -> bool:
        return self.docked_time_s is not None or self.failure is not None

    def _out_of_reach(self, x6) -> bool:
        """Is the robot's centre further from the station's origin than any contact, seat or
        collision allows?"""
        return math.hypot(x6[0] - self._station[0], x6[1] - self._station[1]) > self._reach_m

    @property
    def first_contact(self) -> DockingErrors | None:
        return self.contacts[0].errors if self.contacts else None

    @property
    def first_contact_time_s(self) -> float | None:
        return self.contacts[0].start_s if self.contacts else None

    @property
    def missed_contacts(self) -> list[ContactEvent]:
        """The rejected contacts (missed matings)."""
        return [c for c in self.contacts if not c.accepted]

    @property
    def unsafe_contacts(self) -> list[ContactEvent]:
        """Contacts too fast while the robot was not attempting to mate."""
        return [
            c for c in self.contacts if not c.mating_attempt and c.errors.too_fast(self.tolerances)
        ]

    def update(self, t: float, x6, mating_attempt: bool = True) -> DockingErrors | None:
        """Judge the sample (time, x6); the docking errors, or None when the robot is too far
        from the station to touch it and no contact is open (nothing to judge; the update most
        steps of an episode make)."""
        if not self.finished and self._out_of_reach(x6):
            current = self.contacts[-1] if self.contacts else None
            if current is None or current.end_s is not None:
                self.mated_since_s = None
                return None
        errors = docking_errors(x6, self._station, self._vehicle)
        tol = self.tolerances
        if self.finished:
            return errors
        if errors.collision is not None:
            self.failure = f"station_collision: {errors.collision}"
            return errors
        touching = errors.in_contact(tol) or errors.through_seat(tol)
        current = self.contacts[-1] if self.contacts and self.contacts[-1].end_s is None else None
        if current is not None and not touching:
            if not errors.probe_in_funnel or errors.gap_m > tol.gap_m + SEPARATION_M:
                current.end_s, current = t, None
        if touching and current is None:
            accepted = errors.mated(tol) and not errors.through_seat(tol)
            why = ""
            if not accepted and not errors.through_seat(tol):
                kind = "hard_contact" if errors.too_fast(tol) else "contact_misaligned"
                why = f"{kind}: " + ", ".join(errors.failed_criteria(tol))
            current = ContactEvent(t, errors, accepted, bool(mating_attempt), why)
            self.contacts.append(current)
        if errors.through_seat(tol):
            self.failure = (
                f"through_seat: gap {1000 * errors.gap_m:.1f} mm, below the contact window"
                f" ({1000 * tol.min_gap_m:.0f} mm)"
            )
            if current.start_s == t and errors.too_fast(tol):
                self.failure += f", contact speed {100 * errors.contact_speed_m_s:.1f} cm/s"
            return errors
        # Speed is judged at contact; while seated only the pose tolerances must keep holding.
        seated = errors.in_contact(tol) and errors.aligned(tol)
        if seated and current is not None and current.accepted:
            if self.mated_since_s is None:
                self.mated_since_s = t
            if t - self.mated_since_s >= tol.dwell_s:
                self.docked_time_s = t
        else:
            self.mated_since_s = None
        return errors
