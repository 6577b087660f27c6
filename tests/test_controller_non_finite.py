"""No NaN or infinity reaches the MPVS solver: each kind of non-finite input, fed through the
MpvsController's ports, is a failed tick (bounded command, a counted failure, a log line naming
the input), never a C++ assertion that kills the process (Drake's UpdateCoefficients aborts on a
non-finite matrix). The compiled prediction model stays finite along any bounded plan."""

import dataclasses
import logging

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from drake_dock.config.control import ControlConfig
from drake_dock.control import mpvs_rti
from drake_dock.control.feature_dynamics import (
    MAX_NORMALIZED_COORD,
    augmented_state,
    fiducials_W,
    project_points_px,
    rk4_rollout,
    rk4_rollout_fast,
)
from drake_dock.control.mpvs_policy import STATUS_BAD_INPUT, STATUS_OK
from drake_dock.control.supervisor_logic import Phase
from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.systems.mpvs_controller import MpvsController
from drake_dock.vehicle.dynamics import VehicleParams

K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
PARAMS = VehicleParams()
STATION = np.zeros(3)
X6 = np.array([1.2, 0.05, 0.03, -0.02, 0.0, 0.01])


def _good_inputs() -> dict:
    s, Z = project_points_px(fiducials_W(STATION), X6, K)
    return {
        "robot_state": X6.copy(),
        "station_pose_estimate": StationPoseEstimate(X_WS=RigidTransform(), valid=True),
        "features_px": s.reshape(-1).copy(),
        "depths": Z.copy(),
        "features_valid": np.ones(4),
        "weights": np.array([0.5, 0.5]),
        "reference": np.array([0.458, 0.0, 0.0, 0.0, 0.0, 0.0]),
        "phase": np.array([float(Phase.DOCK)]),
    }


def _nan_pose() -> StationPoseEstimate:
    X = RigidTransform()
    X.set_translation([np.nan, 0.0, 0.0])
    return StationPoseEstimate(X_WS=X, valid=True)


def _with(name: str, index: int, value: float) -> tuple[str, object]:
    inputs = _good_inputs()
    array = inputs[name].copy()
    array[index] = value
    return name, array


CASES = {
    "state_nan_position": (_with("robot_state", 0, np.nan), "robot_state"),
    "state_inf_velocity": (_with("robot_state", 3, np.inf), "robot_state"),
    "feature_nan": (_with("features_px", 5, np.nan), "features_px"),
    "feature_inf": (_with("features_px", 0, -np.inf), "features_px"),
    "depth_nan": (_with("depths", 2, np.nan), "depths"),
    "depth_inf": (_with("depths", 1, np.inf), "depths"),
    "weight_nan": (_with("weights", 1, np.nan), "weights"),
    "reference_inf": (_with("reference", 2, np.inf), "reference"),
    "station_pose_nan": (("station_pose_estimate", _nan_pose()), "station_pose"),
}


def _controller_with(inputs: dict):
    cfg = dataclasses.replace(ControlConfig(), horizon_steps=10)
    system = MpvsController(cfg, PARAMS, K)
    context = system.CreateDefaultContext()
    for name, value in inputs.items():
        system.GetInputPort(name).FixValue(context, value)
    return system, context


def _outputs(system, context) -> dict:
    return {
        name: system.GetOutputPort(name).Eval(context).copy()
        for name in ("thrust_command", "solver_status", "solver_failures", "predicted_trajectory")
    }


def test_the_good_inputs_solve():
    system, context = _controller_with(_good_inputs())
    Simulator(system, context).AdvanceTo(0.01)
    out = _outputs(system, context)
    assert out["solver_status"][0] == STATUS_OK
    assert np.linalg.norm(out["thrust_command"]) > 0.01


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_non_finite_input_is_a_failed_tick_that_names_it(case, caplog):
    (name, value), expected_name = CASES[case]
    inputs = _good_inputs()
    inputs[name] = value
    system, context = _controller_with(inputs)
    simulator = Simulator(system, context)
    with caplog.at_level(logging.WARNING, logger="drake_dock.control.mpvs_policy"):
        simulator.AdvanceTo(0.01)  # the first periodic update (t = 0)
        first = _outputs(system, context)
        simulator.AdvanceTo(0.08)  # and the next one (15 Hz)
    second = _outputs(system, context)
    for out in (first, second):
        assert out["solver_status"][0] == STATUS_BAD_INPUT
        assert np.all(np.isfinite(out["thrust_command"]))
        assert np.all(np.abs(out["thrust_command"]) <= 1.0)
        assert np.all(np.isfinite(out["predicted_trajectory"]))
    assert first["solver_failures"][0] == 1 and second["solver_failures"][0] == 2
    messages = [r.getMessage() for r in caplog.records]
    assert any(expected_name in m and "not finite" in m for m in messages), messages


def test_an_invalid_feature_may_be_nan_it_is_replaced_by_the_prediction():
    inputs = _good_inputs()
    inputs["features_px"][2:4] = np.nan
    inputs["depths"][1] = np.nan
    inputs["features_valid"][1] = 0.0
    system, context = _controller_with(inputs)
    Simulator(system, context).AdvanceTo(0.01)
    assert _outputs(system, context)["solver_status"][0] == STATUS_OK


def test_a_non_finite_linearisation_never_reaches_the_solver(monkeypatch, caplog):
    """Whatever makes the rollout non-finite, the QP's UpdateCoefficients never sees it."""
    system, context = _controller_with(_good_inputs())

    def diverging_rollout(z0, U, *args, **kwargs):
        Z, A, B = rk4_rollout_fast(z0, U, *args, **kwargs)
        A[-1, 6, 6] = np.nan
        return Z, A, B

    monkeypatch.setattr(mpvs_rti, "rk4_rollout_fast", diverging_rollout)
    with caplog.at_level(logging.WARNING, logger="drake_dock.control.mpvs_policy"):
        Simulator(system, context).AdvanceTo(0.01)
    out = _outputs(system, context)
    assert out["solver_status"][0] == STATUS_BAD_INPUT
    assert np.all(np.isfinite(out["thrust_command"]))
    assert any("linearisation" in r.getMessage() for r in caplog.records)


def test_compiled_prediction_stays_finite_along_any_bounded_plan():
    """Saturated random plans from random states: the perspective model alone diverges (points
    leave the half-space in front of the camera); the compiled model saturates far outside the
    image and stays finite, with finite discrete Jacobians."""
    rng = np.random.default_rng(0)
    diverged_reference = 0
    for _ in range(300):
        x6 = np.concatenate(
            [
                [rng.uniform(0.3, 3.0), rng.uniform(-1.0, 1.0), rng.uniform(-np.pi, np.pi)],
                rng.uniform(-0.5, 0.5, 2),
                [rng.uniform(-1.0, 1.0)],
            ]
        )
        s, Z = project_points_px(fiducials_W(STATION), x6, K)
        s = np.where(np.isfinite(s), s, 320.0)
        Z = np.where(np.isfinite(Z) & (Z > 0.05), Z, rng.uniform(0.01, 5.0, 4))
        z0 = augmented_state(x6, s, Z)
        U = np.clip(rng.normal(0.0, 1.0, (25, 4)), -1.0, 1.0)
        Zs, A, B = rk4_rollout_fast(z0, U, 0.2, PARAMS, K, True, jacobians=True)
        assert np.all(np.isfinite(Zs)) and np.all(np.isfinite(A)) and np.all(np.isfinite(B))
        with np.errstate(all="ignore"):
            diverged_reference += not np.all(np.isfinite(rk4_rollout(z0, U, 0.2, PARAMS, K)))
    # The unsaturated reference model does blow up on such plans: the saturation is what helps.
    assert diverged_reference > 30


def test_compiled_model_equals_the_reference_inside_its_domain():
    x6 = np.array([1.4, 0.1, 0.05, -0.05, 0.02, 0.03])
    s, Z = project_points_px(fiducials_W(STATION), x6, K)
    z0 = augmented_state(x6, s, Z)
    U = np.full((25, 4), 0.05)
    Zr = rk4_rollout(z0, U, 0.2, PARAMS, K)
    normalized = (Zr[:, 6:14].reshape(-1, 4, 2) - K[:2, 2]) / np.diag(K)[:2]
    assert np.abs(normalized).max() < MAX_NORMALIZED_COORD  # the case stays inside the domain
    np.testing.assert_allclose(rk4_rollout_fast(z0, U, 0.2, PARAMS, K, jacobians=False), Zr)


def test_a_lost_estimate_is_flown_on_the_last_valid_one_not_a_failure():
    system, context = _controller_with(_good_inputs())
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.01)
    with_estimate = _outputs(system, context)
    system.GetInputPort("station_pose_estimate").FixValue(context, StationPoseEstimate())
    simulator.AdvanceTo(0.08)
    without = _outputs(system, context)
    assert without["solver_status"][0] == STATUS_OK and without["solver_failures"][0] == 0
    # The same station, the same plan shape: the command barely changes in one tick.
    assert np.linalg.norm(without["thrust_command"] - with_estimate["thrust_command"]) < 0.3
    # Never an estimate at all: no station to fly on (a failed tick).
    inputs = _good_inputs()
    inputs["station_pose_estimate"] = StationPoseEstimate()
    system, context = _controller_with(inputs)
    Simulator(system, context).AdvanceTo(0.01)
    assert _outputs(system, context)["solver_status"][0] == STATUS_BAD_INPUT
