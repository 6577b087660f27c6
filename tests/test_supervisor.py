"""Every DockingSupervisor transition, each abort path, and the LeafSystem's ports."""

import dataclasses

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from drake_dock.config.control import SupervisorConfig
from drake_dock.config.world import RecoveryConfig
from drake_dock.control.supervisor_logic import (
    AbortReason,
    Phase,
    SupervisorInputs,
    SupervisorLogic,
    aligned_pose_W,
    station_xy_yaw_from_estimate,
)
from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.station.docking import DockingTolerances
from drake_dock.station.geometry import docked_robot_pose_W
from drake_dock.vehicle.dynamics import wrap_angle

STATION = np.array([0.3, -0.2, np.radians(20.0)])
CFG = SupervisorConfig()
DT = CFG.period_s


def _pose6(xy_yaw, v=(0.0, 0.0, 0.0)):
    return np.concatenate([xy_yaw, v])


def _inputs(x6, station=STATION, valid=4, **kw):
    flags = np.zeros(4, bool)
    flags[:valid] = True
    return SupervisorInputs(x6=x6, station_xy_yaw=station, features_valid=flags, **kw)


def _in_dock(logic=None, t0=0.0):
    logic = logic or SupervisorLogic(CFG)
    aligned = _pose6(aligned_pose_W(STATION, CFG.align_standoff_m))
    assert logic.step(t0, _inputs(aligned)) == Phase.ALIGN
    assert logic.step(t0 + DT, _inputs(aligned)) == Phase.DOCK
    return logic


def test_search_holds_until_a_pose_then_align_reference():
    logic = SupervisorLogic(CFG)
    x6 = _pose6([1.9, 0.25, 0.1])
    for i in range(5):
        assert logic.step(i * DT, _inputs(x6, station=None)) == Phase.SEARCH
        np.testing.assert_allclose(logic.reference, [1.9, 0.25, 0.1, 0, 0, 0])  # hold still
    assert logic.step(5 * DT, _inputs(x6)) == Phase.ALIGN
    aligned = aligned_pose_W(STATION, CFG.align_standoff_m)
    np.testing.assert_allclose(logic.reference[:3], aligned)
    # The aligned pose is standoff in front of the docked pose along the station's +x.
    d = docked_robot_pose_W(STATION)
    np.testing.assert_allclose(np.hypot(*(aligned[:2] - d[:2])), CFG.align_standoff_m)
    assert aligned[2] == pytest.approx(STATION[2])


def test_align_to_dock_needs_pose_speed_and_features():
    logic = SupervisorLogic(CFG)
    aligned = aligned_pose_W(STATION, CFG.align_standoff_m)
    logic.step(0.0, _inputs(_pose6([1.9, 0.25, 0.1])))
    near = _pose6(aligned + [0.02, 0.0, 0.0])
    assert logic.step(DT, _inputs(_pose6(aligned + [0.2, 0, 0]))) == Phase.ALIGN  # too far
    assert logic.step(2 * DT, _inputs(near, valid=2)) == Phase.ALIGN  # features missing
    fast = near.copy()
    fast[3] = 0.1
    assert logic.step(3 * DT, _inputs(fast)) == Phase.ALIGN  # too fast
    skew = _pose6(aligned + [0, 0, np.radians(5.0)])
    assert logic.step(4 * DT, _inputs(skew)) == Phase.ALIGN  # yaw off
    assert logic.step(5 * DT, _inputs(near)) == Phase.DOCK
    assert logic.phase_start_time[Phase.DOCK] == pytest.approx(5 * DT)


def test_dock_intermediate_then_docked_reference_then_docked():
    logic = _in_dock()
    aligned = aligned_pose_W(STATION, CFG.align_standoff_m)
    docked = docked_robot_pose_W(STATION)
    inter = aligned + CFG.intermediate_fraction * (docked - aligned)
    np.testing.assert_allclose(logic.reference[:2], inter[:2])  # 6.1.2: half way
    t = 2 * DT
    logic.step(t, _inputs(_pose6(inter)))
    np.testing.assert_allclose(logic.reference[:3], docked)  # reached -> final reference
    # Back away again: the reference stays the docked pose (no chattering).
    logic.step(t + DT, _inputs(_pose6(aligned)))
    np.testing.assert_allclose(logic.reference[:3], docked)
    # Mated but moving too fast -> not docked; mated and slow for the dwell -> DOCKED.
    fast = _pose6(docked, v=(0.1, 0.0, 0.0))
    assert logic.step(t + 2 * DT, _inputs(fast)) == Phase.DOCK
    t1 = t + 3 * DT
    n = int(np.ceil(DockingTolerances().dwell_s / DT))
    for i in range(n):
        assert logic.step(t1 + i * DT, _inputs(_pose6(docked))) == Phase.DOCK
    assert logic.step(t1 + n * DT, _inputs(_pose6(docked))) == Phase.DOCKED
    # Final.
    assert logic.step(t1 + (n + 1) * DT, _inputs(_pose6(aligned), station=None)) == Phase.DOCKED


def test_passing_the_intermediate_along_the_axis_switches_to_the_docked_reference():
    logic = _in_dock()
    docked = docked_robot_pose_W(STATION)
    c, s = np.cos(STATION[2]), np.sin(STATION[2])
    # 0.15 m from the docked pose along the axis and 0.12 m to the side: far from the intermediate
    # point, but past it along the docking axis (IBVS may fly past it).
    past = docked + np.array([0.15 * c - 0.12 * s, 0.15 * s + 0.12 * c, 0.0])
    logic.step(2 * DT, _inputs(_pose6(past)))
    np.testing.assert_allclose(logic.reference[:3], docked)


def test_docked_needs_each_cone_criterion():
    docked = docked_robot_pose_W(STATION)
    c, s = np.cos(STATION[2]), np.sin(STATION[2])
    offsets = {
        "lateral": np.array([-s, c, 0.0]) * 0.015,
        "gap": np.array([c, s, 0.0]) * 0.008,
        "gap below the window": np.array([c, s, 0.0]) * -0.008,
        "yaw": np.array([0.0, 0.0, np.radians(3.0)]),
    }
    for name, offset in offsets.items():
        logic = _in_dock()
        phases = [logic.step(2 * DT + i * DT, _inputs(_pose6(docked + offset))) for i in range(60)]
        assert Phase.DOCKED not in phases, name


@pytest.mark.parametrize(
    "reason,make_input,phase_needed",
    [
        (AbortReason.FEATURES_LOST, lambda x6: _inputs(x6, valid=2), Phase.DOCK),
        (AbortReason.POSE_LOST, lambda x6: _inputs(x6, station=None), Phase.ALIGN),
        (
            AbortReason.SOLVER_FAILURES,
            lambda x6: _inputs(x6, solver_failures=CFG.max_solver_failures),
            Phase.ALIGN,
        ),
        (
            AbortReason.FOV_SLACK,
            lambda x6: _inputs(x6, fov_slack=CFG.max_fov_slack + 0.1),
            Phase.ALIGN,
        ),
        (
            AbortReason.CAMERA_STALE,
            lambda x6: _inputs(x6, data_age=np.array([0.0, 1.0])),
            Phase.ALIGN,
        ),
    ],
)
def test_each_recoverable_failure_brakes_with_its_reason(reason, make_input, phase_needed):
    logic = SupervisorLogic(CFG)
    x6 = _pose6([1.9, 0.25, 0.1])
    if phase_needed == Phase.DOCK:
        logic = _in_dock()
    else:
        assert logic.step(0.0, _inputs(x6)) == Phase.ALIGN
    t0 = 1.0
    timeouts = {
        AbortReason.FEATURES_LOST: CFG.features_lost_timeout_s,
        AbortReason.POSE_LOST: CFG.pose_lost_timeout_s,
    }
    if reason in timeouts:
        # Not before the timeout ...
        for i in range(int(timeouts[reason] / DT) - 1):
            assert logic.step(t0 + i * DT, make_input(x6)) == phase_needed
        t0 += timeouts[reason] + DT
    assert logic.step(t0, make_input(x6)) == Phase.BRAKE
    assert logic.reason == reason and logic.reason.text and reason.recoverable
    # Brake: hold where the failure happened, at zero velocity.
    np.testing.assert_allclose(logic.reference, [*x6[:3], 0, 0, 0])
    assert logic.attempt == 1


def test_stale_odometry_aborts_at_once_in_every_phase_but_waits_for_the_first_sample():
    stale = np.array([1.0, 0.0])
    x6 = _pose6([1.9, 0.25, 0.1])
    fresh = SupervisorLogic(CFG)
    # A hardware start: no odometry yet -> keep waiting in SEARCH (nothing is held or timed).
    for i in range(3):
        assert fresh.step(i * DT, _inputs(x6, station=None, data_age=stale)) == Phase.SEARCH
    assert fresh.state.entered_s is None
    for phase in (Phase.SEARCH, Phase.ALIGN, Phase.DOCK):
        logic = SupervisorLogic(CFG)
        if phase == Phase.DOCK:
            logic = _in_dock()
        else:
            logic.step(0.0, _inputs(x6, station=None if phase == Phase.SEARCH else STATION))
        assert logic.phase == phase
        assert logic.step(1.0, _inputs(x6, data_age=stale)) == Phase.ABORT
        assert logic.reason == AbortReason.STALE_DATA and not logic.reason.recoverable
        np.testing.assert_allclose(logic.reference[3:], 0.0)
        assert logic.step(1.0 + DT, _inputs(x6)) == Phase.ABORT  # final


def _rest_steps(logic, t, x6, inputs=None):
    """Step at rest until BRAKE ends; returns the time after."""
    n = int(np.ceil(CFG.rest_dwell_s / DT)) + 1
    for _ in range(n):
        logic.step(t, inputs if inputs is not None else _inputs(x6))
        t += DT
        if logic.phase != Phase.BRAKE:
            break
    return t


def test_brake_waits_for_rest_then_retreats_to_the_aligned_pose_and_docks_again():
    logic = _in_dock()
    docked = docked_robot_pose_W(STATION)
    near = docked + np.array([0.05 * np.cos(STATION[2]), 0.05 * np.sin(STATION[2]), 0.0])
    t = 1.0
    assert logic.step(t, _inputs(_pose6(near), solver_failures=9)) == Phase.BRAKE
    # Still moving: no retreat however long it takes (up to the brake timeout).
    for _ in range(20):
        t += DT
        assert logic.step(t, _inputs(_pose6(near, v=(0.05, 0.0, 0.0)))) == Phase.BRAKE
    t = _rest_steps(logic, t + DT, _pose6(near))
    assert logic.phase == Phase.RETREAT and logic.attempt == 2
    aligned = aligned_pose_W(STATION, CFG.align_standoff_m)
    np.testing.assert_allclose(logic.reference, [*aligned, 0, 0, 0])
    # The estimate may be lost while retreating: RETREAT flies on the last known station.
    assert logic.step(t, _inputs(_pose6(near), station=None)) == Phase.RETREAT
    for _ in range(40):
        t += DT
        assert logic.step(t, _inputs(_pose6(near), station=None)) == Phase.RETREAT
    # At the aligned pose with an estimate: ALIGN, then DOCK (a new attempt).
    assert logic.step(t + DT, _inputs(_pose6(aligned))) == Phase.ALIGN
    assert logic.step(t + 2 * DT, _inputs(_pose6(aligned))) == Phase.DOCK
    assert logic.attempt == 2
    phases = [tr.phase for tr in logic.state.transitions]
    assert phases == [
        Phase.SEARCH,
        Phase.ALIGN,
        Phase.DOCK,
        Phase.BRAKE,
        Phase.RETREAT,
        Phase.ALIGN,
        Phase.DOCK,
    ]
    assert [tr.attempt for tr in logic.state.transitions] == [1, 1, 1, 1, 2, 2, 2]
    assert logic.state.transitions[3].reason == AbortReason.SOLVER_FAILURES


def test_retreat_without_an_estimate_at_the_aligned_pose_searches():
    logic = _in_dock()
    aligned = _pose6(aligned_pose_W(STATION, CFG.align_standoff_m))
    logic.step(1.0, _inputs(aligned, solver_failures=9))
    t = _rest_steps(logic, 1.0 + DT, aligned)
    assert logic.phase == Phase.RETREAT
    assert logic.step(t, _inputs(aligned, station=None)) == Phase.SEARCH


def test_after_max_attempts_a_failure_brakes_to_rest_then_aborts():
    logic = SupervisorLogic(CFG, recovery=RecoveryConfig(max_attempts=2))
    aligned = _pose6(aligned_pose_W(STATION, CFG.align_standoff_m))
    t = 0.0
    for attempt in (1, 2):
        while logic.phase != Phase.DOCK:
            logic.step(t, _inputs(aligned))
            t += DT
        assert logic.attempt == attempt
        assert logic.step(t, _inputs(aligned, solver_failures=9)) == Phase.BRAKE
        t = _rest_steps(logic, t + DT, aligned)
    assert logic.phase == Phase.ABORT and logic.reason == AbortReason.SOLVER_FAILURES
    assert logic.attempt == 2
    np.testing.assert_allclose(logic.reference[3:], 0.0)


def test_brake_rests_on_noisy_odometry_but_not_while_creeping():
    """sim.yaml's odometry velocity noise (5 mm/s per axis, 0.5 deg/s): a robot at rest is
    found at rest within the dwell and a few steps (a per-sample test almost never passed);
    one creeping at 2 cm/s under the same noise is not, until the brake timeout (the mean of a
    0.5 s window scatters by ~2 mm/s)."""
    rng = np.random.default_rng(0)
    aligned = aligned_pose_W(STATION, CFG.align_standoff_m)

    def noisy(v):
        return _pose6(aligned, v=np.asarray(v) + rng.normal(0.0, [0.005, 0.005, 0.0087]))

    for seed in range(5):
        rng = np.random.default_rng(seed)
        logic = SupervisorLogic(CFG)
        logic.step(0.0, _inputs(_pose6(aligned)))
        t0 = DT
        assert logic.step(t0, _inputs(_pose6(aligned), solver_failures=9)) == Phase.BRAKE
        t = t0
        while logic.phase == Phase.BRAKE and t < t0 + CFG.brake_timeout_s:
            t += DT
            logic.step(t, _inputs(noisy((0.0, 0.0, 0.0))))
        assert logic.phase == Phase.RETREAT and t - t0 <= CFG.rest_dwell_s + 5 * DT, seed

        logic = SupervisorLogic(CFG)
        logic.step(0.0, _inputs(_pose6(aligned)))
        assert logic.step(t0, _inputs(_pose6(aligned), solver_failures=9)) == Phase.BRAKE
        t = t0
        while t < t0 + CFG.brake_timeout_s - DT:
            t += DT
            assert logic.step(t, _inputs(noisy((0.02, 0.0, 0.0)))) == Phase.BRAKE, (seed, t)


def test_brake_gives_up_waiting_for_rest_after_its_timeout():
    logic = SupervisorLogic(CFG, recovery=RecoveryConfig(max_attempts=1))
    aligned = _pose6(aligned_pose_W(STATION, CFG.align_standoff_m))
    logic.step(0.0, _inputs(aligned))
    assert logic.step(DT, _inputs(aligned, solver_failures=9)) == Phase.BRAKE
    moving = _pose6(aligned[:3], v=(0.05, 0.0, 0.0))
    t = 2 * DT
    while t < DT + CFG.brake_timeout_s:
        assert logic.step(t, _inputs(moving)) == Phase.BRAKE
        t += DT
    assert logic.step(t + DT, _inputs(moving)) == Phase.ABORT


def test_search_settles_then_turns_at_its_rate_and_gives_up_after_its_budget():
    cfg = dataclasses.replace(CFG, search_step_deg=0.0)  # a continuous turn
    logic = SupervisorLogic(cfg)
    x6 = _pose6([1.9, 0.25, 0.1])
    t = 0.0
    while t < CFG.search_settle_s - 1e-9:
        assert logic.step(t, _inputs(x6, station=None)) == Phase.SEARCH
        assert logic.reference[2] == pytest.approx(0.1) and logic.reference[5] == 0.0
        t += DT
    rate = np.radians(CFG.search_rate_deg_s)
    yaw = x6.copy()
    for _ in range(60):  # the robot follows the reference; the reference turns at the rate
        logic.step(t, _inputs(yaw, station=None))
        expected = 0.1 + rate * (t - CFG.search_settle_s)
        assert wrap_angle(logic.reference[2] - expected) == pytest.approx(0.0, abs=1e-9)
        assert abs(logic.reference[2] - yaw[2]) < np.pi  # expressed next to the current yaw
        assert logic.reference[5] == pytest.approx(rate)
        np.testing.assert_allclose(logic.reference[:2], x6[:2])  # in place
        yaw[2] = wrap_angle(logic.reference[2])
        t += DT
    while t <= CFG.search_budget_s:
        assert logic.step(t, _inputs(yaw, station=None)) == Phase.SEARCH
        t += DT
    assert logic.step(t + DT, _inputs(yaw, station=None)) == Phase.BRAKE
    assert logic.reason == AbortReason.STATION_NOT_FOUND and not logic.reason.recoverable
    _rest_steps(logic, t + 2 * DT, yaw, _inputs(yaw, station=None))
    assert logic.phase == Phase.ABORT and logic.attempt == 1


def test_search_stops_after_each_step_until_a_registration_of_the_view_there():
    logic = SupervisorLogic(CFG)
    x6 = _pose6([1.9, 0.25, 0.1])
    step, rate = np.radians(CFG.search_step_deg), np.radians(CFG.search_rate_deg_s)
    t, count = 0.0, 5
    while t < CFG.search_settle_s + step / rate + 2 * DT:  # settle, then one step
        logic.step(t, _inputs(x6, station=None, registrations=count))
        t += DT
    assert logic.reference[2] == pytest.approx(0.1 + step) and logic.reference[5] == 0.0
    # Looking: one registration finishing (of a frame taken while turning) is not enough ...
    count += 1
    for _ in range(20):
        logic.step(t, _inputs(x6, station=None, registrations=count))
        t += DT
    assert logic.reference[2] == pytest.approx(0.1 + step) and logic.reference[5] == 0.0
    # ... the next one (of a frame taken here) is: the next step turns.
    count += 1
    logic.step(t, _inputs(x6, station=None, registrations=count))
    logic.step(t + DT, _inputs(x6, station=None, registrations=count))
    assert logic.reference[5] == pytest.approx(rate)
    assert logic.reference[2] > 0.1 + step


def test_search_without_a_registration_count_dwells_after_each_step():
    logic = SupervisorLogic(CFG)
    x6 = _pose6([1.9, 0.25, 0.1])
    step, rate = np.radians(CFG.search_step_deg), np.radians(CFG.search_rate_deg_s)
    t = 0.0
    turn_end = CFG.search_settle_s + step / rate
    yaws = []
    while t < turn_end + CFG.search_dwell_s + 1.0:
        logic.step(t, _inputs(x6, station=None))
        yaws.append((t, logic.reference[2], logic.reference[5]))
        t += DT
    dwelling = [(y, w) for tt, y, w in yaws if turn_end + DT < tt < turn_end + CFG.search_dwell_s]
    assert dwelling and all(y == pytest.approx(0.1 + step) and w == 0 for y, w in dwelling)
    assert yaws[-1][2] == pytest.approx(rate) and yaws[-1][1] > 0.1 + step


def test_search_turns_the_short_way_towards_the_last_known_station():
    # The station (at STATION, 0.3, -0.2) was seen; the pose is lost in ALIGN; after braking
    # and no estimate, the search turns towards where the station was.
    logic = SupervisorLogic(CFG, recovery=RecoveryConfig(max_attempts=3))
    facing = np.arctan2(STATION[1] - 0.25, STATION[0] - 1.9) + np.pi
    x6 = _pose6([1.9, 0.25, facing + np.radians(40.0)])  # turned 40 deg away, counter-clockwise
    assert logic.step(0.0, _inputs(x6)) == Phase.ALIGN
    assert logic.step(DT, _inputs(x6, station=None, solver_failures=9)) == Phase.BRAKE
    logic.state.after_brake = Phase.SEARCH  # as a retreat that ends without an estimate
    t = _rest_steps(logic, 2 * DT, x6, _inputs(x6, station=None))
    assert logic.phase == Phase.SEARCH
    t += CFG.search_settle_s + 1.0
    logic.step(t, _inputs(x6, station=None))
    assert logic.reference[5] < 0  # clockwise: back towards the station
    assert logic.reference[2] < x6[2]


def test_a_missed_mating_brakes_and_retries():
    logic = _in_dock()
    docked = docked_robot_pose_W(STATION)
    c, s = np.cos(STATION[2]), np.sin(STATION[2])
    touching_off_axis = _pose6(docked + np.array([-s, c, 0.0]) * 0.02)  # 2 cm lateral, touching
    t = 1.0
    while t < 1.0 + CFG.missed_mating_timeout_s - 1e-9:
        assert logic.step(t, _inputs(touching_off_axis)) == Phase.DOCK
        t += DT
    assert logic.step(t + DT, _inputs(touching_off_axis)) == Phase.BRAKE
    assert logic.reason == AbortReason.MISSED_MATING
    assert logic.state.after_brake == Phase.RETREAT


@pytest.mark.parametrize(
    "offset, dyaw_deg, fails",
    [
        (np.array([0.04, 0.0]), 8.0, True),  # 4 cm short of the seat, pivoted 8 deg
        (np.array([0.04, 0.035]), 0.0, True),  # 3.5 cm off the axis
        (np.array([0.04, 0.01]), 2.0, False),  # within what an approach can still correct
        (np.array([0.10, 0.0]), 8.0, False),  # not near the seat yet
    ],
)
def test_near_the_seat_too_far_off_axis_or_heading_is_a_missed_mating(offset, dyaw_deg, fails):
    logic = _in_dock()
    docked = docked_robot_pose_W(STATION)
    c, s = np.cos(STATION[2]), np.sin(STATION[2])
    along, across = np.array([c, s]), np.array([-s, c])
    xy = docked[:2] + offset[0] * along + offset[1] * across
    pose = _pose6(np.array([xy[0], xy[1], docked[2] + np.radians(dyaw_deg)]))
    phase = logic.step(1.0, _inputs(pose))
    assert (phase == Phase.BRAKE) == fails
    if fails:
        assert logic.reason == AbortReason.MISSED_MATING


def test_in_dock_a_lost_pose_is_no_failure_while_the_fiducials_are_seen():
    logic = _in_dock()
    docked = docked_robot_pose_W(STATION)
    c, s = np.cos(STATION[2]), np.sin(STATION[2])
    near = _pose6(docked + np.array([0.02 * c, 0.02 * s, 0.0]))  # 2 cm short of the seat
    t = 1.0
    while t < 1.0 + 3 * CFG.pose_lost_timeout_s:
        assert logic.step(t, _inputs(near, station=None)) == Phase.DOCK
        t += DT
    # The fiducials lost too: the attempt fails (after their own timeout).
    while logic.phase == Phase.DOCK and t < 10.0:
        logic.step(t, _inputs(near, station=None, valid=2))
        t += DT
    assert logic.phase == Phase.BRAKE
    assert logic.reason in (AbortReason.FEATURES_LOST, AbortReason.POSE_LOST)


def test_a_dock_attempt_has_a_time_limit():
    logic = _in_dock()
    aligned = _pose6(aligned_pose_W(STATION, CFG.align_standoff_m))
    t = DT
    while logic.phase == Phase.DOCK and t < CFG.dock_timeout_s + 1.0:
        logic.step(t, _inputs(aligned))
        t += DT
    assert logic.phase == Phase.BRAKE and logic.reason == AbortReason.DOCK_TIMEOUT
    assert t == pytest.approx(CFG.dock_timeout_s + 2 * DT, abs=DT)


def test_three_fiducials_suffice_for_align_to_dock_and_for_docking():
    logic = SupervisorLogic(CFG)
    aligned = _pose6(aligned_pose_W(STATION, CFG.align_standoff_m))
    logic.step(0.0, _inputs(aligned, valid=3))
    assert logic.step(DT, _inputs(aligned, valid=3)) == Phase.DOCK
    docked = _pose6(docked_robot_pose_W(STATION))
    t = 2 * DT
    while logic.phase == Phase.DOCK and t < 10.0:
        logic.step(t, _inputs(docked, valid=3))
        t += DT
    assert logic.phase == Phase.DOCKED
    # Two are not enough: a failure after the timeout.
    two = _in_dock()
    t = 1.0
    while two.phase == Phase.DOCK and t < 5.0:
        two.step(t, _inputs(aligned, valid=2))
        t += DT
    assert two.reason == AbortReason.FEATURES_LOST
    assert t - 1.0 == pytest.approx(CFG.features_lost_timeout_s + 2 * DT, abs=DT)


def test_features_lost_is_not_an_abort_in_align_and_recovers_in_dock():
    logic = SupervisorLogic(CFG)
    x6 = _pose6([1.9, 0.25, 0.1])
    for i in range(40):
        assert logic.step(i * DT, _inputs(x6, valid=0)) == Phase.ALIGN
    logic = _in_dock()
    aligned = _pose6(aligned_pose_W(STATION, CFG.align_standoff_m))
    t = 1.0
    for _ in range(3):  # short dropouts below the timeout never abort
        for _i in range(int(CFG.features_lost_timeout_s / DT) - 2):
            assert logic.step(t, _inputs(aligned, valid=2)) == Phase.DOCK
            t += DT
        assert logic.step(t, _inputs(aligned)) == Phase.DOCK
        t += DT


def test_the_supervisors_memory_lives_in_its_context():
    """Two contexts of one DockingSupervisor evolve independently (nothing is kept in the
    Python object): one reaches ALIGN, the other, without a station estimate, stays in SEARCH."""
    from drake_dock.systems.docking_supervisor import DockingSupervisor

    system = DockingSupervisor(CFG)
    X_WS = RigidTransform(RotationMatrix.MakeZRotation(STATION[2]), [*STATION[:2], 0.0])
    contexts = []
    for valid in (True, False):
        context = system.CreateDefaultContext()
        system.GetInputPort("robot_state").FixValue(context, _pose6([1.9, 0.25, 0.1]))
        system.GetInputPort("station_pose_estimate").FixValue(
            context, StationPoseEstimate(X_WS=X_WS, valid=valid)
        )
        system.GetInputPort("features_valid").FixValue(context, np.ones(4))
        contexts.append(context)
    simulators = [Simulator(system, context) for context in contexts]
    for k in range(1, 4):  # interleaved
        for simulator in simulators:
            simulator.AdvanceTo(0.1 * k)
    phases = [system.GetOutputPort("phase").Eval(c)[0] for c in contexts]
    assert phases == [Phase.ALIGN, Phase.SEARCH]
    assert system.supervisor_state(contexts[1]).pose_lost_since == pytest.approx(0.0)


def test_planar_pose_of_an_estimate_only_when_valid_and_finite():
    X = RigidTransform(RotationMatrix.MakeZRotation(0.3), [1.0, 2.0, 0.0])
    valid = StationPoseEstimate(X_WS=X, valid=True)
    np.testing.assert_allclose(station_xy_yaw_from_estimate(valid), [1, 2, 0.3])
    assert station_xy_yaw_from_estimate(StationPoseEstimate(X_WS=X, valid=False)) is None
    assert station_xy_yaw_from_estimate(None) is None
    X_nan = RigidTransform(RotationMatrix.MakeZRotation(0.3), [np.nan, 2.0, 0.0])
    assert station_xy_yaw_from_estimate(StationPoseEstimate(X_WS=X_nan, valid=True)) is None
    raw = station_xy_yaw_from_estimate(
        StationPoseEstimate(X_WS=X_nan, valid=True), finite_only=False
    )
    assert np.isnan(raw[0]) and raw[1] == 2.0


def _supervisor_system(cfg=CFG, recovery=None):
    from drake_dock.systems.docking_supervisor import DockingSupervisor

    system = DockingSupervisor(cfg, recovery=recovery)
    context = system.CreateDefaultContext()
    system.GetInputPort("features_valid").FixValue(context, np.ones(4))
    return system, context, Simulator(system, context)


def _estimate(valid=True):
    X_WS = RigidTransform(RotationMatrix.MakeZRotation(STATION[2]), [*STATION[:2], 0.0])
    return StationPoseEstimate(X_WS=X_WS, valid=valid)


def test_docking_supervisor_system_ports_and_abort_text():
    cfg = dataclasses.replace(CFG, max_data_age_s=0.3)
    system, context, simulator = _supervisor_system(cfg)
    x6 = _pose6([1.9, 0.25, 0.1])
    system.GetInputPort("robot_state").FixValue(context, x6)
    port = system.GetInputPort("station_pose_estimate")
    port.FixValue(context, _estimate(valid=False))
    simulator.AdvanceTo(0.2)
    assert system.GetOutputPort("phase").Eval(context)[0] == Phase.SEARCH
    assert system.GetOutputPort("attempt").Eval(context)[0] == 1
    port.FixValue(context, _estimate())
    simulator.AdvanceTo(0.4)
    assert system.GetOutputPort("phase").Eval(context)[0] == Phase.ALIGN
    np.testing.assert_allclose(
        system.GetOutputPort("reference").Eval(context)[:3],
        aligned_pose_W(STATION, cfg.align_standoff_m),
    )
    assert system.abort_reason_text(context) is None
    system.GetInputPort("data_age").FixValue(context, [0.5, 0.0])
    simulator.AdvanceTo(0.6)
    assert system.GetOutputPort("phase").Eval(context)[0] == Phase.ABORT
    assert system.GetOutputPort("abort_reason").Eval(context)[0] == AbortReason.STALE_DATA
    assert system.abort_reason_text(context) == "stale_data"
    assert Phase.ALIGN in system.phase_start_times(context)


def test_docking_supervisor_ports_search_to_align_failure_brake_retreat_dock():
    """The recovery sequence through the LeafSystem's ports: SEARCH (no estimate) -> ALIGN (an
    estimate) -> DOCK (at the aligned pose) -> BRAKE (solver failures) -> RETREAT (at rest,
    attempt 2) -> ALIGN -> DOCK."""
    system, context, simulator = _supervisor_system()
    aligned = _pose6(aligned_pose_W(STATION, CFG.align_standoff_m))
    state = system.GetInputPort("robot_state")
    estimate = system.GetInputPort("station_pose_estimate")
    failures = system.GetInputPort("solver_failures")
    phase = system.GetOutputPort("phase")
    state.FixValue(context, aligned)
    estimate.FixValue(context, _estimate(valid=False))
    failures.FixValue(context, [0.0])
    simulator.AdvanceTo(1.0)
    assert phase.Eval(context)[0] == Phase.SEARCH
    estimate.FixValue(context, _estimate())
    simulator.AdvanceTo(1.2)
    assert phase.Eval(context)[0] == Phase.DOCK
    failures.FixValue(context, [float(CFG.max_solver_failures)])
    simulator.AdvanceTo(1.3)
    assert phase.Eval(context)[0] == Phase.BRAKE
    assert system.GetOutputPort("abort_reason").Eval(context)[0] == AbortReason.SOLVER_FAILURES
    failures.FixValue(context, [0.0])
    state.FixValue(context, aligned - [0.3, 0.0, 0.0, 0.0, 0.0, 0.0])  # at rest, 0.3 m nearer
    simulator.AdvanceTo(1.3 + CFG.rest_dwell_s + 0.2)
    assert phase.Eval(context)[0] == Phase.RETREAT
    assert system.GetOutputPort("attempt").Eval(context)[0] == 2
    np.testing.assert_allclose(system.GetOutputPort("reference").Eval(context), aligned)
    state.FixValue(context, aligned)
    simulator.AdvanceTo(2.4)
    assert phase.Eval(context)[0] == Phase.DOCK
    transitions = system.supervisor_state(context).transitions
    assert [tr.phase for tr in transitions][-4:] == [
        Phase.BRAKE,
        Phase.RETREAT,
        Phase.ALIGN,
        Phase.DOCK,
    ]


def _supervisor_at_the_aligned_pose(recovery: RecoveryConfig):
    """The supervisor system with the robot at rest at the aligned pose and a valid estimate."""
    system, context, simulator = _supervisor_system(recovery=recovery)
    aligned = _pose6(aligned_pose_W(STATION, CFG.align_standoff_m))
    system.GetInputPort("robot_state").FixValue(context, aligned)
    system.GetInputPort("station_pose_estimate").FixValue(context, _estimate())
    return system, context, simulator


def test_docking_supervisor_ports_max_attempts_end_at_rest():
    system, context, simulator = _supervisor_at_the_aligned_pose(RecoveryConfig(max_attempts=1))
    simulator.AdvanceTo(0.3)
    assert system.GetOutputPort("phase").Eval(context)[0] == Phase.DOCK
    system.GetInputPort("fov_slack").FixValue(context, [CFG.max_fov_slack + 0.1])
    simulator.AdvanceTo(0.4)
    assert system.GetOutputPort("phase").Eval(context)[0] == Phase.BRAKE
    simulator.AdvanceTo(0.4 + CFG.rest_dwell_s + 0.2)
    assert system.GetOutputPort("phase").Eval(context)[0] == Phase.ABORT
    assert system.abort_reason_text(context) == "fov_slack"
    np.testing.assert_allclose(system.GetOutputPort("reference").Eval(context)[3:], 0.0)


def test_the_mission_budget_spent_brakes_to_rest_then_aborts_in_any_phase():
    """Past recovery.mission_budget_s (from the first odometry sample) the supervisor brakes and
    ends at rest, reason mission_timeout, with no retry; before it nothing changes."""
    recovery = RecoveryConfig(mission_budget_s=5.0)
    aligned = _pose6(aligned_pose_W(STATION, CFG.align_standoff_m))
    moving = _pose6(aligned[:3], v=(0.05, 0.0, 0.0))
    for phase_wanted in (Phase.SEARCH, Phase.DOCK):
        logic = SupervisorLogic(CFG, recovery=recovery)
        t = 2.0  # the first odometry sample: the budget counts from here
        station = None if phase_wanted == Phase.SEARCH else STATION
        while t < 2.0 + 5.0:
            logic.step(t, _inputs(aligned, station=station))
            t += DT
        assert logic.phase == phase_wanted
        assert logic.step(t, _inputs(moving, station=station)) == Phase.BRAKE
        assert logic.reason == AbortReason.MISSION_TIMEOUT
        for _ in range(20):  # still moving: BRAKE holds the robot
            t += DT
            assert logic.step(t, _inputs(moving, station=station)) == Phase.BRAKE
        _rest_steps(logic, t + DT, aligned, _inputs(aligned, station=station))
        assert logic.phase == Phase.ABORT and logic.reason == AbortReason.MISSION_TIMEOUT
        assert logic.attempt == 1


def test_a_recoverable_brake_running_when_the_budget_ends_aborts_instead_of_retrying():
    logic = _in_dock(SupervisorLogic(CFG, recovery=RecoveryConfig(mission_budget_s=1.5)))
    aligned = _pose6(aligned_pose_W(STATION, CFG.align_standoff_m))
    assert logic.step(1.0, _inputs(aligned, solver_failures=9)) == Phase.BRAKE
    assert logic.state.after_brake == Phase.RETREAT
    logic.step(1.6, _inputs(_pose6(aligned[:3], v=(0.05, 0.0, 0.0))))
    assert logic.phase == Phase.BRAKE and logic.reason == AbortReason.MISSION_TIMEOUT
    _rest_steps(logic, 1.6 + DT, aligned)
    assert logic.phase == Phase.ABORT and logic.attempt == 1


def test_the_scenario_default_mission_budget_ends_the_brake_before_the_episode():
    from drake_dock.config.scenario import Scenario, resolved_recovery

    scenario = Scenario(max_duration_s=90.0)
    budget = resolved_recovery(scenario).mission_budget_s
    assert budget == 90.0 - scenario.control.supervisor.brake_timeout_s
    assert resolved_recovery(Scenario(max_duration_s=4.0)).mission_budget_s is None
    scenario.recovery = RecoveryConfig(mission_budget_s=30.0)
    assert resolved_recovery(scenario).mission_budget_s == 30.0


def test_docking_supervisor_ports_mission_budget_ends_in_abort_at_rest():
    budget = RecoveryConfig(mission_budget_s=1.0)
    system, context, simulator = _supervisor_at_the_aligned_pose(budget)
    simulator.AdvanceTo(0.9)
    assert system.GetOutputPort("phase").Eval(context)[0] == Phase.DOCK
    simulator.AdvanceTo(1.1)
    assert system.GetOutputPort("phase").Eval(context)[0] == Phase.BRAKE
    simulator.AdvanceTo(1.1 + CFG.rest_dwell_s + 0.2)
    assert system.GetOutputPort("phase").Eval(context)[0] == Phase.ABORT
    assert system.abort_reason_text(context) == "mission_timeout"
