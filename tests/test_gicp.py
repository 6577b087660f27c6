"""GICP refinement (2.29)-(2.32), 5.2.2: from 5 cm / 5 deg off to < 5 mm / 0.35 deg on a noise-free
render; the visible-model culling; fitness; loss detection's motion check."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from drake_dock.config.perception import GicpConfig
from drake_dock.config.scenario import Scenario
from drake_dock.perception.gicp import (
    alignment_quality,
    data_point_limits,
    refine,
    station_gicp_model,
)
from drake_dock.perception.preprocess import preprocess_depth
from drake_dock.systems.gicp_tracker import plausible_motion

# What GICP's data subsample leaves of the attitude on a noise-free render: over eleven orders of
# the same cloud (the subsample is a fixed permutation of the order it comes in), the worst of the
# ten 5 cm / 5 deg starts 0.04-0.30 deg (median 0.10), a tracking update 0.02-0.28 (median 0.06).
MAX_ANGLE_DEG = 0.35


@pytest.fixture(scope="module")
def model():
    return station_gicp_model(0.004)


@pytest.fixture(scope="module")
def view():
    """Noise-free render from the default start; the station sits at the map origin."""
    from drake_dock.sim.rendering import render_frame

    frame = render_frame(Scenario(), (1.9, 0.25, math.radians(5.0)))
    X_WO = frame.X_WO.GetAsMatrix4()
    cloud = preprocess_depth(frame.depth, frame.K, X_WO)
    assert cloud.valid
    return cloud, X_WO, frame.K


def _offsets():
    """5 cm along each axis, and 5 cm + 5 deg in mixed directions (about the station centre)."""
    rng = np.random.default_rng(0)
    out = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            X = np.eye(4)
            X[axis, 3] = 0.05 * sign
            out.append(X)
    for _ in range(4):
        d = rng.normal(size=3)
        a = rng.normal(size=3)
        R = Rotation.from_rotvec(a / np.linalg.norm(a) * math.radians(5.0)).as_matrix()
        centre = np.array([0.0, 0.0, 0.33])
        X = np.eye(4)
        X[:3, :3] = R
        X[:3, 3] = centre - R @ centre + 0.05 * d / np.linalg.norm(d)
        out.append(X)
    return out


def _errors(X_SW):
    """Position [m] and geodesic angle [deg] of the estimated X_WS against the truth (identity)."""
    X_WS = np.linalg.inv(X_SW)
    return (
        float(np.linalg.norm(X_WS[:3, 3])),
        math.degrees(Rotation.from_matrix(X_WS[:3, :3]).magnitude()),
    )


def test_gicp_converges_from_5cm_5deg(model, view):
    cloud, X_WO, K = view
    for X_init in _offsets():
        position, angle = _errors(X_init)
        assert position > 0.04 or angle > 4.9
        result = refine(cloud.tracking_points_W, model, X_init, GicpConfig(), view=(X_WO, K))
        position, angle = _errors(result.X_SW)
        assert position < 0.005 and angle < MAX_ANGLE_DEG, (position, angle)
        assert result.fitness > 0.9 and result.inlier_rmse_m < 0.005


def test_visible_model_culls_back_faces_and_occluded_points(model, view):
    _, X_WO, K = view
    visible = model.visible_from(np.eye(4), X_WO, K)
    points, normals = model.points[visible], model.normals[visible]
    camera = X_WO[:3, 3]
    assert 0.2 * len(model.points) < visible.sum() < 0.8 * len(model.points)
    # Every visible point faces the camera; the panel's rear and the back posts' rear are gone.
    assert np.all(np.einsum("ij,ij->i", normals, camera - points) > 0)
    from drake_dock.station.geometry import PANEL

    rear_x = PANEL.centre[0] - PANEL.size[0] / 2
    inner = np.abs(model.points[:, [1, 2]] - PANEL.centre[1:]) < 0.6 * np.array(PANEL.size[1:]) / 2
    panel_rear = (np.abs(model.points[:, 0] - rear_x) < 1e-3) & inner.all(axis=1)
    assert panel_rear.sum() > 100 and not np.any(visible & panel_rear)


def test_open3d_backend_runs(model, view):
    cloud, X_WO, K = view
    X_init = np.eye(4)
    X_init[1, 3] = 0.01
    # Open3D's GICP diverges (> 100 deg) on the 1000-point coarse subsample of this clean cloud
    # from 1 cm off, where small_gicp lands within 1 cm: give it the full 2000.
    config = GicpConfig(backend="open3d", coarse_data_points=0)
    result = refine(cloud.tracking_points_W, model, X_init, config, view=(X_WO, K))
    position, angle = _errors(result.X_SW)
    assert position < 0.02 and angle < 1.0


def test_fitness_drops_when_misaligned(model, view):
    cloud, _, _ = view
    good, _ = alignment_quality(cloud.tracking_points_W, model, np.eye(4), 0.02)
    X = np.eye(4)
    X[1, 3] = 0.3
    bad, _ = alignment_quality(cloud.tracking_points_W, model, X, 0.02)
    assert good > 0.9 and bad < 0.5


def test_small_clouds_and_unknown_backends():
    model = station_gicp_model(0.02)
    result = refine(np.zeros((3, 3)), model, np.eye(4))
    assert not result.converged and result.fitness == 0.0
    with pytest.raises(ValueError, match="backend"):
        refine(model.points[:200], model, np.eye(4), GicpConfig(backend="nope"))


def test_motion_check_rejects_impossible_jumps():
    X0 = np.eye(4)
    X1 = np.eye(4)
    X1[0, 3] = 0.05
    assert plausible_motion(X0, X1, 0.1, 1.0, 90.0, 0.1)
    X1[0, 3] = 0.5
    assert not plausible_motion(X0, X1, 0.1, 1.0, 90.0, 0.1)
    X2 = np.eye(4)
    X2[:3, :3] = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    assert not plausible_motion(X0, X2, 0.1, 1.0, 90.0, 0.1)
    assert plausible_motion(X0, X2, 1.0, 1.0, 90.0, 0.1)


def _visible_reference(points, normals, X_OS, K, block_px=2, tolerance=0.004):
    """Plain-numpy visibility (front-facing, within the tolerance of its block's nearest)."""
    p = points @ X_OS[:3, :3].T + X_OS[:3, 3]
    n = normals @ X_OS[:3, :3].T
    ok = (p[:, 2] > 0.05) & (np.einsum("ij,ij->i", n, p) < 0.0)
    u = np.floor((K[0, 0] * p[:, 0] / p[:, 2] + K[0, 2]) / block_px).astype(int)
    v = np.floor((K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2]) / block_px).astype(int)
    nearest = {}
    for i in np.flatnonzero(ok):
        key = (u[i], v[i])
        nearest[key] = min(nearest.get(key, np.inf), p[i, 2])
    return np.array([ok[i] and p[i, 2] <= nearest[(u[i], v[i])] + tolerance for i in range(len(p))])


def test_visibility_kernel_matches_a_plain_reference(model, view):
    _, X_WO, K = view
    rng = np.random.default_rng(1)
    subset = rng.choice(len(model.points), 4000, replace=False)
    small = model.subset(subset)
    X_WS = np.eye(4)
    X_WS[:3, :3] = Rotation.from_euler("z", 20, degrees=True).as_matrix()
    expected = _visible_reference(small.points, small.normals, np.linalg.inv(X_WO) @ X_WS, K)
    got = small.visible_from(X_WS, X_WO, K)
    assert 0 < expected.sum() < len(expected)
    assert np.array_equal(got, expected)


def test_visible_model_follows_the_viewpoint_not_the_view_direction(model, view):
    """Yawing the camera in place keeps the visible model; moving it 10 cm rebuilds it."""
    _, X_WO, K = view
    fresh = station_gicp_model(0.004)
    first = fresh.visible_model(np.eye(4), X_WO, K, 0.02)
    yawed = X_WO.copy()
    yawed[:3, :3] = Rotation.from_euler("y", 3, degrees=True).as_matrix() @ X_WO[:3, :3]
    assert fresh.visible_model(np.eye(4), yawed, K, 0.02) is first
    moved = X_WO.copy()
    moved[:3, 3] += np.array([0.0, 0.1, 0.0])
    rebuilt = fresh.visible_model(np.eye(4), moved, K, 0.02)
    assert rebuilt is not first and len(rebuilt.points) > 0.2 * len(fresh.points)
    # Back where the first was built (an estimate jittering between two viewpoints): the first
    # is kept, and the one built nearest the camera is taken.
    assert fresh.visible_model(np.eye(4), X_WO, K, 0.02) is first
    near_moved = X_WO.copy()
    near_moved[:3, 3] += np.array([0.0, 0.08, 0.0])  # 2 cm from `moved`, 8 cm from the first
    assert fresh.visible_model(np.eye(4), near_moved, K, 0.02) is rebuilt
    # At most VISIBLE_CACHE_SIZE are kept: the least recently used go first.
    from drake_dock.perception.gicp import VISIBLE_CACHE_SIZE

    for k in range(VISIBLE_CACHE_SIZE):
        elsewhere = X_WO.copy()
        elsewhere[:3, 3] += np.array([0.0, -0.2 * (k + 1), 0.0])
        fresh.visible_model(np.eye(4), elsewhere, K, 0.02)
    assert fresh.visible_model(np.eye(4), X_WO, K, 0.02) is not first


def test_tracking_update_from_a_good_estimate(model, view):
    """Tracking mode (no coarse round) from 5 mm / 0.3 deg off: back within 5 mm / 0.35 deg."""
    cloud, X_WO, K = view
    X_init = np.eye(4)
    X_init[:3, :3] = Rotation.from_euler("z", 0.3, degrees=True).as_matrix()
    X_init[:3, 3] = [0.003, -0.003, 0.002]
    result = refine(cloud.tracking_points_W, model, X_init, GicpConfig(), (X_WO, K), True)
    position, angle = _errors(result.X_SW)
    assert position < 0.005 and angle < MAX_ANGLE_DEG, (position, angle)


def test_tracking_updates_stop_their_fine_rounds_at_tracking_max_iterations(model, view):
    """With a convergence tighter than any update the fine rounds (two: the trimmed one runs
    again) run to their limit or to small_gicp's own stop: at most 3 each for a tracking update,
    more for the first refinement and for a tracking update allowed 12."""
    cloud, X_WO, K = view
    X_init = np.eye(4)
    X_init[:3, 3] = [0.003, -0.003, 0.002]
    config = GicpConfig(
        max_iterations=12,
        tracking_max_iterations=3,
        fine_rotation_epsilon_deg=1e-12,
        fine_translation_epsilon_m=1e-15,
        coarse_rounds=0,
    )
    tracked = refine(cloud.tracking_points_W, model, X_init, config, (X_WO, K), True)
    first = refine(cloud.tracking_points_W, model, X_init, config, (X_WO, K), False)
    longer = dataclasses.replace(config, tracking_max_iterations=12)
    tracked_longer = refine(cloud.tracking_points_W, model, X_init, longer, (X_WO, K), True)
    assert tracked.iterations <= 2 * 3 < min(first.iterations, tracked_longer.iterations)


def test_nearest_distances_match_scipy(model):
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(2)
    queries = model.points[rng.choice(len(model.points), 300)] + rng.normal(0, 0.01, (300, 3))
    expected, _ = cKDTree(model.points).query(queries)
    np.testing.assert_allclose(model.nearest_distances(queries), expected, atol=1e-9)


def test_the_inlier_distance_grows_with_the_predicted_depth_noise(model, view):
    from drake_dock.perception.gicp import inlier_distance

    cloud, X_WO, K = view
    points = cloud.tracking_points_W
    config = GicpConfig(depth_sigma_at_1m_m=0.0048)  # sim.yaml's stereo sigma_d / (f b)
    # Independent: the depth of each point along the optical axis, sigma = s1 z^2, RMS.
    z = np.array([(p - X_WO[:3, 3]) @ X_WO[:3, 2] for p in points])
    rms = math.sqrt(float(np.mean((0.0048 * z**2) ** 2)))
    assert inlier_distance(points, config, (X_WO, K)) == pytest.approx(max(0.02, rms))
    far = points + 1.3 * (points - X_WO[:3, 3])  # the same cloud pushed out to ~2.3x the range
    assert inlier_distance(far, config, (X_WO, K)) > 0.02
    # Without a camera pose or a noise model: the fixed distance.
    assert inlier_distance(far, config) == 0.02
    assert inlier_distance(far, GicpConfig(), (X_WO, K)) == 0.02


def test_a_right_pose_on_far_stereo_noise_keeps_its_fitness(model, view):
    cloud, X_WO, K = view
    rng = np.random.default_rng(3)
    points = cloud.tracking_points_W
    # Depth noise as at 3.3 m (5 cm along each point's line of sight), on the true pose.
    rays = points - X_WO[:3, 3]
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    noisy = points + rays * rng.normal(0.0, 0.05, size=(len(points), 1))
    fixed = alignment_quality(noisy, model, np.eye(4), 0.02)[0]
    sigma_at_1m = 0.05 / float(np.mean(((points - X_WO[:3, 3]) @ X_WO[:3, 2]) ** 2))
    grown = refine(
        noisy, model, np.eye(4), GicpConfig(depth_sigma_at_1m_m=sigma_at_1m), (X_WO, K), True
    )
    assert fixed < 0.5  # what lost the track at once
    assert grown.fitness > 0.6


def _planar_offset(dx, dy, dyaw_deg):
    """An upright X_SW offset: the station moved by (dx, dy) and turned by dyaw about z."""
    c, s = math.cos(math.radians(dyaw_deg)), math.sin(math.radians(dyaw_deg))
    X_WS = np.eye(4)
    X_WS[:2, :2] = [[c, -s], [s, c]]
    X_WS[:2, 3] = (dx, dy)
    return np.linalg.inv(X_WS)


@pytest.mark.parametrize("offset", [(0.05, 0.0, 0.0), (0.0, -0.05, 0.0), (0.03, 0.03, 5.0)])
def test_planar_backend_converges_to_the_truth_and_stays_upright(model, view, offset):
    cloud, X_WO, K = view
    result = refine(
        cloud.tracking_points_W,
        model,
        _planar_offset(*offset),
        GicpConfig(backend="planar"),
        view=(X_WO, K),
    )
    position, angle = _errors(result.X_SW)
    assert position < 0.005 and angle < 0.2, (position, angle)
    assert result.X_SW[2, 2] == pytest.approx(1.0) and result.X_SW[2, 3] == pytest.approx(0.0)
    assert result.fitness > 0.9


def test_upright_pose_keeps_the_planar_part_of_a_tilted_one():
    from drake_dock.perception.gicp import upright_X_SW

    tilt = Rotation.from_euler("xyz", [8.0, -5.0, 30.0], degrees=True).as_matrix()
    X_WS = np.eye(4)
    X_WS[:3, :3] = tilt
    X_WS[:3, 3] = (0.4, -0.2, 0.07)
    upright = np.linalg.inv(upright_X_SW(np.linalg.inv(X_WS)))
    heading = tilt[:, 0]  # the x axis projected on the floor gives the yaw
    yaw = math.atan2(heading[1], heading[0])
    np.testing.assert_allclose(upright[:3, 3], [0.4, -0.2, 0.0])
    np.testing.assert_allclose(
        upright[:3, :3], Rotation.from_euler("z", yaw).as_matrix(), atol=1e-12
    )


def test_a_warm_up_refinement_leaves_no_visible_model_behind(view):
    """The worker's warm-up builds the model and compiles the kernels, and keeps no view: the
    tracker's first update then builds its own, as the in-process tracker does."""
    from drake_dock.perception.gicp import refine_against_station, station_gicp_model_cached

    cloud, X_WO, K = view
    model = station_gicp_model_cached(0.004, 10)
    model.forget_visible_models()
    args = (0.004, 10, GicpConfig(), K, cloud.tracking_points_W, np.eye(4), X_WO, False)
    refine_against_station(*args)
    assert model._visible_cache  # a refinement keeps the model it saw
    refine_against_station(*args, warm_up=True)
    assert not model._visible_cache


def test_tracking_takes_points_in_proportion_to_the_depth_noise_variance():
    """A tracking update's point count: tracking_min_data_points x (RMS noise / reference)^2
    within [min, max]; the full count for a first refinement or without a camera."""
    config = dataclasses.replace(GicpConfig(), depth_sigma_at_1m_m=0.0048)
    X_WO = np.eye(4)
    X_WO[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # optical z along the map's +x
    view = (X_WO, np.eye(3))

    def at(z):
        return np.column_stack([np.full(50, z), np.linspace(-0.2, 0.2, 50), np.zeros(50)])

    assert data_point_limits(at(1.2), config, view, tracking=True) == (600, 300)
    wanted = math.ceil(600 * (0.0048 * 2.5**2 / 0.021) ** 2)
    assert 600 < wanted < 2000
    assert data_point_limits(at(2.5), config, view, tracking=True) == (
        wanted,
        round(1000 * wanted / 2000),
    )
    assert data_point_limits(at(3.5), config, view, tracking=True) == (2000, 1000)
    assert data_point_limits(at(1.2), config, view, tracking=False) == (2000, 1000)
    assert data_point_limits(at(1.2), config, None, tracking=True) == (2000, 1000)
    off = dataclasses.replace(config, tracking_min_data_points=0)
    assert data_point_limits(at(1.2), off, view, tracking=True) == (2000, 1000)
