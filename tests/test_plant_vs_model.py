"""The MultibodyPlant free-flyer and the prediction model (3.13) agree in free flight."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource

from drake_dock.config.scenario import Scenario
from drake_dock.diagram.builder import ThrustSchedule
from drake_dock.diagram.sim_robot import SimulatedRobot
from drake_dock.vehicle.dynamics import rk4_step

SCHEDULE = ThrustSchedule(
    times=[0.0, 2.0, 4.0, 6.0, 8.0],
    commands=[
        [0.6, 0.2, -0.3, 0.1],
        [-0.4, 0.1, 0.8, 0.8],
        [0.2, -0.9, 0.0, -0.5],
        [1.0, 1.0, -1.0, -1.0],
        [-0.3, 0.3, 0.2, -0.6],
    ],
)


def _model_trajectory(x0, schedule, t_end, dt):
    """Integrate (3.13) with RK4 at a fine step, u piecewise constant on the schedule."""
    x = np.array(x0, dtype=float)
    t = 0.0
    times = np.asarray(schedule.times)
    while t < t_end - 1e-12:
        k = np.searchsorted(times, t + 1e-12, side="right") - 1
        # Never step across a switching time.
        t_next = min(t + dt, t_end, times[k + 1] if k + 1 < len(times) else np.inf)
        x = rk4_step(x, np.asarray(schedule.commands[k]), t_next - t, Scenario().vehicle)
        t = t_next
    return x


@pytest.mark.parametrize("time_step", [0.0])
def test_plant_and_prediction_model_agree_over_10_s(time_step):
    scenario = Scenario()
    scenario.simulation.plant_time_step_s = time_step
    scenario.robot_initial_pose.x, scenario.robot_initial_pose.y = 1.0, -0.5
    scenario.robot_initial_pose.yaw_deg = 20.0
    builder = DiagramBuilder()
    robot = builder.AddSystem(SimulatedRobot(scenario, with_camera=False))
    source = builder.AddSystem(TrajectorySource(SCHEDULE.trajectory()))
    builder.Connect(source.get_output_port(), robot.GetInputPort("thrust_command"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    if time_step == 0.0:
        simulator.get_mutable_integrator().set_target_accuracy(
            scenario.simulation.integrator_accuracy
        )
    simulator.AdvanceTo(10.0)
    x_plant = robot.GetOutputPort("robot_state").Eval(
        robot.GetMyContextFromRoot(simulator.get_context())
    )

    x0 = [1.0, -0.5, np.deg2rad(20.0), 0.0, 0.0, 0.0]
    x_model = _model_trajectory(x0, SCHEDULE, 10.0, 0.001)
    moved = np.linalg.norm(x_model[:2] - np.asarray(x0[:2]))
    assert moved > 1.0, "the thrust sequence must actually move the robot"
    assert np.linalg.norm(x_plant[:2] - x_model[:2]) < 1e-3
    assert abs(np.rad2deg(x_plant[2] - x_model[2])) < 0.01
    np.testing.assert_allclose(x_plant[3:], x_model[3:], atol=1e-3)


def test_fixed_step_rk2_matches_a_tight_rk3_under_pwm_thrust():
    """simulation.integrator runge_kutta2 (2 ms steps, ended by the valves' 2 ms updates) against
    error-controlled RK3 at 1e-10 on sim.yaml's plant (PWM valves, mismatch, drag, tilt), over
    6 s of a constant command: the fixed steps never cross a valve switch, so they agree to
    well under a millimetre, at 2 force evaluations a step instead of 3."""
    from pydrake.systems.primitives import ConstantVectorSource

    from drake_dock.config.scenario import load_scenario
    from drake_dock.evaluation.episode import configure_integrator
    from drake_dock.util.paths import DIAGRAMS_DIR

    def final_state(integrator: str):
        scenario = load_scenario(DIAGRAMS_DIR / "sim.yaml")
        scenario.simulation.integrator = integrator
        scenario.simulation.integrator_accuracy = 1e-10
        builder = DiagramBuilder()
        robot = builder.AddSystem(SimulatedRobot(scenario, with_camera=False))
        source = builder.AddSystem(ConstantVectorSource([0.3, -0.2, 0.6, 0.05]))
        builder.Connect(source.get_output_port(), robot.GetInputPort("thrust_command"))
        simulator = Simulator(builder.Build())
        configure_integrator(simulator, scenario.simulation)
        simulator.AdvanceTo(6.0)
        context = robot.GetMyContextFromRoot(simulator.get_context())
        evaluations = simulator.get_integrator().get_num_derivative_evaluations()
        return robot.GetOutputPort("true_state").Eval(context), evaluations

    x_rk2, n_rk2 = final_state("runge_kutta2")
    x_ref, _ = final_state("runge_kutta3")
    assert np.linalg.norm(x_ref[:2] - [1.9, 0.25]) > 0.1, "the command must move the robot"
    assert np.linalg.norm(x_rk2[:2] - x_ref[:2]) < 1e-5
    assert abs(np.degrees(x_rk2[2] - x_ref[2])) < 1e-3
    np.testing.assert_allclose(x_rk2[3:], x_ref[3:], atol=1e-5)
    assert n_rk2 <= 2 * 6.0 / 0.002 + 10
