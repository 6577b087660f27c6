"""Ground-truth docking judge: are the cones mated? (DESIGN.md: lateral <= 1 cm, yaw <= 2 deg,
axial gap <= 5 mm, closing speed <= 5 cm/s at contact), from true geometry, never image error."""

from dataclasses import dataclass

import numpy as np

from drake_dock.station_geometry import DOCKED_OFFSET_M

LATERAL_TOLERANCE_M = 0.01
YAW_TOLERANCE_DEG = 2.0
GAP_TOLERANCE_M = 0.005
CLOSING_SPEED_TOLERANCE_M_S = 0.05
# Docking is declared once the cones have stayed mated this long [s] (a dock that bounces off
# is not a dock); the steady-state window of the metrics is the 2 s before that moment.
DOCKED_DWELL_S = 2.0


@dataclass(frozen=True)
class DockingErrors:
    """The robot's docking errors relative to the mated pose, in the station frame."""

    # Offset across the docking axis [m] (station y).
    lateral_m: float
    # Yaw error to the station's heading [deg].
    yaw_deg: float
    # Axial gap to the mated position [m]; <= 0 once the probe has reached its seat.
    gap_m: float
    # Speed toward the station along its axis [m/s] (positive when closing).
    closing_speed_m_s: float

    @property
    def in_contact(self) -> bool:
        """The cones touch: the axial gap is within tolerance (or closed)."""
        return self.gap_m <= GAP_TOLERANCE_M

    @property
    def mated(self) -> bool:
        """Contact with every tolerance met: docked."""
        return (
            self.in_contact
            and abs(self.lateral_m) <= LATERAL_TOLERANCE_M
            and abs(self.yaw_deg) <= YAW_TOLERANCE_DEG
            and self.closing_speed_m_s <= CLOSING_SPEED_TOLERANCE_M_S
        )

    def failed_criteria(self) -> list[str]:
        """Names of the tolerances that are not met (empty when mated)."""
        failed = []
        if not self.in_contact:
            failed.append(f"gap {1000 * self.gap_m:.1f} mm")
        if abs(self.lateral_m) > LATERAL_TOLERANCE_M:
            failed.append(f"lateral {1000 * self.lateral_m:.1f} mm")
        if abs(self.yaw_deg) > YAW_TOLERANCE_DEG:
            failed.append(f"yaw {self.yaw_deg:.2f} deg")
        if self.closing_speed_m_s > CLOSING_SPEED_TOLERANCE_M_S:
            failed.append(f"closing speed {100 * self.closing_speed_m_s:.1f} cm/s")
        return failed


def docking_errors(robot_x6, station_xy_yaw) -> DockingErrors:
    """Docking errors of the planar robot state x6 against the true station pose (x, y, yaw)."""
    x6 = np.asarray(robot_x6, dtype=float)
    sx, sy, syaw = station_xy_yaw
    c, s = np.cos(syaw), np.sin(syaw)
    dx, dy = x6[0] - sx, x6[1] - sy
    x_S, y_S = c * dx + s * dy, -s * dx + c * dy
    vx_S = c * x6[3] + s * x6[4]
    yaw_error = np.arctan2(np.sin(x6[2] - syaw), np.cos(x6[2] - syaw))
    return DockingErrors(
        lateral_m=float(y_S),
        yaw_deg=float(np.degrees(yaw_error)),
        gap_m=float(x_S - DOCKED_OFFSET_M),
        closing_speed_m_s=float(-vx_S),
    )


class DockingJudge:
    """Follows the ground truth over an episode: contact, mated dwell, or a failed contact.

    Feed :meth:`update` with (time, x6) at every step; ``docked_time_s`` is set once the cones have
    been mated for :data:`DOCKED_DWELL_S`; ``failure`` is set on a first contact that is too fast or
    misaligned (the probe would hit the funnel wall or bounce).
    """

    def __init__(self, station_xy_yaw, dwell_s: float = DOCKED_DWELL_S):
        self._station = station_xy_yaw
        self._dwell_s = dwell_s
        self.first_contact: DockingErrors | None = None
        self.first_contact_time_s: float | None = None
        self.mated_since_s: float | None = None
        self.docked_time_s: float | None = None
        self.failure: str | None = None

    @property
    def finished(self) -> bool:
        return self.docked_time_s is not None or self.failure is not None

    def update(self, t: float, x6) -> DockingErrors:
        errors = docking_errors(x6, self._station)
        if self.finished:
            return errors
        if errors.in_contact and self.first_contact is None:
            self.first_contact, self.first_contact_time_s = errors, t
            if not errors.mated:
                kind = (
                    "hard_contact"
                    if errors.closing_speed_m_s > CLOSING_SPEED_TOLERANCE_M_S
                    else "contact_misaligned"
                )
                self.failure = f"{kind}: " + ", ".join(errors.failed_criteria())
                return errors
        # Speed is judged at contact; while seated only the pose tolerances must keep holding.
        seated = (
            errors.in_contact
            and abs(errors.lateral_m) <= LATERAL_TOLERANCE_M
            and abs(errors.yaw_deg) <= YAW_TOLERANCE_DEG
        )
        if seated and self.first_contact is not None:
            if self.mated_since_s is None:
                self.mated_since_s = t
            if t - self.mated_since_s >= self._dwell_s:
                self.docked_time_s = t
        else:
            self.mated_since_s = None
        return errors
