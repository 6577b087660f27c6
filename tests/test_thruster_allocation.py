"""ThrusterAllocation through its ports: (3.3)-(3.4), saturation, world rotation, bad input."""

import numpy as np
import pytest

from drake_dock.systems.thruster_allocation import ThrusterAllocation
from drake_dock.vehicle.dynamics import VehicleParams


def _evaluate(u, yaw=0.0, params=None):
    params = params or VehicleParams()
    system = ThrusterAllocation(params)
    context = system.CreateDefaultContext()
    system.GetInputPort("thrust_command").FixValue(context, np.asarray(u, dtype=float))
    system.GetInputPort("robot_state").FixValue(context, [0.0, 0.0, yaw, 0.0, 0.0, 0.0])
    wrench = system.GetOutputPort("body_wrench").Eval(context)
    planar = system.GetOutputPort("planar_wrench_W").Eval(context)
    return wrench, planar


def test_pairs_map_to_force_and_torque_as_in_eq_3_3_and_3_4():
    params = VehicleParams()
    F, l = params.max_thrust_n, params.lever_arm_m
    # Each pair alone: u1, u2 push along +x with opposite torques; u3, u4 along +y.
    expected = {
        0: (F, 0.0, F * l),
        1: (F, 0.0, -F * l),
        2: (0.0, F, F * l),
        3: (0.0, F, -F * l),
    }
    for pair, (fx, fy, tau) in expected.items():
        u = np.zeros(4)
        u[pair] = 1.0
        wrench, _ = _evaluate(u)
        np.testing.assert_allclose(wrench, [fx, fy, tau], atol=1e-12)


def test_command_is_saturated_to_unit_box():
    wrench_big, _ = _evaluate([5.0, 5.0, -7.0, -7.0])
    wrench_one, _ = _evaluate([1.0, 1.0, -1.0, -1.0])
    np.testing.assert_allclose(wrench_big, wrench_one)


def test_world_force_is_body_force_rotated_by_yaw():
    yaw = np.deg2rad(30.0)
    wrench_B, planar = _evaluate([0.5, 0.5, 0.2, 0.0], yaw=yaw)
    magnitude = 2 * 0.5 * VehicleParams().max_thrust_n
    f_B = np.array([magnitude, wrench_B[1]])
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    np.testing.assert_allclose(planar[:2], R @ f_B)
    assert planar[2] == wrench_B[2]  # the yaw torque is the same about the map's z


@pytest.mark.parametrize("u", [[np.nan, 0, 0, 0], [0.0, np.inf, 0.0, 0.0]])
def test_non_finite_command_is_an_error_not_zero_thrust(u):
    with pytest.raises(ValueError, match="non-finite"):
        _evaluate(u)


def test_wrong_size_command_is_rejected():
    from drake_dock.vehicle.dynamics import body_wrench_from_command

    with pytest.raises(ValueError, match="4 entries"):
        body_wrench_from_command(np.zeros(3), VehicleParams())
