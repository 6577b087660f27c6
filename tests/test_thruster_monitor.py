"""Stuck-thruster detection: the odometry's residual against the commanded wrench names the
thruster and its mode, and stays silent for a healthy robot that is not the model; the controller
then flies around it (bounds and cancellation), and the supervisor stops for a stuck-on one."""

import numpy as np
import pytest

from drake_dock.config.control import SupervisorConfig, ThrusterMonitorConfig
from drake_dock.control.supervisor_logic import (
    AbortReason,
    Phase,
    SupervisorInputs,
    SupervisorLogic,
)
from drake_dock.control.thruster_monitor import (
    STUCK_OFF,
    STUCK_ON,
    ThrusterFault,
    ThrusterMonitor,
    commanded_openings,
)
from drake_dock.control.thruster_reallocation import allocate_around, command_bounds
from drake_dock.sim.valves import pair_forces, thruster_openings
from drake_dock.vehicle.dynamics import VehicleParams

VEHICLE = VehicleParams()
DT = 0.002  # integration step [s]


def _wander(t, x):
    """A command that wanders (each pair at its own frequency) and damps the drift."""
    phases = t * np.array([1.3, 0.7, 1.1, 0.5]) + np.arange(4)
    return np.clip(0.3 * np.sin(phases) - 0.3 * x[3:5].sum(), -1.0, 1.0)


def _fly(
    stuck=None,
    seconds=4.0,
    mass_scale=1.0,
    thrust_scale=1.0,
    scales=None,
    seed=0,
    command=None,
):
    """Integrate the planar robot under a wandering command (the plant: per-thruster forces
    with ``stuck`` = (index, mode) applied), sample odometry at 50 Hz with the noise of sim.yaml
    and run the monitor at its period; returns the monitor."""
    rng = np.random.default_rng(seed)
    scales = np.ones(8) if scales is None else np.asarray(scales)
    monitor = ThrusterMonitor(VEHICLE, ThrusterMonitorConfig())
    x = np.array([1.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    sigma = np.array([0.002, 0.002, np.radians(0.2), 0.005, 0.005, np.radians(0.5)])
    m = VEHICLE.mass_kg * mass_scale
    inertia = VEHICLE.inertia_kg_m2[2] * mass_scale
    odometry, u = x.copy(), np.zeros(4)
    for k in range(int(round(seconds / DT))):
        t = k * DT
        if k % 50 == 0:  # a new command every 0.1 s, as a controller would
            u = (
                command(t)
                if command
                else np.clip(
                    0.3 * np.sin(t * np.array([1.3, 0.7, 1.1, 0.5]) + np.arange(4))
                    - 0.3 * x[3:5].sum(),
                    -1,
                    1,
                )
            )
        openings = thruster_openings(u)
        if stuck is not None:
            openings[stuck[0]] = 0.0 if stuck[1] == STUCK_OFF else 1.0
        applied = pair_forces(openings, scales)
        F = VEHICLE.max_thrust_n * thrust_scale
        f_B = F * np.array([applied[0] + applied[1], applied[2] + applied[3]])
        tau = F * VEHICLE.lever_arm_m * (applied[0] - applied[1] + applied[2] - applied[3])
        c, s = np.cos(x[2]), np.sin(x[2])
        a = np.array([c * f_B[0] - s * f_B[1], s * f_B[0] + c * f_B[1]]) / m
        x[3:5] += a * DT
        x[5] += tau / inertia * DT
        x[:3] += x[3:6] * DT
        if k % 10 == 0:  # 50 Hz odometry
            odometry = x + sigma * rng.standard_normal(6)
        if k % 50 == 0:
            monitor.update(t, odometry, u)
    return monitor


@pytest.mark.parametrize("index", range(8))
@pytest.mark.parametrize("mode", [STUCK_ON, STUCK_OFF])
def test_the_stuck_thruster_and_its_mode_are_named(index, mode):
    # A stuck-off thruster shows only when it is asked to fire: command its pair that way.
    pair, sign = index // 2, 1.0 if index % 2 == 0 else -1.0

    def command(t):
        u = 0.15 * np.sin(t * np.array([1.3, 0.7, 1.1, 0.5]))
        u[pair] = 0.6 * sign
        return u

    monitor = _fly((index, mode), command=command if mode == STUCK_OFF else None)
    assert monitor.fault is not None, monitor.last
    assert (monitor.fault.index, monitor.fault.mode) == (index, mode)
    assert monitor.fault.time_s < 1.6  # window 0.8 s + persistence 0.3 s (+ a tick or two)


@pytest.mark.parametrize("dead", range(8))
def test_a_fully_open_thruster_that_does_nothing_is_ambiguous_until_it_is_not(dead):
    from drake_dock.control.thruster_monitor import best_hypothesis, thruster_unit_wrenches

    cfg = ThrusterMonitorConfig()
    openings = np.zeros(8)
    openings[dead] = 1.0
    rho = -thruster_unit_wrenches()[dead]  # exactly what thruster `dead` should have pushed
    # Dead, or its opposite stuck open: the same residual; nothing is declared.
    assert best_hypothesis(rho, openings, cfg) is None
    # Half open, the amplitude tells them apart: stuck off.
    openings[dead] = 0.5
    hypothesis = best_hypothesis(0.5 * rho, openings, cfg)
    assert (hypothesis.index, hypothesis.mode) == (dead, STUCK_OFF)


@pytest.mark.parametrize("seed", range(4))
def test_a_healthy_robot_that_is_not_the_model_raises_nothing(seed):
    rng = np.random.default_rng(seed + 100)
    scales = np.clip(1.0 + 0.05 * rng.standard_normal(8), 0.85, 1.15)
    monitor = _fly(None, seconds=20.0, mass_scale=1.05, thrust_scale=0.9, scales=scales, seed=seed)
    assert monitor.fault is None


def test_no_evidence_is_gathered_near_the_seat():
    monitor = ThrusterMonitor(VEHICLE, ThrusterMonitorConfig())
    x = np.array([1.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    for k in range(40):  # a constant push the command does not explain (the contact)
        x[3] += 0.02
        assert monitor.update(0.1 * k, x, np.zeros(4), excluded=True) is None
    assert len(monitor.samples) == 0


def test_near_the_seat_means_the_probe_tip_at_the_funnel_not_a_small_gap():
    from drake_dock.station.contact import probe_tip_offset_m, tip_near_funnel
    from drake_dock.station.geometry import docked_robot_pose_W

    station = np.array([0.0, 0.0, 0.0])
    docked = docked_robot_pose_W(station)  # the robot's camera looks along -x at the station

    def at(dx, dy, dyaw_deg=0.0):
        return np.array([docked[0] + dx, docked[1] + dy, docked[2] + np.radians(dyaw_deg), 0, 0, 0])

    assert tip_near_funnel(at(0.0, 0.0), station, VEHICLE, 0.01)  # mated
    assert tip_near_funnel(at(0.04, 0.02), station, VEHICLE, 0.01)  # entering the mouth
    assert not tip_near_funnel(at(0.08, 0.0), station, VEHICLE, 0.01)  # 8 cm out
    # A small gap but 10 cm to the side: the tip is beside the funnel, evidence counts.
    assert not tip_near_funnel(at(0.02, 0.10), station, VEHICLE, 0.01)
    # Pivoted about the probe: the centre 10 cm off, the tip still in the bore.
    yaw = np.degrees(np.arcsin(0.10 / probe_tip_offset_m(VEHICLE)))
    assert tip_near_funnel(at(0.02, 0.10, yaw), station, VEHICLE, 0.01)


def test_commanded_openings_split_each_pair():
    np.testing.assert_allclose(
        commanded_openings(np.array([0.5, -0.2, 0.0, 1.0])), [0.5, 0, 0, 0.2, 0, 0, 1.0, 0]
    )


def test_the_controller_flies_around_the_failed_thruster():
    off = ThrusterFault(2, STUCK_OFF, 1.0)  # pair 1's "+" thruster never fires
    lower, upper = command_bounds(off)
    np.testing.assert_allclose(lower, -1.0)
    np.testing.assert_allclose(upper, [1.0, 0.0, 1.0, 1.0])
    np.testing.assert_allclose(allocate_around([0.3, 0.4, -0.2, 0.1], off), [0.3, 0.0, -0.2, 0.1])
    on = ThrusterFault(5, STUCK_ON, 1.0)  # pair 2's "-" thruster always fires
    lower, upper = command_bounds(on)
    assert lower[2] == upper[2] == 0.0
    # Its opposite is kept open (also with zero command: ABORT), the pair cancels itself.
    np.testing.assert_allclose(allocate_around(np.zeros(4), on), [0.0, 0.0, 1.0, 0.0])
    openings = thruster_openings(allocate_around(np.zeros(4), on), stuck_on=[5])
    np.testing.assert_allclose(pair_forces(openings, np.ones(8)), 0.0)


def _rest(x=1.2):
    return SupervisorInputs(
        x6=np.array([x, 0.0, 0.0, 0.0, 0.0, 0.0]),
        station_xy_yaw=np.zeros(3),
        features_valid=np.ones(4, bool),
    )


def test_the_supervisor_brakes_then_aborts_on_a_stuck_on_thruster():
    logic = SupervisorLogic(SupervisorConfig())
    logic.step(0.0, _rest())
    assert logic.phase == Phase.ALIGN
    inputs = _rest()
    inputs.thruster_stuck_on = True
    logic.step(0.1, inputs)
    assert logic.phase == Phase.BRAKE and logic.reason == AbortReason.THRUSTER_FAILURE
    for k in range(2, 20):  # at rest: ABORT after the rest dwell, no retry
        logic.step(0.1 * k, inputs)
    assert logic.phase == Phase.ABORT and logic.reason == AbortReason.THRUSTER_FAILURE
    assert logic.attempt == 1
