"""Acceptance of a GO-ICP registration by its fit (pose_verification.check_fit): the measures
against brute force, the retry after a rejected fit, the config checks, and GoIcpInitializer
through its ports on clouds that are not the station (a wall patch, a sliver of the station at
the image border) and on a proper view of it."""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from drake_dock.config.perception import (
    GoIcpConfig,
    PerceptionConfig,
    VerificationConfig,
    perception_config_problems,
)
from drake_dock.perception import goicp
from drake_dock.perception import synthetic_views as sv
from drake_dock.perception.gicp import station_registration_cloud
from drake_dock.perception.pose_verification import (
    check_fit,
    estimate_initial_pose,
    stand_on_floor,
)
from drake_dock.perception.preprocess import StationCloud
from drake_dock.station.model_cloud import station_model_cloud
from drake_dock.systems.goicp_initializer import GoIcpInitializer, initial_pose_of_cloud
from drake_dock.systems.point_cloud_preprocessor import X_WO_from_robot_state


def _pose(yaw_deg, t):
    X = np.eye(4)
    X[:3, :3] = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix()
    X[:3, 3] = t
    return X


def _apply(X, p):
    return p @ X[:3, :3].T + X[:3, 3]


def test_fit_measures_match_brute_force_nearest_neighbours():
    model = np.array(station_model_cloud(0.02), dtype=float)
    rng = np.random.default_rng(3)
    front = model[model[:, 0] > 0.0]
    # The front, lower two thirds of the station, noisy, plus points far from it.
    data_S = front[front[:, 2] < 0.45] + rng.normal(0.0, 0.004, (np.sum(front[:, 2] < 0.45), 3))
    data_S = np.vstack([data_S, rng.uniform([0.2, -0.3, 0.0], [0.5, 0.3, 0.6], (40, 3))])
    X_WS = _pose(35.0, [1.0, -0.5, 0.0])
    data_W = _apply(X_WS, data_S)
    camera_W = _apply(X_WS, np.array([[2.0, 0.3, 0.5]]))[0]
    config = VerificationConfig(inlier_distance_m=0.015)

    fit = check_fit(data_W, X_WS, camera_W, cKDTree(model), config)

    dist = np.sqrt(((data_S[:, None, :] - model[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
    inliers = dist <= 0.015
    assert fit.fitness == pytest.approx(inliers.mean(), abs=1e-12)
    assert fit.inlier_rmse_m == pytest.approx(np.sqrt(np.mean(dist[inliers] ** 2)), rel=1e-9)
    # Extent: across the line of sight and in height, inliers over the whole model.
    sight = data_W.mean(axis=0) - camera_W
    across = np.array([-sight[1], sight[0], 0.0]) / np.linalg.norm(sight[:2])
    model_W = _apply(X_WS, model)
    spans = [
        np.ptp(data_W[inliers] @ across) / np.ptp(model_W @ across),
        np.ptp(data_W[inliers, 2]) / np.ptp(model_W[:, 2]),
    ]
    assert fit.extent_fraction == pytest.approx(min(spans), rel=1e-9)
    assert 0.5 < fit.extent_fraction < 0.8  # the height: two thirds of it

    # Thresholds: each failing one is named with its values.
    strict = dataclasses.replace(config, min_fitness=0.99, max_inlier_rmse_m=0.001)
    strict = dataclasses.replace(strict, min_extent_fraction=0.9)
    rejected = check_fit(data_W, X_WS, camera_W, cKDTree(model), strict)
    assert not rejected.valid
    for name in ("min_fitness 0.99", "max_inlier_rmse_m 1.0 mm", "min_extent_fraction 0.90"):
        assert name in rejected.reason
    lenient = dataclasses.replace(config, min_fitness=0.5, min_extent_fraction=0.5)
    assert check_fit(data_W, X_WS, camera_W, cKDTree(model), lenient).valid


def test_initialisation_retries_after_a_rejected_fit(monkeypatch):
    """A verified first answer 8 cm off does not fit: rejected, counted, and the retry fits."""
    model = np.array(station_model_cloud(0.025), dtype=float)
    rng = np.random.default_rng(4)
    data = model[model[:, 0] > -0.02]
    data = data[rng.choice(len(data), 150, replace=False)] + rng.normal(0.0, 0.001, (150, 3))
    X_WO = X_WO_from_robot_state(np.array([2.0, 0.0, 0.0]))  # looking at the station's face
    real_register = goicp.register
    calls = []

    def off_first(data_, model_, params, **kwargs):
        result = real_register(data_, model_, params, **kwargs)
        calls.append(kwargs.get("rotation_domain"))
        if len(calls) == 1:
            transform = result.transform.copy()
            transform[:3, 3] += [0.0, 0.08, 0.0]
            result = dataclasses.replace(result, transform=transform)
        return result

    monkeypatch.setattr(goicp, "register", off_first)
    out = estimate_initial_pose(data, X_WO, model, GoIcpConfig(planar_prior=True))
    assert out.rejected_fits == 1 and out.rejected_flips == 0 and out.attempts == 2
    assert calls == [None, None]  # a bad fit is not a flip: the same domain again
    assert out.X_WS is not None and out.fit.valid and out.fit.fitness > 0.95
    assert np.linalg.norm(out.X_WS[:3, 3]) < 0.01


def test_an_unconverged_search_is_not_retried_on_the_same_cloud(monkeypatch):
    """A search that ran into its node budget ends the registration of that cloud (the next
    cloud is the next try), after one budget, not max_attempts of them."""
    model = np.array(station_model_cloud(0.025), dtype=float)
    rng = np.random.default_rng(4)
    data = model[model[:, 0] > -0.02]
    data = data[rng.choice(len(data), 150, replace=False)] + rng.normal(0.0, 0.001, (150, 3))
    X_WO = X_WO_from_robot_state(np.array([2.0, 0.0, 0.0]))
    real_register = goicp.register
    calls = []

    def unconverged(data_, model_, params, **kwargs):
        calls.append(1)
        result = real_register(data_, model_, params, **kwargs)
        return dataclasses.replace(result, converged=False, stop_reason="rotation_budget")

    monkeypatch.setattr(goicp, "register", unconverged)
    out = estimate_initial_pose(data, X_WO, model, GoIcpConfig(planar_prior=True))
    assert out.X_WS is None and out.attempts == 1 and len(calls) == 1
    assert "did not converge (rotation_budget)" in out.note


def test_fit_thresholds_are_checked():
    config = PerceptionConfig()
    config.verification = dataclasses.replace(
        config.verification, min_fitness=1.5, max_inlier_rmse_m=0.0, min_extent_fraction=-0.1
    )
    problems = " ".join(perception_config_problems(config))
    for key in ("min_fitness", "max_inlier_rmse_m", "min_extent_fraction"):
        assert f"verification.{key}" in problems


# --- GoIcpInitializer through its ports ----------------------------------------------------


@pytest.fixture(scope="module")
def initializer():
    model = station_registration_cloud(PerceptionConfig().goicp_model_spacing_m)[0]
    return GoIcpInitializer(model, PerceptionConfig())


def _initial_pose(initializer, view: sv.View):
    simulator = Simulator(initializer)
    context = simulator.get_mutable_context()
    cloud = StationCloud(
        points_W=view.points_W,
        valid=True,
        camera_position_W=view.X_WO[:3, 3],
        tracking_points_W=view.points_W,
        X_WO=view.X_WO,
    )
    initializer.GetInputPort("station_cloud").FixValue(context, AbstractValue.Make(cloud))
    simulator.AdvanceTo(0.1)  # one update (no compute delay configured)
    return initializer.GetOutputPort("initial_pose").Eval(context)


def _station_view():
    return sv.make_view(sv.station_shapes()["station"], 0)


NOT_THE_STATION = {
    # A flat patch, 0.35 x 0.51 m: GO-ICP lays it onto the panel and posts.
    "wall patch": lambda: sv.non_station_view("wall", 0),
    # The outer 15 % of a station view across the line of sight: one post and the panel's edge,
    # registered 96 deg off.
    "sliver": lambda: sv.sliver(_station_view(), 0.15, 1),
}


@pytest.mark.parametrize("name", NOT_THE_STATION)
def test_a_cloud_that_is_not_the_station_gives_no_initial_pose(initializer, name):
    estimate = _initial_pose(initializer, NOT_THE_STATION[name]())
    assert not estimate.valid and estimate.initialization_id == 0
    assert estimate.rejected_fits >= 1
    assert "does not fit" in estimate.note and "min_extent_fraction" in estimate.note


def test_a_station_view_gives_a_valid_initial_pose(initializer):
    view = _station_view()
    estimate = _initial_pose(initializer, view)
    assert estimate.valid and estimate.source == "goicp" and estimate.initialization_id == 1
    assert estimate.rejected_fits == 0 and estimate.note == ""
    assert estimate.fitness > 0.95 and estimate.inlier_rmse_m < 0.008
    X_WS = estimate.X_WS.GetAsMatrix4()
    assert np.linalg.norm(X_WS[:3, 3] - view.X_WS[:3, 3]) < 0.02
    angle = Rotation.from_matrix(view.X_WS[:3, :3].T @ X_WS[:3, :3]).magnitude()
    assert math.degrees(angle) < 3.0


def test_the_worker_path_applies_the_fit_check():
    """initial_pose_of_cloud (what the realtime worker process runs) rejects the wall patch."""
    config = PerceptionConfig()
    model = station_registration_cloud(config.goicp_model_spacing_m)[0]
    view = NOT_THE_STATION["wall patch"]()
    result = initial_pose_of_cloud(
        model, config.goicp, config.verification, view.points_W, view.X_WO
    )
    assert result.X_WS is None and result.rejected_fits >= 1
    assert "min_extent_fraction" in result.note


def test_a_noisy_cloud_is_judged_with_an_inlier_distance_grown_to_its_noise():
    """Stereo-like 3 cm scatter: within the fixed 2 cm too few points are inliers and the
    registration is refused; with the predicted noise (3 cm RMS) the inlier distance is 3 cm,
    fitness counts the points within 3 cm (brute force) and the RMSE bound grows by 3/2."""
    model = np.array(station_model_cloud(0.02), dtype=float)
    rng = np.random.default_rng(5)
    front = model[model[:, 0] > 0.0]
    data_S = front + rng.normal(0.0, 0.03 / np.sqrt(3.0), front.shape)  # 3 cm RMS in 3-D
    X_WS = _pose(10.0, [0.5, 0.2, 0.0])
    data_W = _apply(X_WS, data_S)
    camera_W = _apply(X_WS, np.array([[2.8, 0.0, 0.5]]))[0]
    config = VerificationConfig()
    tree = cKDTree(model)

    fixed = check_fit(data_W, X_WS, camera_W, tree, config)
    noisy = check_fit(data_W, X_WS, camera_W, tree, config, noise_sigma_m=0.03)

    assert fixed.inlier_distance_m == config.inlier_distance_m and not fixed.valid
    assert noisy.inlier_distance_m == pytest.approx(0.03)
    dist = np.sqrt(((data_S[:, None, :] - model[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
    assert noisy.fitness == pytest.approx(np.mean(dist <= 0.03), abs=1e-12)
    assert noisy.fitness > fixed.fitness and noisy.valid, noisy.reason
    # The RMSE bound the reason names is scaled with the inlier distance.
    strict = dataclasses.replace(config, max_inlier_rmse_m=0.001)
    rejected = check_fit(data_W, X_WS, camera_W, tree, strict, noise_sigma_m=0.03)
    assert "max_inlier_rmse_m 1.5 mm" in rejected.reason


def test_a_tilted_registration_is_stood_on_the_floor():
    """The polish's tilt is undone about the cloud's centroid: the station 10 deg off upright,
    pivoted about the middle of its face, comes back to the true upright pose on the floor. 13 cm
    up (envelope episode 6's polished wall strip) it is rejected, and so is a 25 deg tilt."""
    from scipy.spatial.transform import Rotation

    X_true = np.eye(4)
    X_true[:3, :3] = Rotation.from_euler("z", 40.0, degrees=True).as_matrix()
    X_true[:3, 3] = [3.2, 2.5, 0.0]
    centre = X_true[:3, :3] @ [0.07, 0.05, 0.4] + X_true[:3, 3]

    def tilted(X, angle_deg, axis, about=centre):
        pivot = np.eye(4)
        pivot[:3, :3] = Rotation.from_rotvec(np.radians(angle_deg) * np.asarray(axis)).as_matrix()
        pivot[:3, 3] = about - pivot[:3, :3] @ about
        return pivot @ X

    X = tilted(X_true, 10.0, [0.6, 0.8, 0.0])
    assert np.linalg.norm(X[:2, 3] - X_true[:2, 3]) > 0.05  # the tilt moved the origin 7 cm
    stood, why = stand_on_floor(X, centre)
    assert why == ""
    np.testing.assert_allclose(stood, X_true, atol=1e-9)
    high = X_true.copy()
    high[2, 3] = 0.133
    up = centre + [0.0, 0.0, 0.133]
    _, why = stand_on_floor(tilted(high, 6.6, [1.0, 0.0, 0.0], up), up)
    assert "13.3 cm off the floor" in why
    _, why = stand_on_floor(tilted(X_true, 25.0, [0.0, 1.0, 0.0]), centre)
    assert "tilted 25.0 deg" in why
