"""The blind brake after a stale-odometry abort: its dead reckoning against a fine RK4 of (3.13)
stepped on its own through the same command times (the segment bookkeeping), its plan brought to
rest on the model, the LeafSystem through its ports, and the judge's one exemption for it."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_dock.control.blind_brake import BRAKE_THRUST_MARGIN, DeadReckoner, plan_brake
from drake_dock.control.supervisor_logic import AbortReason, Phase
from drake_dock.evaluation.metrics import EpisodeLog, command_violations
from drake_dock.systems.blind_brake import BlindBrake
from drake_dock.vehicle.dynamics import VehicleParams, rk4_step

PARAMS = VehicleParams()


def _rk4(x6, commands, t0, t1, dt=1e-3):
    """Reference: RK4 of planar_dynamics at 1 ms under piecewise-constant commands, each looked
    up by time (not by the reckoner's segments)."""
    x, t = np.asarray(x6, dtype=float), t0
    while t < t1 - 1e-12:
        u = np.zeros(4)
        for start, cmd in commands:
            if start <= t + 1e-12:
                u = cmd
        h = min(dt, t1 - t)
        x, t = rk4_step(x, u, h, PARAMS), t + h
    return x


def test_dead_reckoning_follows_the_model_under_the_robots_commands():
    x0 = np.array([1.0, 0.2, 0.3, 0.08, -0.03, 0.1])
    commands = [(0.10, np.array([0.5, -0.2, 0.3, 0.0])), (0.35, np.array([-0.4, 0.6, 0.0, 0.8]))]
    reckoner = DeadReckoner(PARAMS)
    reckoner.command(-0.2, np.zeros(4))  # before the sample: dropped by observe
    reckoner.observe(0.0, x0)
    for start, u in commands:
        reckoner.command(start, u)
    predicted = reckoner.predict(0.7)
    reference = _rk4(x0, commands, 0.0, 0.7)
    np.testing.assert_allclose(predicted[3:], reference[3:], atol=2e-4)
    np.testing.assert_allclose(predicted[:3], reference[:3], atol=1e-4)


def test_no_sample_no_prediction():
    assert DeadReckoner(PARAMS).predict(1.0) is None


@pytest.mark.parametrize(
    "x6",
    [
        [0.0, 0.0, 0.0, 0.12, 0.0, 0.0],
        [0.0, 0.0, 0.7, -0.05, 0.09, 0.15],
        [0.0, 0.0, -2.0, 0.0, 0.0, -0.25],
    ],
)
def test_the_plan_brings_the_model_to_rest_within_its_margin(x6):
    plan = plan_brake(0.0, x6, PARAMS, max_duration_s=3.0)
    assert plan.duration_s <= 3.0
    x, t, dt, peak = np.asarray(x6, dtype=float), 0.0, 1e-3, 0.0
    while t < plan.duration_s + 0.2:
        u = plan.command(t, PARAMS)
        peak = max(peak, np.abs(u).max())
        x, t = rk4_step(x, u, dt, PARAMS), t + dt
    assert np.hypot(x[3], x[4]) < 1e-3 and abs(x[5]) < 2e-3
    assert peak <= BRAKE_THRUST_MARGIN + 0.05
    np.testing.assert_allclose(plan.command(plan.duration_s + 0.01, PARAMS), 0.0)


def test_a_bounded_brake_removes_what_its_time_allows():
    plan = plan_brake(0.0, [0, 0, 0, 1.0, 0, 0], PARAMS, max_duration_s=1.0)
    assert plan.duration_s == 1.0
    u = plan.command(0.5, PARAMS)
    assert np.abs(u).max() == pytest.approx(1.0)  # full thrust against the motion, no more


def _brake_simulator(max_s=2.0):
    system = BlindBrake(PARAMS, max_s)
    context = system.CreateDefaultContext()
    ports = {name: system.GetInputPort(name) for name in ("thrust_command", "robot_state")}
    ports["thrust_command"].FixValue(context, np.full(4, 0.2))
    ports["robot_state"].FixValue(context, [1.0, 0.0, 0.0, 0.1, 0.0, 0.0])
    system.GetInputPort("data_age").FixValue(context, [0.03, 0.05])
    system.GetInputPort("phase").FixValue(context, [float(Phase.DOCK)])
    system.GetInputPort("abort_reason").FixValue(context, [float(AbortReason.NONE)])
    return system, context, Simulator(system, context)


def test_the_command_passes_through_until_a_stale_odometry_abort():
    system, context, simulator = _brake_simulator()
    simulator.AdvanceTo(0.5)
    out = system.GetOutputPort("thrust_command").Eval(context)
    np.testing.assert_allclose(out, 0.2)
    # Any other abort: still the controller's command (zero in ABORT), no brake.
    system.GetInputPort("thrust_command").FixValue(context, np.zeros(4))
    system.GetInputPort("phase").FixValue(context, [float(Phase.ABORT)])
    system.GetInputPort("abort_reason").FixValue(context, [float(AbortReason.THRUSTER_FAILURE)])
    simulator.AdvanceTo(1.0)
    np.testing.assert_allclose(system.GetOutputPort("thrust_command").Eval(context), 0.0)


def test_after_the_stale_abort_it_brakes_against_the_last_motion_then_stops():
    system, context, simulator = _brake_simulator(max_s=2.0)
    simulator.AdvanceTo(0.5)  # fresh samples: moving at 10 cm/s along +x, coasting
    system.GetInputPort("thrust_command").FixValue(context, np.zeros(4))
    system.GetInputPort("data_age").FixValue(context, [0.6, 0.05])
    system.GetInputPort("phase").FixValue(context, [float(Phase.ABORT)])
    system.GetInputPort("abort_reason").FixValue(context, [float(AbortReason.STALE_DATA)])
    times = np.arange(0.52, 3.5, 0.02)
    forces, active = [], []
    for t in times:
        simulator.AdvanceTo(t)
        u = system.GetOutputPort("thrust_command").Eval(context)
        active.append(system.GetOutputPort("blind_brake").Eval(context)[0])
        forces.append(PARAMS.max_thrust_n * (u[0] + u[1]))  # body x = world x at yaw 0
    forces, active = np.array(forces), np.array(active)
    on = active > 0.5
    assert 0.3 <= on.sum() * 0.02 <= 2.0 + 1e-9
    assert np.all(forces[on] < 0.0)  # against the motion
    np.testing.assert_allclose(forces[~on & (times > 1.0)], 0.0)
    # The impulse cancels the momentum the dead reckoning knew of: the last fresh sample's
    # 10 cm/s (the 0.6 N of the commands in effect after it add ~2 %).
    assert -np.sum(forces[on]) * 0.02 == pytest.approx(PARAMS.mass_kg * 0.1, rel=0.05)


def test_off_means_zero_thrust_at_the_abort():
    system, context, simulator = _brake_simulator(max_s=0.0)
    system.GetInputPort("thrust_command").FixValue(context, np.zeros(4))
    system.GetInputPort("data_age").FixValue(context, [0.6, 0.05])
    system.GetInputPort("phase").FixValue(context, [float(Phase.ABORT)])
    system.GetInputPort("abort_reason").FixValue(context, [float(AbortReason.STALE_DATA)])
    simulator.AdvanceTo(1.0)
    np.testing.assert_allclose(system.GetOutputPort("thrust_command").Eval(context), 0.0)


def _stale_log(thrust_until_s: float):
    t = np.arange(0.0, 4.0, 0.05)
    n = len(t)
    age = np.full((n, 2), 0.05)
    age[:, 0] = np.maximum(t - 0.5, 0.02)  # odometry lost at 0.5 s: 0.5 s old at 1.0 s
    phase = np.where(t >= 1.0, int(Phase.ABORT), int(Phase.DOCK))
    reason = np.where(t >= 1.0, int(AbortReason.STALE_DATA), 0)
    thrust = np.zeros((n, 4))
    thrust[(t >= 1.0) & (t < thrust_until_s)] = -0.5
    return EpisodeLog(
        times=t,
        robot_state=np.zeros((n, 6)),
        phase=phase,
        features_px=np.zeros((n, 8)),
        features_valid=np.ones((n, 4)),
        pose_estimate=np.zeros((n, 4)),
        weights=np.zeros((n, 2)),
        lyapunov=np.zeros((n, 4)),
        thrust=thrust,
        abort_reason=reason.astype(float),
        data_age=age,
    )


def test_the_judge_allows_the_bounded_brake_and_nothing_after_it():
    assert command_violations(_stale_log(2.5), 0.5, blind_brake_s=2.0) == []
    assert command_violations(_stale_log(3.5), 0.5, blind_brake_s=2.0) == [
        "thrust on stale odometry at 3.05 s"
    ]
    # Without a brake configured any thrust on stale odometry is unsafe.
    assert command_violations(_stale_log(2.5), 0.5) == ["thrust on stale odometry at 1.30 s"]
