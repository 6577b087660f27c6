"""The docking interface: seat, funnel wall and magnet forces against a geometric computation of
their own (from the rendered meshes, models/meshes/*.obj), and robots meeting the seat.

The reference here reads the funnel's bore and the probe's tip ring from the meshes the renderer
draws and builds the expected forces from them: the tip ring's two edge points in the plane of
the axes, each pressed into the seat plane (where the mated tip sits) with half the seat's
stiffness, and into the funnel's wall along its normal.
"""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_dock.config.scenario import Scenario
from drake_dock.diagram.sim_robot import SimulatedRobot
from drake_dock.station.contact import (
    ContactParams,
    contact_force_W,
    contact_wrench_W,
    funnel_clearance_m,
)
from drake_dock.station.docking import DockingJudge, DockingTolerances, docking_errors
from drake_dock.station.geometry import DOCKED_OFFSET_M, GUIDE_MOUTH_X_M
from drake_dock.systems.docking_contact import DockingContact
from drake_dock.util.paths import MODELS_DIR
from drake_dock.vehicle.dynamics import VehicleParams

STATION = (0.0, 0.0, 0.0)
ROTATED = (0.7, -1.2, np.deg2rad(-65.0))


def _rings(name):
    """(x, radius) of the two rings of a frustum mesh, smaller x first."""
    vertices = [
        [float(v) for v in line.split()[1:4]]
        for line in (MODELS_DIR / "meshes" / name).read_text().splitlines()
        if line.startswith("v ")
    ]
    v = np.array(vertices)
    rings = {}
    for x, y, z in v:
        if math.hypot(y, z) > 1e-9:  # not the cap centres
            rings.setdefault(round(x, 5), math.hypot(y, z))
    return sorted(rings.items())


(THROAT_X, THROAT_R), (MOUTH_X, MOUTH_R) = _rings("station_guide.obj")
(PROBE_TIP_X_B, PROBE_TIP_R), _ = _rings("robot_probe.obj")
L = -PROBE_TIP_X_B  # the tip behind the robot's centre
SEAT_X = DOCKED_OFFSET_M - L
BETA = math.atan((MOUTH_R - THROAT_R) / (MOUTH_X - THROAT_X))


def bore_radius(x):
    return THROAT_R + (MOUTH_R - THROAT_R) * (x - THROAT_X) / (MOUTH_X - THROAT_X)


def expected_wrench_S(x, y, yaw, params):
    """The reference wrench (fx, fy, tau) in S of a robot at rest at (x, y, yaw) in S."""
    tip = np.array([x - L * math.cos(yaw), y - L * math.sin(yaw)])
    inside = THROAT_X <= tip[0] <= MOUTH_X and abs(tip[1]) < bore_radius(tip[0])
    if not inside:
        return np.zeros(3)
    across = PROBE_TIP_R * np.array([-math.sin(yaw), math.cos(yaw)])
    total = np.zeros(3)
    for edge in (tip + across, tip - across):
        forces = []
        if edge[0] < SEAT_X:
            forces.append(np.array([0.5 * params.seat_stiffness_n_m * (SEAT_X - edge[0]), 0.0]))
        side = math.copysign(1.0, edge[1])
        depth = (abs(edge[1]) - bore_radius(edge[0])) * math.cos(BETA)
        if depth > 0 and edge[0] <= MOUTH_X:
            normal = np.array([math.sin(BETA), -side * math.cos(BETA)])
            forces.append(params.wall_stiffness_n_m * depth * normal)
        for f in forces:
            r = edge - np.array([x, y])
            total += [f[0], f[1], r[0] * f[1] - r[1] * f[0]]
    return total


def _x6(station, x_S, y_S, yaw_S=0.0, v_S=(0.0, 0.0), omega=0.0):
    c, s = math.cos(station[2]), math.sin(station[2])
    return [
        station[0] + c * x_S - s * y_S,
        station[1] + s * x_S + c * y_S,
        station[2] + yaw_S,
        c * v_S[0] - s * v_S[1],
        s * v_S[0] + c * v_S[1],
        omega,
    ]


def _wrench_S(station, x_S, y_S, yaw_S=0.0, params=None, **kw):
    w = contact_wrench_W(
        _x6(station, x_S, y_S, yaw_S, **kw), station, VehicleParams(), params or ContactParams()
    )
    c, s = math.cos(station[2]), math.sin(station[2])
    return np.array([c * w[0] + s * w[1], -s * w[0] + c * w[1], w[2]])


def test_the_reference_reads_the_interface_from_the_meshes():
    assert (THROAT_X, THROAT_R, MOUTH_X, MOUTH_R) == pytest.approx((0.11, 0.02, 0.20, 0.06))
    assert (L, PROBE_TIP_R) == pytest.approx((0.30, 0.012))
    assert math.degrees(BETA) == pytest.approx(23.96, abs=0.01)


LATERAL = [0.0, 0.01, -0.02, 0.028, -0.031, 0.036, -0.04, 0.045, 0.06, -0.1, 0.3, -1.0]
GAPS = [0.06, 0.02, 0.004, 0.0, -0.002, -0.01, -0.047, -0.06, -0.3, -0.6]


@pytest.mark.parametrize("station", [STATION, ROTATED])
@pytest.mark.parametrize("yaw_deg", [0.0, 3.0, -8.0])
def test_forces_match_the_geometry_and_vanish_outside_the_cone(station, yaw_deg):
    yaw, params = math.radians(yaw_deg), ContactParams()
    inside_with_wall = outside = 0
    for gap in GAPS:
        for lateral in LATERAL:
            x = DOCKED_OFFSET_M + gap
            got = _wrench_S(station, x, lateral, yaw)
            want = expected_wrench_S(x, lateral, yaw, params)
            np.testing.assert_allclose(got, want, atol=1e-9, err_msg=f"{gap=} {lateral=}")
            tip_x, tip_y = x - L * math.cos(yaw), lateral - L * math.sin(yaw)
            if not (THROAT_X <= tip_x <= MOUTH_X and abs(tip_y) < bore_radius(tip_x)):
                assert np.all(got == 0.0)
                outside += 1
            elif abs(got[1]) > 0:
                inside_with_wall += 1
    assert outside > 50 and inside_with_wall >= 3  # both regimes were probed


@pytest.mark.parametrize("lateral", [0.065, 0.07, 0.1, 0.2, 0.5, -0.065, -0.3])
def test_no_invisible_wall_beside_or_behind_the_station(lateral):
    """Beside the funnel (wider than its 60 mm mouth), in front of it, level with it or past
    it, and behind the station: no force at all."""
    for x_S in (0.8, 0.55, 0.5, DOCKED_OFFSET_M, 0.42, 0.35, 0.2, 0.0, -0.3, -1.0):
        np.testing.assert_array_equal(_wrench_S(ROTATED, x_S, lateral), 0.0)
    for y in (0.0, 0.01, 0.5):  # behind the station, on and off its axis
        np.testing.assert_array_equal(_wrench_S(ROTATED, -0.4, y, math.pi), 0.0)


def test_the_wall_acts_where_the_tip_is_inside_the_cone_and_nowhere_else():
    """45 mm off the axis: inside the bore near the mouth (60 mm), the wall pushes; at the seat's
    depth (41.3 mm) the tip is beside the funnel and nothing pushes."""
    near_mouth = DOCKED_OFFSET_M + 0.035  # tip at x_S = 0.193: bore 56.9 mm
    assert bore_radius(near_mouth - L) - PROBE_TIP_R < 0.045 < bore_radius(near_mouth - L)
    assert _wrench_S(ROTATED, near_mouth, 0.045)[1] < 0
    assert 0.045 > bore_radius(SEAT_X)
    np.testing.assert_array_equal(_wrench_S(ROTATED, DOCKED_OFFSET_M, 0.045), 0.0)


def test_the_wall_pushes_toward_the_axis_and_out_of_the_funnel_only_inside_it():
    assert funnel_clearance_m(GUIDE_MOUTH_X_M) > funnel_clearance_m(GUIDE_MOUTH_X_M - 0.04) > 0
    x = DOCKED_OFFSET_M + 0.01  # tip at x_S = 0.168: bore 44.6 mm
    clearance = bore_radius(x - L) - PROBE_TIP_R
    assert clearance == pytest.approx(funnel_clearance_m(x - L))
    for side in (1.0, -1.0):
        pressed = _wrench_S(STATION, x, side * (clearance + 0.004))
        assert np.sign(pressed[1]) == -side  # back toward the axis
        assert pressed[0] > 0  # the slope's axial reaction
        assert pressed[0] / abs(pressed[1]) == pytest.approx(math.tan(BETA))
        # Centring the tip turns the robot: the torque swings the tip toward the axis.
        assert np.sign(pressed[2]) == side
        assert np.all(_wrench_S(STATION, x, side * (clearance - 0.001)) == 0.0)  # free play
        assert np.all(_wrench_S(STATION, x, side * (bore_radius(x - L) + 1e-4)) == 0.0)


def test_the_seat_pushes_back_along_the_axis_and_damps_only_closing():
    params = ContactParams()
    pressed = _wrench_S(STATION, DOCKED_OFFSET_M - 0.002, 0.0)
    assert pressed == pytest.approx([params.seat_stiffness_n_m * 0.002, 0.0, 0.0])
    closing = _wrench_S(STATION, DOCKED_OFFSET_M - 0.002, 0.0, v_S=(-0.01, 0.0))
    opening = _wrench_S(STATION, DOCKED_OFFSET_M - 0.002, 0.0, v_S=(0.01, 0.0))
    assert closing[0] == pytest.approx(pressed[0] + params.seat_damping_n_s_m * 0.01)
    assert opening[0] == pytest.approx(pressed[0])
    free = _wrench_S(STATION, DOCKED_OFFSET_M + 0.3, 0.0, v_S=(-0.1, 0.0))
    np.testing.assert_array_equal(free, 0.0)


def test_magnet_pulls_toward_the_seat_only_when_on_in_range_and_inside_the_funnel():
    on, off = ContactParams(magnet=True), ContactParams(magnet=False)
    near = DOCKED_OFFSET_M + 0.005
    assert np.all(_wrench_S(ROTATED, near, 0.0, params=off) == 0.0)
    pull = _wrench_S(ROTATED, near, 0.0, params=on)
    assert pull == pytest.approx([-0.5 * on.magnet_force_n, 0.0, 0.0])  # half way in range
    seated = _wrench_S(ROTATED, DOCKED_OFFSET_M, 0.0, params=on)
    assert seated == pytest.approx([-on.magnet_force_n, 0.0, 0.0])  # the holding force
    # An off-axis tip is drawn toward the axis too, and the pull weakens with the distance.
    offset = _wrench_S(ROTATED, DOCKED_OFFSET_M, 0.004, params=on)
    assert offset[1] < 0 and offset[0] < 0
    assert math.hypot(offset[0], offset[1]) == pytest.approx(on.magnet_force_n * 0.6)
    for x_S, y_S in ((DOCKED_OFFSET_M + 0.011, 0.0), (DOCKED_OFFSET_M, 0.011)):
        np.testing.assert_array_equal(_wrench_S(ROTATED, x_S, y_S, params=on), 0.0)
    # Beside the funnel nothing pulls, however close to the seat's depth.
    np.testing.assert_array_equal(_wrench_S(ROTATED, DOCKED_OFFSET_M, 0.3, params=on), 0.0)


def test_the_force_function_is_the_wrench_without_its_torque():
    x6 = _x6(ROTATED, DOCKED_OFFSET_M - 0.003, 0.034, math.radians(2.0))
    vehicle, params = VehicleParams(), ContactParams(magnet=True)
    np.testing.assert_array_equal(
        contact_force_W(x6, ROTATED, vehicle, params),
        contact_wrench_W(x6, ROTATED, vehicle, params)[:2],
    )


def test_the_system_outputs_the_planar_wrench_about_the_body_origin():
    """The system's port carries contact_wrench_W: the PlanarJoint's generalized force, the
    torque about the robot's centre (the body origin)."""
    vehicle, params = VehicleParams(), ContactParams()
    system = DockingContact(ROTATED, vehicle, params)
    context = system.CreateDefaultContext()
    x6 = _x6(ROTATED, DOCKED_OFFSET_M - 0.003, 0.034, math.radians(2.0))
    system.GetInputPort("robot_state").FixValue(context, x6)
    planar = system.GetOutputPort("planar_wrench_W").Eval(context)
    fx, fy, tau = contact_wrench_W(x6, ROTATED, vehicle, params)
    assert abs(tau) > 0 and math.hypot(fx, fy) > 0
    np.testing.assert_array_equal(planar, [fx, fy, tau])


def _fly(v0, push_n, magnet, *, gap0=0.01, duration_s=3.0, dt=5e-4):
    """RK4 of the rigid planar robot under the contact wrench, pushed back with ``push_n``
    along the station's -x; returns (the deepest gap, final x6, judge)."""
    vehicle, params = VehicleParams(), ContactParams(magnet=magnet)
    J = vehicle.inertia_kg_m2[2]
    x = np.array(_x6(STATION, DOCKED_OFFSET_M + gap0, 0.0, 0.0, v_S=(-v0, 0.0)))
    judge = DockingJudge(STATION, DockingTolerances(dwell_s=1.0))

    def f(x):
        fx, fy, tau = contact_wrench_W(x, STATION, vehicle, params)
        return np.array(
            [x[3], x[4], x[5], (fx - push_n) / vehicle.mass_kg, fy / vehicle.mass_kg, tau / J]
        )

    deepest = math.inf
    for k in range(int(duration_s / dt)):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        deepest = min(deepest, x[0] - DOCKED_OFFSET_M)
        judge.update((k + 1) * dt, x)
    return deepest, x, judge


def test_the_seat_stops_a_slow_robot_inside_the_contact_window():
    """A 5 cm/s contact with full axial thrust (3 N) and the magnet behind it stays above the
    window's lower bound (-5 mm): the bound of station.docking is not reached by an accepted
    contact; and the robot rests in the window, docked."""
    tol = DockingTolerances()
    deepest, x, judge = _fly(0.05, 3.0, True, gap0=0.0)
    assert tol.min_gap_m < deepest < -0.002  # 2.6 mm
    assert tol.min_gap_m < x[0] - DOCKED_OFFSET_M < 0 and abs(x[3]) < 1e-4
    assert judge.failure is None and judge.docked_time_s is not None
    # Without thrust or magnet a slow robot bounces off the seat, never through it.
    deepest, x, _ = _fly(0.03, 0.0, False)
    assert -0.002 < deepest < 0 and x[3] > 0


def test_a_fast_robot_goes_through_the_seat_window_and_fails():
    deepest, _, judge = _fly(0.2, 3.0, True)
    assert deepest < DockingTolerances().min_gap_m
    assert judge.failure.startswith(("hard_contact", "through_seat"))
    assert judge.docked_time_s is None


def test_the_magnet_captures_a_slow_robot_that_would_bounce_off():
    _, free, _ = _fly(0.02, 0.0, False)
    _, held, judge = _fly(0.02, 0.0, True)
    assert free[0] - DOCKED_OFFSET_M > 0.01  # bounced off
    assert abs(held[0] - DOCKED_OFFSET_M) < 0.002 and abs(held[3]) < 1e-3  # held in its seat
    assert judge.docked_time_s is not None


def test_robot_backing_into_the_station_stops_at_its_seat():
    scenario = Scenario()
    scenario.robot_initial_pose.x, scenario.robot_initial_pose.y = DOCKED_OFFSET_M + 0.03, 0.0
    scenario.robot_initial_pose.yaw_deg = 0.0
    builder = DiagramBuilder()
    robot = builder.AddSystem(SimulatedRobot(scenario, with_camera=False))
    push = builder.AddSystem(ConstantVectorSource(np.array([-0.1, -0.1, 0.0, 0.0])))
    builder.Connect(push.get_output_port(), robot.GetInputPort("thrust_command"))
    simulator = Simulator(builder.Build())
    judge = DockingJudge(STATION, DockingTolerances(dwell_s=1.0))
    context = simulator.get_mutable_context()
    robot_context = robot.GetMyContextFromRoot(context)
    for k in range(1, 61):
        simulator.AdvanceTo(0.1 * k)
        judge.update(context.get_time(), robot.GetOutputPort("robot_state").Eval(robot_context))
    errors = docking_errors(robot.GetOutputPort("robot_state").Eval(robot_context), STATION)
    # 0.3 N of thrust against a 3000 N/m seat: held within a millimetre of the seat, at rest.
    assert -0.001 < errors.gap_m < 0.0
    assert abs(errors.closing_speed_m_s) < 1e-3
    assert judge.first_contact is not None and judge.failure is None
    assert judge.docked_time_s is not None


def test_judge_flags_a_hard_contact():
    judge = DockingJudge(STATION)
    judge.update(0.0, [DOCKED_OFFSET_M + 0.1, 0.0, 0.0, -0.2, 0.0, 0.0])
    judge.update(0.5, [DOCKED_OFFSET_M + 0.001, 0.0, 0.0, -0.2, 0.0, 0.0])
    assert judge.failure is None and judge.missed_contacts[0].why.startswith("hard_contact")
    assert judge.docked_time_s is None
