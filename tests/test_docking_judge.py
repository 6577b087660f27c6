"""Ground-truth docking judge on hand-made poses, in a rotated station frame."""

import numpy as np
import pytest

from drake_dock.docking_judge import docking_errors
from drake_dock.station_geometry import DOCKED_OFFSET_M, docked_robot_pose_W

STATION = (1.0, -2.0, np.deg2rad(120.0))


def _state_at(dx_S, dy_S, dyaw_deg=0.0, closing=0.0):
    """Robot state offset (dx, dy) in the station frame from the docked pose."""
    c, s = np.cos(STATION[2]), np.sin(STATION[2])
    docked = docked_robot_pose_W(STATION)
    x = docked[0] + c * dx_S - s * dy_S
    y = docked[1] + s * dx_S + c * dy_S
    # Closing = moving along the station's -x.
    return [x, y, docked[2] + np.deg2rad(dyaw_deg), -closing * c, -closing * s, 0.0]


def test_docked_pose_is_mated():
    errors = docking_errors(_state_at(0.0, 0.0), STATION)
    assert errors.mated and errors.failed_criteria() == []
    assert abs(errors.gap_m) < 1e-12 and abs(errors.lateral_m) < 1e-12


@pytest.mark.parametrize(
    "offset, criterion",
    [
        ((0.02, 0.0, 0.0, 0.0), "gap"),
        ((0.0, 0.012, 0.0, 0.0), "lateral"),
        ((0.0, -0.012, 0.0, 0.0), "lateral"),
        ((0.0, 0.0, 2.5, 0.0), "yaw"),
        ((0.0, 0.0, 0.0, 0.06), "closing speed"),
    ],
)
def test_each_tolerance_is_enforced(offset, criterion):
    errors = docking_errors(_state_at(*offset), STATION)
    assert not errors.mated
    assert any(text.startswith(criterion) for text in errors.failed_criteria())


def test_within_tolerances_is_mated_and_signs_are_station_frame():
    errors = docking_errors(_state_at(0.004, 0.008, -1.5, 0.03), STATION)
    assert errors.mated
    assert errors.lateral_m == pytest.approx(0.008)
    assert errors.yaw_deg == pytest.approx(-1.5)
    assert errors.closing_speed_m_s == pytest.approx(0.03)
    assert errors.gap_m == pytest.approx(0.004)


def test_far_away_robot_is_not_in_contact():
    errors = docking_errors(_state_at(1.0, 0.0), STATION)
    assert not errors.in_contact
    assert errors.gap_m == pytest.approx(1.0)
    assert DOCKED_OFFSET_M > 0
