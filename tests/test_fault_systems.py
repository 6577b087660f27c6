"""Each fault through the ports of the system that owns its signal: odometry (dropout, jump), the
thrusters (a stuck valve), the plant's docking contact (a station bump), the controller (a solver
stall), the GO-ICP initialiser (a flipped first registration) and the estimate's offset (a wrong
estimate that passes every check)."""

import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource
from pydrake.systems.sensors import ImageDepth32F

from drake_dock.config.control import ControlConfig
from drake_dock.config.scenario import load_scenario
from drake_dock.config.world import ActuationConfig, OdometryConfig
from drake_dock.control.mpvs_policy import STATUS_OK, ControlOutput
from drake_dock.diagram.perception import add_station_pose_estimator
from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.sim.faults import DrawnFault, compose_planar
from drake_dock.sim.rendering import render_frame
from drake_dock.sim.sensor_noise import add_depth_noise
from drake_dock.station.contact import ContactParams
from drake_dock.station.geometry import docked_robot_pose_W
from drake_dock.systems.docking_contact import DockingContact
from drake_dock.systems.estimate_offset import EstimateOffset
from drake_dock.systems.mpvs_controller import MpvsController
from drake_dock.systems.odometry_sensor import OdometrySensor
from drake_dock.systems.thruster_actuator import ThrusterActuator
from drake_dock.vehicle.dynamics import VehicleParams
from drake_dock.vehicle.frames import planar_from_pose

TRUE_STATE = np.array([1.5, 0.2, 0.1, 0.01, -0.02, 0.0])


def _read(simulator, system, port):
    return system.GetOutputPort(port).Eval(system.GetMyContextFromRoot(simulator.get_context()))


def _depth_image(depth):
    image = ImageDepth32F(depth.shape[1], depth.shape[0])
    image.mutable_data[:, :, 0] = depth
    return image


def _driven(system, port, value):
    """``system`` with its input ``port`` held at ``value``, in a simulator."""
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
    builder.AddSystem(system)
    builder.Connect(source.get_output_port(), system.GetInputPort(port))
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    return simulator


# --- Odometry -----------------------------------------------------------------------------------


def test_odometry_dropout_delivers_no_sample_during_its_window():
    fault = DrawnFault("odometry_dropout", start_s=0.5, end_s=0.8)
    sensor = OdometrySensor(OdometryConfig(rate_hz=50.0, latency_s=0.02), 0, [fault])
    simulator = _driven(sensor, "true_state", TRUE_STATE)
    simulator.AdvanceTo(0.49)
    assert _read(simulator, sensor, "measurement_time")[0] == pytest.approx(0.46)
    simulator.AdvanceTo(0.815)  # the last sample before the window was measured at 0.48
    assert _read(simulator, sensor, "measurement_time")[0] == pytest.approx(0.48)
    simulator.AdvanceTo(0.825)  # the first one after it, measured at 0.80, came at 0.82
    assert _read(simulator, sensor, "measurement_time")[0] == pytest.approx(0.80)


def test_odometry_jump_moves_the_pose_of_the_samples_measured_in_its_window():
    offset = (0.03, -0.02, math.radians(1.5))
    fault = DrawnFault("odometry_jump", start_s=0.3, end_s=0.6, offset=offset)
    sensor = OdometrySensor(OdometryConfig(rate_hz=50.0), 0, [fault])
    simulator = _driven(sensor, "true_state", TRUE_STATE)
    simulator.AdvanceTo(0.25)
    np.testing.assert_allclose(_read(simulator, sensor, "robot_state"), TRUE_STATE)
    simulator.AdvanceTo(0.45)
    np.testing.assert_allclose(
        _read(simulator, sensor, "robot_state"), TRUE_STATE + np.r_[offset, 0, 0, 0]
    )
    simulator.AdvanceTo(0.7)
    np.testing.assert_allclose(_read(simulator, sensor, "robot_state"), TRUE_STATE)


# --- Thrusters ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "mode, index, command, before, after",
    [
        # Pair 0's "+" thruster shut: u_0 > 0 gives nothing, u_0 < 0 still works.
        ("stuck_off", 0, [0.5, 0, 0, 0], [0.5, 0, 0, 0], [0.0, 0, 0, 0]),
        ("stuck_off", 0, [-0.5, 0, 0, 0], [-0.5, 0, 0, 0], [-0.5, 0, 0, 0]),
        # Pair 1's "-" thruster open: full force with no command; cancelled by its opposite.
        ("stuck_on", 3, [0, 0, 0, 0], [0, 0, 0, 0], [0, -1.0, 0, 0]),
        ("stuck_on", 3, [0, 1.0, 0, 0.3], [0, 1.0, 0, 0.3], [0, 0.0, 0, 0.3]),
    ],
)
def test_a_failed_thruster_ignores_the_command_from_its_start(mode, index, command, before, after):
    fault = DrawnFault("thruster_failure", start_s=0.2, end_s=math.inf, index=index, mode=mode)
    actuator = ThrusterActuator(ActuationConfig(thrusters="continuous"), [1.0] * 8, [fault])
    simulator = _driven(actuator, "thrust_command", command)
    simulator.AdvanceTo(0.15)
    np.testing.assert_allclose(_read(simulator, actuator, "applied_command"), before)
    simulator.AdvanceTo(0.3)
    np.testing.assert_allclose(_read(simulator, actuator, "applied_command"), after)


def test_a_stuck_on_valve_fires_through_the_pwm_periods():
    fault = DrawnFault("thruster_failure", start_s=0.0, end_s=math.inf, index=4, mode="stuck_on")
    scales = [1.0, 1.0, 1.0, 1.0, 1.1, 1.0, 1.0, 1.0]
    pwm = ActuationConfig(thrusters="pwm", pwm_period_s=0.1, min_pulse_s=0.01, valve_delay_s=0.01)
    actuator = ThrusterActuator(pwm, scales, [fault])
    simulator = _driven(actuator, "thrust_command", [0.0, 0.0, -0.5, 0.0])
    applied = []
    for k in range(100):
        simulator.AdvanceTo(0.2 + 0.002 * k)
        applied.append(_read(simulator, actuator, "applied_command")[2])
    # Thruster 4 (1.1 x F_max) always on, thruster 5 half the time: 1.1 - 0.5 on average.
    assert np.mean(applied) == pytest.approx(0.6, abs=0.02)
    assert min(applied) == pytest.approx(0.1) and max(applied) == pytest.approx(1.1)


# --- The plant: the station's contact -----------------------------------------------------------


def test_a_station_bump_moves_the_guide_the_probe_meets():
    vehicle = VehicleParams()
    station = (0.0, 0.0, 0.0)
    # The robot 2 cm short of the docked pose along the docking axis: not touching the guide.
    x, y, yaw = docked_robot_pose_W(station)
    state = np.array([x + 0.02, y, yaw, 0.0, 0.0, 0.0])
    bump = DrawnFault("station_bump", start_s=0.5, end_s=math.inf, offset=(0.03, 0.0, 0.0))
    contact = DockingContact(station, vehicle, ContactParams(), [bump])
    simulator = _driven(contact, "robot_state", state)

    def force():
        return np.linalg.norm(_read(simulator, contact, "planar_wrench_W")[:2])

    simulator.AdvanceTo(0.4)
    assert force() == 0.0
    simulator.AdvanceTo(0.6)  # the station came 3 cm towards the robot: 1 cm into the seat
    assert force() > 10.0


# --- The controller: a solver stall -------------------------------------------------------------


class _CountingPolicy:
    """A policy whose k-th solve commands u_0 = 0.01 k and takes no time of its own."""

    def __init__(self, N):
        self.N, self.calls = N, 0
        self.failures = 0
        self.last_runtime_s = 0.0

    def step(self, t, *args):
        self.calls += 1
        u = np.array([0.01 * self.calls, 0.0, 0.0, 0.0])
        Z, U = np.zeros((self.N + 1, 18)), np.tile(u, (self.N, 1))
        return ControlOutput(u, Z, U, 1.0, STATUS_OK, 0, 0.0)


def test_a_solver_stall_delays_the_command_of_every_solve_it_slows():
    control = ControlConfig()  # updates every 1/15 s
    stall = DrawnFault("solver_stall", start_s=0.5, end_s=1.0, extra_s=0.1)
    policy = _CountingPolicy(control.horizon_steps)
    controller = MpvsController(control, VehicleParams(), np.eye(3), policy, faults=[stall])
    context = controller.CreateDefaultContext()
    for name, size in (("robot_state", 6), ("features_px", 8), ("depths", 4), ("reference", 6)):
        controller.GetInputPort(name).FixValue(context, np.zeros(size))
    controller.GetInputPort("features_valid").FixValue(context, np.ones(4))
    controller.GetInputPort("weights").FixValue(context, [1.0, 0.0])
    controller.GetInputPort("phase").FixValue(context, [1.0])
    controller.GetInputPort("station_pose_estimate").FixValue(context, StationPoseEstimate())
    simulator = Simulator(controller, context)
    simulator.Initialize()
    port = controller.GetOutputPort("thrust_command")

    def command_at(t):
        simulator.AdvanceTo(t)
        return port.Eval(context)[0]

    period = control.period_s
    # Update k runs at k * period; outside the stall its command is in effect at once.
    assert command_at(3 * period + 0.01) == pytest.approx(0.04)
    # Update 8 (t = 0.533) is stalled: until 0.633 the command of update 7 stays in effect, and
    # the solver is busy at update 9 (0.6), which is skipped.
    assert command_at(8 * period + 0.09) == pytest.approx(0.08)
    assert command_at(8 * period + 0.105) == pytest.approx(0.09)
    # The next solve starts at update 10 (0.667), its command in effect at 0.767.
    assert command_at(10 * period + 0.09) == pytest.approx(0.09)
    assert command_at(10 * period + 0.105) == pytest.approx(0.10)
    # After the stall the commands are on time again.
    assert command_at(17 * period + 0.01) == command_at(17 * period + 0.06)


# --- The GO-ICP initialiser: a flipped first registration ---------------------------------------


def test_goicp_flip_returns_the_twin_once_and_the_tracker_rejects_it():
    scenario = load_scenario(data="faults: [{kind: goicp_flip}]")
    scenario.perception.pipelined = False
    pose = (1.9, 0.25, math.radians(5.0))
    depth = add_depth_noise(
        render_frame(scenario, pose).depth, scenario.noise, np.random.default_rng(0)
    )
    builder = DiagramBuilder()
    frames = builder.AddSystem(ConstantValueSource(AbstractValue.Make(_depth_image(depth))))
    state = builder.AddSystem(ConstantVectorSource(np.r_[pose, 0, 0, 0]))
    estimator = add_station_pose_estimator(builder, scenario)
    builder.Connect(frames.get_output_port(), estimator.depth_image)
    builder.Connect(state.get_output_port(), estimator.robot_state)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    initializer = diagram.GetSubsystemByName("goicp_initializer")
    tracker = diagram.GetSubsystemByName("gicp_tracker")
    seen = {}
    for t in np.arange(0.05, 1.5, 0.05):
        simulator.AdvanceTo(t)
        initial = _read(simulator, initializer, "initial_pose")
        seen.setdefault(initial.initialization_id, initial.X_WS.GetAsMatrix4())
        estimate = _read(simulator, tracker, "station_pose_estimate")
        if estimate.lost:
            seen.setdefault("lost", estimate.note)
    # The first registration: upside down about the face normal, same place on the floor.
    flipped, second = seen[1], seen[2]
    assert flipped[2, 2] == pytest.approx(-1.0, abs=0.02)
    np.testing.assert_allclose(planar_from_pose(RigidTransform(flipped)), [0, 0, 0], atol=0.02)
    # The tracker rejects the twin (its tilt gate; its fitness gate did before the preprocessor's
    # point order changed: the twin's fitness 0.63 against 0.5) ...
    assert seen.get("lost", "").startswith("tilted")
    assert second[2, 2] == pytest.approx(1.0, abs=0.01)  # ... and the next one is upright
    final = _read(simulator, tracker, "station_pose_estimate")
    assert final.valid and final.initialization_id == 2
    assert np.linalg.norm(final.X_WS.translation()) < 0.01


def test_estimate_offset_moves_valid_estimates_in_their_station_frame_while_on():
    faults = [
        DrawnFault("estimate_offset", 1.0, 2.0, offset=(-0.3, 0.05, math.radians(4.0))),
        DrawnFault("estimate_offset", 1.5, 3.0, offset=(0.1, 0.0, 0.0)),
        DrawnFault("station_bump", 0.0, math.inf, offset=(1.0, 1.0, 1.0)),  # not its kind
    ]
    system = EstimateOffset(faults)
    context = system.CreateDefaultContext()
    station = (0.4, -0.2, math.radians(30.0))
    X_WS = RigidTransform(RollPitchYaw(0, 0, station[2]), [station[0], station[1], 0.0])
    estimate = StationPoseEstimate(X_WS=X_WS, valid=True, fitness=0.8, timestamp_s=0.5)
    port = system.GetInputPort("station_pose_estimate")
    port.FixValue(context, estimate)
    out = system.GetOutputPort("station_pose_estimate")

    def planar_at(t):
        context.SetTime(t)
        value = out.Eval(context)
        assert value.fitness == 0.8 and value.timestamp_s == 0.5 and value.valid
        return np.array(planar_from_pose(value.X_WS))

    np.testing.assert_allclose(planar_at(0.5), station, atol=1e-12)  # not yet
    first = compose_planar(station, faults[0].offset)
    np.testing.assert_allclose(planar_at(1.2), first, atol=1e-12)
    both = compose_planar(first, faults[1].offset)  # composed in the scenario's order
    np.testing.assert_allclose(planar_at(1.7), both, atol=1e-12)
    np.testing.assert_allclose(
        planar_at(2.5), compose_planar(station, faults[1].offset), atol=1e-12
    )
    # An invalid estimate passes as it came (its pose is not used).
    port.FixValue(context, StationPoseEstimate(X_WS=X_WS, valid=False))
    context.SetTime(1.2)
    assert not out.Eval(context).valid
    np.testing.assert_allclose(out.Eval(context).X_WS.GetAsMatrix4(), X_WS.GetAsMatrix4())
