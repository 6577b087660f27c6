"""The real robot's world, one effect at a time through its system's ports: odometry (latency,
noise, dropouts, stamps), PWM valves (mean force = command), the plant mismatch (the plant is not
the model), the floor tilt and drag, the controller's compute delay, the per-episode draw."""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_dock.config.scenario import Scenario
from drake_dock.config.world import ActuationConfig, OdometryConfig
from drake_dock.diagram.sim_robot import SimulatedRobot
from drake_dock.sim.valves import plan_period
from drake_dock.sim.world import draw_world, episode_world
from drake_dock.systems.odometry_sensor import DataAge, OdometrySensor
from drake_dock.systems.thruster_actuator import RESOLUTION_S, ThrusterActuator
from drake_dock.vehicle.dynamics import rk4_step


def _odometry_diagram(config: OdometryConfig):
    from pydrake.systems.primitives import Multiplexer, Sine

    builder = DiagramBuilder()
    # x = t (a unit-slope "sine" of tiny frequency is a ramp over the test); the rest zero.
    ramp = builder.AddSystem(Sine(amplitude=1e4, frequency=1e-4, phase=0.0, size=1))
    zeros = builder.AddSystem(ConstantVectorSource(np.zeros(5)))
    mux = builder.AddSystem(Multiplexer([1, 5]))
    builder.Connect(ramp.get_output_port(0), mux.get_input_port(0))
    builder.Connect(zeros.get_output_port(), mux.get_input_port(1))
    sensor = builder.AddSystem(OdometrySensor(config, seed=4))
    builder.Connect(mux.get_output_port(), sensor.GetInputPort("true_state"))
    age = builder.AddSystem(DataAge())
    builder.Connect(sensor.GetOutputPort("measurement_time"), age.GetInputPort("odometry_time"))
    diagram = builder.Build()
    return diagram, sensor, age


def test_odometry_arrives_its_latency_after_it_was_measured():
    config = OdometryConfig(rate_hz=50.0, latency_s=0.03)
    diagram, sensor, age = _odometry_diagram(config)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    seen = []
    for k in range(1, 60):
        simulator.AdvanceTo(k * 0.005)
        sensor_context = sensor.GetMyContextFromRoot(context)
        measured = sensor.GetOutputPort("measurement_time").Eval(sensor_context)[0]
        x = sensor.GetOutputPort("robot_state").Eval(sensor_context)[0]
        seen.append((context.get_time(), measured, x))
    for t, measured, x in seen:
        assert x == pytest.approx(measured, abs=1e-6)  # the sample of the ramp at its time
        if t >= 0.03:  # before: the sample delivered at initialisation
            # The newest delivered sample was measured 30-50 ms ago (latency + one period).
            assert 0.03 - 1e-9 <= t - measured < 0.03 + 0.02 + 1e-9, (t, measured)
    ages = age.GetOutputPort("data_age").Eval(age.GetMyContextFromRoot(context))
    assert 0.03 - 1e-9 <= ages[0] < 0.05 + 1e-9 and ages[1] == 0.0


def test_odometry_noise_has_the_configured_sigma_and_dropouts_happen():
    from drake_dock.systems.odometry_sensor import noisy_sample

    config = OdometryConfig(position_sigma_m=0.002, yaw_sigma_deg=0.2, velocity_sigma_m_s=0.005)
    rng = np.random.default_rng(0)
    samples = np.array([noisy_sample(np.zeros(6), config, rng) for _ in range(4000)])
    np.testing.assert_allclose(samples[:, :2].std(axis=0), 0.002, rtol=0.06)
    assert samples[:, 2].std() == pytest.approx(np.radians(0.2), rel=0.06)
    np.testing.assert_allclose(samples[:, 3:5].std(axis=0), 0.005, rtol=0.06)
    assert abs(samples.mean(axis=0)).max() < 3e-4
    # With 30 % dropouts the delivered sample is sometimes two periods old.
    diagram, sensor, age = _odometry_diagram(OdometryConfig(rate_hz=50.0, dropout=0.3))
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    lags = []
    for k in range(1, 200):
        simulator.AdvanceTo(k * 0.02 + 0.001)
        lags.append(age.GetOutputPort("data_age").Eval(age.GetMyContextFromRoot(context))[0])
    lags = np.array(lags)
    assert 0.15 < np.mean(lags > 0.015) < 0.45  # ~30 % of the samples lost


def test_pwm_mean_force_equals_the_command():
    """Over 20 periods the valves deliver the command within one timer step per period (the
    carry keeps what rounding and the minimum pulse hold back); a tiny command still fires,
    now and then."""
    for u in ([0.5, -0.25, 0.03, -1.0], [0.013, 0.5, 0.999, 0.0]):
        carry = np.zeros(4)
        fired = np.zeros(4)
        for k in range(20):
            plan, carry = plan_period(np.array(u), carry, 0.1 * k, 0.1, 0.01, RESOLUTION_S)
            assert np.all((plan.widths_s == 0) | (plan.widths_s >= 0.01 - 1e-12))
            fired += plan.signs * plan.widths_s
        np.testing.assert_allclose(fired / 2.0, u, atol=RESOLUTION_S / 0.1 / 20 + 0.01 / 2.0)


def test_pwm_valves_through_the_systems_ports():
    config = ActuationConfig(
        thrusters="pwm", pwm_period_s=0.1, min_pulse_s=0.01, valve_delay_s=0.01
    )
    scales = (1.1, 0.9, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    actuator = ThrusterActuator(config, scales)
    context = actuator.CreateDefaultContext()
    actuator.GetInputPort("thrust_command").FixValue(context, [0.4, 0.0, -1.0, 0.0])
    simulator = Simulator(actuator, context)
    trace = []
    for k in range(1, 201):
        simulator.AdvanceTo(k * RESOLUTION_S)
        trace.append(actuator.GetOutputPort("applied_command").Eval(context).copy())
    trace = np.array(trace)  # 0.4 s
    # Channel 0: 40 % duty of the "+" thruster (scale 1.1), opening 10 ms after each period.
    assert set(np.round(np.unique(trace[:, 0]), 6)) <= {0.0, 1.1}
    assert np.mean(trace[:, 0] > 0) == pytest.approx(0.4, abs=0.03)
    first_on = np.argmax(trace[:, 0] > 0) * RESOLUTION_S
    assert first_on == pytest.approx(0.01, abs=RESOLUTION_S + 1e-9)
    # Channel 2: fully on, "-" thruster; channels 1 and 3 off.
    assert np.all(trace[10:, 2] == -1.0) and np.all(trace[:, [1, 3]] == 0.0)


def _free_flight(scenario: Scenario, u, seconds: float = 3.0):
    builder = DiagramBuilder()
    robot = builder.AddSystem(SimulatedRobot(scenario, with_camera=False))
    source = builder.AddSystem(ConstantVectorSource(np.asarray(u, dtype=float)))
    builder.Connect(source.get_output_port(), robot.GetInputPort("thrust_command"))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(seconds)
    context = robot.GetMyContextFromRoot(simulator.get_context())
    return robot.GetOutputPort("true_state").Eval(context)


def _model_flight(scenario: Scenario, u, seconds: float = 3.0):
    pose = scenario.robot_initial_pose
    x = np.array([*pose.xy_yaw(), 0.0, 0.0, 0.0])
    for _ in range(int(seconds / 0.001)):
        x = rk4_step(x, np.asarray(u, dtype=float), 0.001, scenario.vehicle)
    return x


def test_the_mismatched_plant_is_not_the_model_by_the_configured_amounts():
    u = [0.3, 0.3, 0.0, 0.0]  # straight along the body's +x
    nominal = Scenario()
    x_model = _model_flight(nominal, u)
    np.testing.assert_allclose(_free_flight(nominal, u)[:5], x_model[:5], atol=2e-3)
    heavier = Scenario()
    heavier.mismatch.mass_scale = [1.25, 1.25]
    x_heavy = _free_flight(heavier, u)
    # Same thrust, 25 % more mass: 1/1.25 of the model's acceleration.
    assert (x_heavy[3]) == pytest.approx(x_model[3] / 1.25, rel=0.01)
    weaker = Scenario()
    weaker.mismatch.thrust_scale = [0.8, 0.8]
    assert _free_flight(weaker, u)[3] == pytest.approx(0.8 * x_model[3], rel=0.01)
    offset = Scenario()
    offset.mismatch.com_offset_m = [0.02, 0.02]  # dock's midpoint: +x of the base
    x_offset = _free_flight(offset, [0.3, 0.3, 0.3, 0.3])
    assert abs(x_offset[5]) > 1e-3  # a force through the centre now turns the robot


def test_a_tilted_floor_pushes_with_m_g_sin_tilt_and_drag_slows():
    tilted = Scenario()
    tilted.disturbance.floor_tilt_deg = [0.05, 0.05]  # +x in dock's draw
    x = _free_flight(tilted, np.zeros(4), seconds=2.0)
    a = 9.81 * np.sin(np.radians(0.05))
    assert x[3] == pytest.approx(a * 2.0, rel=0.02) and abs(x[4]) < 1e-9
    world = draw_world(tilted, np.random.default_rng(1))
    assert np.hypot(*world.tilt_force_W_n) == pytest.approx(16.8 * a, rel=1e-6)


def test_ranges_are_midpoints_for_dock_and_drawn_per_episode_in_campaigns():
    scenario = Scenario()
    scenario.mismatch.mass_scale = [0.9, 1.1]
    scenario.actuation.force_scale_sigma = 0.05
    assert episode_world(scenario).mass_scale == pytest.approx(1.0)
    scenario.world_draw = "random"
    draws = []
    for seed in range(5):
        drawn = dataclasses.replace(scenario, seed=seed)
        draws.append(episode_world(drawn).mass_scale)
        assert episode_world(drawn).mass_scale == draws[-1]  # the seed fixes the draw
    assert len(set(draws)) == 5 and all(0.9 <= m <= 1.1 for m in draws)
    scales = episode_world(scenario).thruster_scales
    assert len(scales) == 8 and np.std(scales) > 0


def test_each_ablation_variant_is_the_ideal_world_plus_one_effect():
    from pydrake.common.yaml import yaml_dump_typed

    from drake_dock.config.scenario import load_scenario
    from drake_dock.evaluation.ablation import EFFECTS, variants
    from drake_dock.util.paths import DIAGRAMS_DIR

    ideal = load_scenario(DIAGRAMS_DIR / "ideal.yaml")
    real = load_scenario(DIAGRAMS_DIR / "sim.yaml")
    worlds = variants(ideal, real)
    assert set(worlds) == {"ideal", *EFFECTS, "all (sim.yaml)"}
    ideal_text = yaml_dump_typed(ideal).splitlines()
    for effect in EFFECTS:
        changed = set(yaml_dump_typed(worlds[effect]).splitlines()) ^ set(ideal_text)
        assert changed, effect  # sim.yaml really sets the effect
    assert worlds["pwm_thrusters"].actuation.thrusters == "pwm"
    assert worlds["pwm_thrusters"].odometry == ideal.odometry
    assert worlds["odometry"].actuation == ideal.actuation


def test_pwm_valves_skip_no_switch_against_the_valve_model_at_every_tick():
    """The actuator, whose updates return at once until the next possible switch, against the
    valve model applied at every timer tick (plan at each period start, valve state and
    failures at each tick), for commands that change every control period and a valve that
    sticks open for a while."""

    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from drake_dock.sim.faults import DrawnFault
    from drake_dock.sim.valves import pair_forces, thruster_openings, valve_thrust

    config = ActuationConfig(
        thrusters="pwm", pwm_period_s=0.1, min_pulse_s=0.01, valve_delay_s=0.01
    )
    scales = np.array([1.1, 0.9, 1.0, 1.05, 0.95, 1.0, 1.0, 1.02])
    fault = DrawnFault("thruster_failure", start_s=0.913, end_s=1.37, index=5, mode="stuck_on")
    rng = np.random.default_rng(4)
    period = 1.0 / 15.0  # the controller's commands
    knots = np.arange(0.0, 2.2, period)
    commands = rng.uniform(-1.0, 1.0, (4, len(knots))) * (rng.random((4, len(knots))) < 0.8)
    source = PiecewisePolynomial.ZeroOrderHold(knots, commands)
    builder = DiagramBuilder()
    command = builder.AddSystem(TrajectorySource(source))
    actuator = builder.AddSystem(ThrusterActuator(config, scales, [fault]))
    builder.Connect(command.get_output_port(), actuator.GetInputPort("thrust_command"))
    simulator = Simulator(builder.Build())
    context = actuator.GetMyContextFromRoot(simulator.get_context())
    plans, carry, expected, got = [], np.zeros(4), [], []
    for k in range(1000):  # 2 s of timer ticks
        t = k * RESOLUTION_S
        if k % 50 == 0:
            plan, carry = plan_period(
                np.clip(source.value(t).ravel(), -1, 1), carry, t, 0.1, 0.01, RESOLUTION_S
            )
            plans = (plans + [plan])[-2:]
        on = valve_thrust(plans, t, 0.01)
        stuck = [5] if fault.active(t) else []
        expected.append(pair_forces(thruster_openings(on, (), stuck), scales))
        simulator.AdvanceTo(t + 0.5 * RESOLUTION_S)  # the update at t is done
        got.append(actuator.GetOutputPort("applied_command").Eval(context).copy())
    np.testing.assert_allclose(np.array(got), np.array(expected), atol=1e-12)
    # The valves switch at a few ticks of each period, not at every tick.
    switching = np.mean(np.any(np.diff(np.array(got), axis=0) != 0, axis=1))
    assert 0.01 < switching < 0.3
