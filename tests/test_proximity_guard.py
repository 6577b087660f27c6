"""Closing on what the depth camera saw of the station (control/proximity.py, the
ProximityGuard system, the supervisor's station_proximity failure)."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from drake_dock.config.control import SupervisorConfig
from drake_dock.control.proximity import clearance, closing_too_fast, merge_seen_points
from drake_dock.control.supervisor_logic import (
    AbortReason,
    Phase,
    SupervisorInputs,
    SupervisorLogic,
    aligned_pose_W,
)
from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.perception.preprocess import StationCloud
from drake_dock.station.geometry import docked_robot_pose_W
from drake_dock.systems.docking_supervisor import DockingSupervisor
from drake_dock.systems.proximity_guard import MAX_POINTS, ProximityGuard
from drake_dock.vehicle.dynamics import VehicleParams

VEHICLE = VehicleParams()
TIP_M = 0.30  # hull radius 0.15 m + probe 0.15 m, along the base's -x


def test_clearance_is_the_nearest_distance_from_hull_or_probe_tip():
    """Against brute force: the hull circle's boundary sampled at 0.1 deg, and the tip."""
    rng = np.random.default_rng(2)
    angles = np.radians(np.arange(0.0, 360.0, 0.1))
    for _ in range(20):
        x6 = np.array([*rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi), 0, 0, 0])
        points = rng.uniform(-2, 2, (50, 2))
        centre = x6[:2]
        outside = np.linalg.norm(points - centre, axis=1) > VEHICLE.hull_radius_m
        points = points[outside]
        rim = centre + VEHICLE.hull_radius_m * np.column_stack([np.cos(angles), np.sin(angles)])
        tip = centre - TIP_M * np.array([math.cos(x6[2]), math.sin(x6[2])])
        to_rim = np.min(np.linalg.norm(points[:, None, :] - rim[None], axis=2))
        to_tip = np.min(np.linalg.norm(points - tip, axis=1))
        distance, direction = clearance(points, x6, VEHICLE)
        assert distance == pytest.approx(min(to_rim, to_tip), abs=2e-4)
        assert np.linalg.norm(direction) == pytest.approx(1.0)
    assert clearance(np.zeros((0, 2)), np.zeros(6), VEHICLE)[0] == math.inf


def test_closing_too_fast_is_nearer_than_the_braking_distance():
    """v^2 / (2 a) + v latency + margin, for the speed toward the points only."""
    direction = np.array([-1.0, 0.0])
    a, latency, margin, floor = 0.09, 0.3, 0.05, 0.02
    # At 0.15 m/s toward: 0.125 + 0.045 + 0.05 = 0.22 m.
    toward = np.array([-0.15, 0.0])
    assert closing_too_fast(0.21, direction, toward, a, latency, margin, floor)
    assert not closing_too_fast(0.23, direction, toward, a, latency, margin, floor)
    # The component toward the points: 0.15 m/s at 60 deg off is 0.075 m/s (0.104 m needed).
    oblique = 0.15 * np.array([-np.cos(np.radians(60)), np.sin(np.radians(60))])
    assert closing_too_fast(0.10, direction, oblique, a, latency, margin, floor)
    assert not closing_too_fast(0.11, direction, oblique, a, latency, margin, floor)
    # Moving away, creeping (a touch at 2 cm/s is safe), no points, or off: never.
    assert not closing_too_fast(0.01, direction, -toward, a, latency, margin, floor)
    assert not closing_too_fast(0.01, direction, np.array([-0.015, 0]), a, latency, margin, floor)
    assert not closing_too_fast(math.inf, direction, toward, a, latency, margin, floor)
    assert not closing_too_fast(0.01, direction, toward, 0.0, latency, margin, floor)


def _cloud(points_xy, t, valid=True):
    points = np.column_stack([points_xy, np.full(len(points_xy), 0.3)])
    return StationCloud(points_W=points, valid=valid, timestamp_s=t)


def test_the_guard_keeps_what_it_saw_and_measures_from_the_current_pose():
    guard = ProximityGuard(VEHICLE, 0.1)
    context = guard.CreateDefaultContext()
    x6 = np.array([1.0, 0.0, 0.0, -0.1, 0.0, 0.0])  # probe tip at x = 0.7
    guard.GetInputPort("robot_state").FixValue(context, x6)
    guard.GetInputPort("station_cloud").FixValue(context, StationCloud())
    simulator = Simulator(guard, context)
    simulator.AdvanceTo(0.05)
    assert guard.GetOutputPort("proximity").Eval(context)[0] == math.inf  # nothing seen yet
    face = np.column_stack([np.full(21, 0.2), np.linspace(-0.3, 0.3, 21)])
    guard.GetInputPort("station_cloud").FixValue(context, _cloud(face, 1.0))
    simulator.AdvanceTo(0.15)
    distance, nx, ny = guard.GetOutputPort("proximity").Eval(context)
    assert distance == pytest.approx(0.5) and (nx, ny) == pytest.approx((-1.0, 0.0))
    # Too close for the depth camera (no valid cloud): the points seen stay where they were.
    guard.GetInputPort("station_cloud").FixValue(context, _cloud(face, 1.1, valid=False))
    guard.GetInputPort("robot_state").FixValue(context, x6 + [-0.4, 0, 0, 0, 0, 0])
    simulator.AdvanceTo(0.25)
    assert guard.GetOutputPort("proximity").Eval(context)[0] == pytest.approx(0.1)
    # A later cloud without the face (the face closer than the camera's range) adds its
    # points to the face's: the face still sets the clearance.
    panel = np.column_stack([np.full(31, 0.05), np.linspace(-0.3, 0.3, 31)])
    guard.GetInputPort("station_cloud").FixValue(context, _cloud(panel, 1.2))
    simulator.AdvanceTo(0.35)
    assert len(guard.kept_points(context)) == 21 + 31
    assert guard.GetOutputPort("proximity").Eval(context)[0] == pytest.approx(0.1)
    # Seen too much: the MAX_POINTS nearest the robot are kept.
    far = np.column_stack([np.full(2000, -2.0), np.linspace(-10.0, 10.0, 2000)])
    guard.GetInputPort("station_cloud").FixValue(context, _cloud(far, 1.3))
    simulator.AdvanceTo(0.45)
    kept = guard.kept_points(context)
    assert len(kept) == MAX_POINTS
    assert np.isin(face[:, 1], kept[:, 1]).all() and np.isin(panel[:, 1], kept[:, 1]).all()
    assert guard.GetOutputPort("proximity").Eval(context)[0] == pytest.approx(0.1)


def test_the_guard_keeps_clear_of_obstacles_that_were_not_taken_for_the_station():
    """Envelope seed 41: the cluster taken for the station was not the station; the real one
    was among the obstacle points, and the guard measured from the wrong cluster only."""
    guard = ProximityGuard(VEHICLE, 0.1)
    context = guard.CreateDefaultContext()
    x6 = np.array([1.0, 0.0, 0.0, -0.1, 0.0, 0.0])  # probe tip at x = 0.7
    guard.GetInputPort("robot_state").FixValue(context, x6)
    wrong = np.column_stack([np.full(11, -2.0), np.linspace(2.0, 2.3, 11), np.full(11, 0.3)])
    real = np.column_stack([np.full(21, 0.2), np.linspace(-0.3, 0.3, 21), np.full(21, 0.3)])
    cloud = StationCloud(
        points_W=wrong, valid=True, timestamp_s=1.0, obstacle_points_W=np.vstack([wrong, real])
    )
    guard.GetInputPort("station_cloud").FixValue(context, cloud)
    simulator = Simulator(guard, context)
    simulator.AdvanceTo(0.05)
    distance, nx, ny = guard.GetOutputPort("proximity").Eval(context)
    assert distance == pytest.approx(0.5) and (nx, ny) == pytest.approx((-1.0, 0.0))
    # An invalid station cloud (too few station points) still shows its obstacles.
    guard2 = ProximityGuard(VEHICLE, 0.1)
    context2 = guard2.CreateDefaultContext()
    guard2.GetInputPort("robot_state").FixValue(context2, x6)
    blind = StationCloud(valid=False, timestamp_s=1.0, obstacle_points_W=real)
    guard2.GetInputPort("station_cloud").FixValue(context2, blind)
    Simulator(guard2, context2).AdvanceTo(0.05)
    assert guard2.GetOutputPort("proximity").Eval(context2)[0] == pytest.approx(0.5)


def test_merge_seen_points_keeps_one_point_per_cell_the_newest_and_the_nearest():
    rng = np.random.default_rng(3)
    kept, new = rng.uniform(-0.5, 0.5, (300, 2)), rng.uniform(-0.5, 0.5, (200, 2))
    cell = 0.05
    merged = merge_seen_points(kept, new, (0.2, 0.1), 10_000, cell)
    # Brute force: walk the new points, then the kept, and take each cell's first.
    seen, expect = set(), []
    for p in [*new, *kept]:
        key = (math.floor(p[0] / cell), math.floor(p[1] / cell))
        if key not in seen:
            seen.add(key)
            expect.append(tuple(p))
    assert sorted(map(tuple, merged)) == sorted(expect)
    # Capped: the cap nearest (0.2, 0.1) of those, by brute force again.
    capped = merge_seen_points(kept, new, (0.2, 0.1), 50, cell)
    nearest = sorted(expect, key=lambda p: math.hypot(p[0] - 0.2, p[1] - 0.1))[:50]
    assert sorted(map(tuple, capped)) == sorted(nearest)
    assert merge_seen_points(np.zeros((0, 2)), np.zeros((0, 2)), (0, 0), 5, cell).shape == (0, 2)


STATION = np.array([0.0, 0.0, 0.0])


def _logic_in(phase_inputs):
    logic = SupervisorLogic(SupervisorConfig())
    aligned = np.concatenate([aligned_pose_W(STATION, 0.9), np.zeros(3)])
    valid = np.ones(4, bool)
    logic.step(0.0, SupervisorInputs(x6=aligned, station_xy_yaw=STATION, features_valid=valid))
    assert logic.phase == Phase.ALIGN
    return logic, valid


@pytest.mark.parametrize("phase", [Phase.ALIGN, Phase.RETREAT])
def test_the_supervisor_brakes_when_closing_on_the_seen_station_outside_dock(phase):
    """ALIGN on a wrong estimate (or RETREAT toward its aligned pose) at 0.15 m/s, 0.15 m from
    what the camera saw: BRAKE, station_proximity, a recoverable failure."""
    logic, valid = _logic_in(phase)
    logic.state.phase = phase
    x6 = np.array([0.8, 0.0, 0.0, -0.15, 0.0, 0.0])
    near = (0.15, np.array([-1.0, 0.0]))
    inputs = SupervisorInputs(x6=x6, station_xy_yaw=STATION, features_valid=valid, proximity=near)
    assert logic.step(0.1, inputs) == Phase.BRAKE
    assert logic.reason == AbortReason.STATION_PROXIMITY and logic.reason.recoverable
    # Far enough to stop, or moving away: nothing.
    for proximity, velocity in (((0.4, near[1]), -0.15), (near, 0.15)):
        logic, valid = _logic_in(phase)
        logic.state.phase = phase
        x6 = np.array([0.8, 0.0, 0.0, velocity, 0.0, 0.0])
        inputs = SupervisorInputs(
            x6=x6, station_xy_yaw=STATION, features_valid=valid, proximity=proximity
        )
        assert logic.step(0.1, inputs) == phase


def test_dock_closes_on_the_station_on_purpose():
    logic, valid = _logic_in(Phase.ALIGN)
    logic.state.phase = Phase.DOCK
    logic.state.entered_s = 0.0
    x6 = np.concatenate([docked_robot_pose_W(STATION) + [0.1, 0.0, 0.0], [-0.05, 0.0, 0.0]])
    near = (0.02, np.array([-1.0, 0.0]))
    inputs = SupervisorInputs(x6=x6, station_xy_yaw=STATION, features_valid=valid, proximity=near)
    assert logic.step(0.1, inputs) == Phase.DOCK


def test_the_supervisor_system_reads_the_guard():
    """DockingSupervisor with the ProximityGuard's output on its proximity port."""
    system = DockingSupervisor(SupervisorConfig())
    context = system.CreateDefaultContext()
    # 0.5 m behind the aligned pose: ALIGN goes on.
    aligned = np.concatenate([aligned_pose_W(STATION, 0.9) + [0.5, 0.0, 0.0], np.zeros(3)])
    estimate = StationPoseEstimate(X_WS=RigidTransform(), valid=True)
    system.GetInputPort("robot_state").FixValue(context, aligned)
    system.GetInputPort("station_pose_estimate").FixValue(context, estimate)
    system.GetInputPort("features_valid").FixValue(context, np.ones(4))
    system.GetInputPort("proximity").FixValue(context, [math.inf, 0.0, 0.0])
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.1)
    assert system.GetOutputPort("phase").Eval(context)[0] == Phase.ALIGN
    moving = aligned + np.array([0, 0, 0, -0.15, 0, 0])
    system.GetInputPort("robot_state").FixValue(context, moving)
    system.GetInputPort("proximity").FixValue(context, [0.15, -1.0, 0.0])
    simulator.AdvanceTo(0.2)
    assert system.GetOutputPort("phase").Eval(context)[0] == Phase.BRAKE
    reason = system.GetOutputPort("abort_reason").Eval(context)[0]
    assert AbortReason(int(reason)) == AbortReason.STATION_PROXIMITY
