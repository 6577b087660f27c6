"""Lyapunov candidates (5.12)-(5.14), weights (5.15)/(5.16), discrete switching (2.1.3.1)."""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_dock.config.control import WeightingConfig
from drake_dock.control.feature_dynamics import (
    desired_features_px,
    fiducials_W,
    project_points_px,
)
from drake_dock.control.lyapunov_weights import (
    DiscreteSwitch,
    LyapunovValues,
    WeightScheduler,
    lyapunov_candidates,
    ratio_weights,
    softmax_weights,
)

K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])


def test_softmax_hand_values():
    # dV_p = -1, dV_s = -2, k = 1, eps = 0: e^1 / (e^1 + e^2) = 1 / (1 + e).
    w_p, w_s = softmax_weights(-1.0, -2.0, 1.0, 0.0)
    assert w_p == pytest.approx(1.0 / (1.0 + math.e))
    assert w_s == pytest.approx(1.0 - w_p)
    # Equal rates -> 1/2; with eps the denominator grows: 1 / (2 + eps).
    assert softmax_weights(-0.3, -0.3, 5.0, 0.0)[0] == pytest.approx(0.5)
    assert softmax_weights(0.0, 0.0, 5.0, 0.1)[0] == pytest.approx(1.0 / 2.1)
    # dV_p > 0 (PBVS energy grows) -> w_p = 0 whatever dV_s is.
    assert softmax_weights(1e-9, -5.0, 1.0, 1e-6) == (0.0, 1.0)
    assert softmax_weights(0.2, 3.0, 1.0, 1e-6) == (0.0, 1.0)
    # dV_s > 0 and dV_p < 0 -> PBVS dominates: k = 2: 1 / (1 + e^{-2 (1 - (-1))}).
    assert softmax_weights(-1.0, 1.0, 2.0, 0.0)[0] == pytest.approx(1.0 / (1.0 + math.exp(-4)))
    # Huge temperatures: no overflow, no NaN, limits 0 and 1.
    assert softmax_weights(-1.0, -2.0, 1e6, 1e-6)[0] == pytest.approx(0.0, abs=1e-12)
    assert softmax_weights(-2.0, -1.0, 1e6, 1e-6)[0] == pytest.approx(1.0, abs=1e-6)


def test_softmax_equals_the_printed_formula_where_it_is_finite():
    rng = np.random.default_rng(0)
    for _ in range(50):
        dvp, dvs = -abs(rng.normal()), rng.normal()
        k, eps = rng.uniform(0.1, 5.0), 10 ** rng.uniform(-6, -1)
        printed = math.exp(-k * dvp) / (math.exp(-k * dvp) + math.exp(-k * dvs) + eps)
        assert softmax_weights(dvp, dvs, k, eps)[0] == pytest.approx(printed, rel=1e-12)


def test_ratio_hand_values_and_epsilon_edges():
    # dV_p = -1, dV_s = -3: 1 / 4.
    assert ratio_weights(-1.0, -3.0, 0.0)[0] == pytest.approx(0.25)
    # dV_s > 0 is clipped by min(0, .): w_p = 1 / (1 + eps).
    assert ratio_weights(-1.0, 2.0, 1e-3)[0] == pytest.approx(1.0 / 1.001)
    # dV_p > 0 -> 0.
    assert ratio_weights(0.5, -1.0, 1e-6) == (0.0, 1.0)
    # At rest (both zero) epsilon prevents 0/0: w_p = 0.
    assert ratio_weights(0.0, 0.0, 1e-6) == (0.0, 1.0)
    # |dV_p + dV_s| == eps (where the printed denominator would vanish) stays finite, in [0, 1].
    w_p, _ = ratio_weights(-0.5e-6, -0.5e-6, 1e-6)
    assert 0.0 <= w_p <= 1.0 and w_p == pytest.approx(0.25)
    for dvp, dvs in [(-1.0, -1.0), (-1e-3, -10.0), (-10.0, 0.0)]:
        w_p, w_s = ratio_weights(dvp, dvs, 1e-6)
        assert 0.0 <= w_p <= 1.0 and w_p + w_s == pytest.approx(1.0)


def test_discrete_switching_thresholds_with_hysteresis():
    cfg = WeightingConfig(mode="discrete", gamma_image=1.0, gamma_pose=0.5)
    switch = DiscreteSwitch(cfg)
    assert switch.update(V_p=10.0, V_s=0.5) == (1.0, 0.0)  # PBVS while V_s <= gamma_I
    assert switch.update(V_p=10.0, V_s=1.5) == (0.0, 1.0)  # V_s > gamma_I -> IBVS
    assert switch.update(V_p=0.4, V_s=0.1) == (0.0, 1.0)  # stays IBVS (V_p <= gamma_P)
    assert switch.update(V_p=0.6, V_s=0.1) == (1.0, 0.0)  # V_p > gamma_P -> PBVS
    assert switch.update(V_p=0.6, V_s=0.9) == (1.0, 0.0)
    switch.reset()
    assert not switch.ibvs


def test_lyapunov_candidates_hand_values_and_rate_matches_finite_differences():
    cfg = WeightingConfig(
        position_scale_per_m2=2.0, yaw_scale_per_rad2=0.5, feature_scale_per_px2=1e-4
    )
    x6 = np.array([1.0, 0.2, 0.1, -0.05, 0.02, 0.01])
    ref = np.array([0.5, 0.0, 0.0, 0, 0, 0])
    station = np.zeros(3)
    s, Z = project_points_px(fiducials_W(station), x6, K)
    s_star = desired_features_px(K)
    # feature rates by finite differences of the projection along the motion (independent of L_s)
    h = 1e-6
    moved = x6.copy()
    moved[:3] += h * x6[3:6]
    s_dot = (project_points_px(fiducials_W(station), moved, K)[0] - s).reshape(-1) / h
    lyap = lyapunov_candidates(x6, ref, s.reshape(-1), s_star, s_dot, cfg)
    e_p = np.array([0.5, 0.2, 0.1])
    assert lyap.V_p == pytest.approx(0.5 * (2 * 0.25 + 2 * 0.04 + 0.5 * 0.01))
    assert lyap.dV_p == pytest.approx(e_p @ (np.array([2, 2, 0.5]) * x6[3:6]))
    e_s = s.reshape(-1) - s_star
    assert lyap.V_s == pytest.approx(0.5e-4 * e_s @ e_s)
    # dV_s equals the time derivative of V_s along the motion.
    V_s_moved = 0.5e-4 * np.sum(
        (project_points_px(fiducials_W(station), moved, K)[0].reshape(-1) - s_star) ** 2
    )
    assert lyap.dV_s == pytest.approx((V_s_moved - lyap.V_s) / h, rel=1e-4)


def test_weight_scheduler_modes_and_nan_guard():
    lyap = LyapunovValues(V_p=1.0, V_s=1.0, dV_p=-0.1, dV_s=-0.3)
    cfg = WeightingConfig(mode="softmax", softmax_temperature=10.0, epsilon=1e-6)
    w = WeightScheduler(cfg).weights(lyap)
    assert w[0] == pytest.approx(1 / (1 + math.exp(-10 * (-0.3 + 0.1)) + 1e-6 * math.exp(-1.0)))
    w = WeightScheduler(dataclasses.replace(cfg, mode="ratio")).weights(lyap)
    assert w[0] == pytest.approx(0.1 / (0.4 + 1e-6))
    nan = LyapunovValues(V_p=np.nan, V_s=1.0, dV_p=-0.1, dV_s=-0.3)
    assert WeightScheduler(cfg).weights(nan) == (1.0, 0.0)
    with pytest.raises(ValueError):
        WeightScheduler(dataclasses.replace(cfg, mode="fuzzy"))


@pytest.mark.parametrize("mode", ["softmax", "ratio", "discrete"])
def test_hybrid_weight_scheduler_system_ports(mode):
    from drake_dock.control.supervisor_logic import Phase
    from drake_dock.systems.hybrid_weight_scheduler import HybridWeightScheduler

    system = HybridWeightScheduler(WeightingConfig(mode=mode), K)
    context = system.CreateDefaultContext()
    x6 = np.array([1.0, 0.05, 0.02, -0.05, 0.0, 0.0])
    s, Z = project_points_px(fiducials_W(np.zeros(3)), x6, K)
    values = {
        "robot_state": x6,
        "reference": [0.458, 0, 0, 0, 0, 0],
        "features_px": s.reshape(-1),
        "depths": Z,
        "features_valid": np.ones(4),
        "predicted_twist": [-0.05, 0.0, 0.0],
        "phase": [float(Phase.ALIGN)],
    }
    for name, value in values.items():
        system.GetInputPort(name).FixValue(context, value)
    Simulator(system, context).AdvanceTo(0.1)
    np.testing.assert_array_equal(system.GetOutputPort("weights").Eval(context), [1.0, 0.0])
    lyap = system.GetOutputPort("lyapunov").Eval(context)
    assert lyap[0] > 0 and lyap[1] > 0 and lyap[2] < 0  # moving towards the reference
    system.GetInputPort("phase").FixValue(context, [float(Phase.DOCK)])
    Simulator(system, context).AdvanceTo(0.2)
    w = system.GetOutputPort("weights").Eval(context)
    assert w.sum() == pytest.approx(1.0) and np.all((w >= 0) & (w <= 1))
    expected = WeightScheduler(WeightingConfig(mode=mode)).weights(
        LyapunovValues(*system.GetOutputPort("lyapunov").Eval(context))
    )
    np.testing.assert_allclose(w, expected, atol=1e-12)
