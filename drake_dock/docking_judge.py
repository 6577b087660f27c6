"""Ground-truth docking judge: are the cones mated? (DESIGN.md: lateral <= 1 cm, yaw <= 2 deg,
axial gap <= 5 mm, closing speed <= 5 cm/s at contact), from true geometry, never image error."""

from dataclasses import dataclass

import numpy as np

from drake_dock.station_geometry import DOCKED_OFFSET_M

LATERAL_TOLERANCE_M = 0.01
YAW_TOLERANCE_DEG = 2.0
GAP_TOLERANCE_M = 0.005
CLOSING_SPEED_TOLERANCE_M_S = 0.05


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
