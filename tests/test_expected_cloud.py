"""The cloud the station gives the preprocessor at a pose (perception/expected_cloud.py), against
the renderer's own depth frames, and the fit check's point fraction that uses it."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from drake_dock.config.perception import PreprocessConfig, VerificationConfig
from drake_dock.config.scenario import Scenario
from drake_dock.perception import preprocess as pp
from drake_dock.perception.expected_cloud import expected_station_cloud
from drake_dock.perception.gicp import station_registration_cloud
from drake_dock.perception.pose_verification import check_fit


def _station_pixels_cloud(frame, config: PreprocessConfig) -> np.ndarray:
    """Independent count: the rendered depth frame through steps 1-3 of the preprocessor, only
    the returns on the true station (within 1 cm of its surface) kept."""
    X_WO = frame.X_WO.GetAsMatrix4()
    points_O = pp.depth_to_points_O(
        frame.depth, frame.K, config.pixel_stride, config.depth_min_m, config.depth_max_m
    )
    points_W = pp.transform_points(X_WO, points_O)
    model = station_registration_cloud(0.004)[0]
    distance, _ = cKDTree(model).query(points_W)
    points_W = points_W[(distance < 0.01) & (points_W[:, 2] > config.floor_clearance_m)]
    return pp.voxel_downsample(pp.crop_roi(points_W, config, X_WO[:3, 3]), config.voxel_size_m)


@pytest.mark.parametrize(
    "pose",
    [(1.9, 0.25, 5.0), (1.1, -0.6, -20.0), (3.0, 0.4, 25.0), (0.8, 0.0, 0.0)],
    ids=["1.9m", "1.2m-bearing", "3m-border", "0.8m"],
)
def test_the_expected_cloud_has_as_many_points_as_a_rendered_frame_gives(pose):
    from drake_dock.sim.rendering import render_frame

    scenario = Scenario()
    x, y, yaw_deg = pose
    frame = render_frame(scenario, (x, y, math.radians(yaw_deg)))
    config = PreprocessConfig()
    X_WO = frame.X_WO.GetAsMatrix4()
    rendered = _station_pixels_cloud(frame, config)
    sampling = pp.CloudSampling(frame.K, frame.depth.shape[1], frame.depth.shape[0], config)
    X_WS = scenario.station_pose.pose_W().GetAsMatrix4()
    expected = expected_station_cloud(X_WS, X_WO, sampling)
    assert len(rendered) > 100
    assert len(expected) == pytest.approx(len(rendered), rel=0.1)
    # The same points, not only as many: nine in ten expected ones have a rendered one within
    # a voxel or a read pixel's footprint at that range (where the two differ at an edge).
    distance, _ = cKDTree(rendered).query(expected)
    footprint = config.pixel_stride * math.hypot(x, y) / frame.K[0, 0]
    assert np.median(distance) < 0.003
    assert np.percentile(distance, 90) < max(config.voxel_size_m, footprint) + 0.002


def test_a_station_out_of_view_or_behind_gives_no_points():
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    sampling = pp.CloudSampling(K, 640, 480, PreprocessConfig())
    # Camera at x = 2 m looking along -x_W (optical z), x_O = +y_W, y_O = -z_W.
    X_WO = np.eye(4)
    X_WO[:3, :3] = np.column_stack([[0, 1, 0], [0, 0, -1], [-1, 0, 0]])
    X_WO[:3, 3] = [2.0, 0.0, 0.35]
    assert len(expected_station_cloud(np.eye(4), X_WO, sampling)) > 300
    behind = np.eye(4)
    behind[0, 3] = 4.0
    assert len(expected_station_cloud(behind, X_WO, sampling)) == 0
    aside = np.eye(4)
    aside[1, 3] = 3.0  # 56 deg off the optical axis, the half field of view is 32.6
    assert len(expected_station_cloud(aside, X_WO, sampling)) == 0
    beyond = np.eye(4)
    beyond[0, 3] = -3.5  # 5.5 m away: past depth_max_m and max_range_m
    assert len(expected_station_cloud(beyond, X_WO, sampling)) == 0


def test_a_cloud_with_far_fewer_points_than_the_station_gives_is_rejected():
    """A sparse cluster that fits the model where it lies (the stereo-noise clusters off a side
    wall of envelope seeds 11 and 35) fails the point fraction; the whole view passes."""
    from drake_dock.sim.rendering import render_frame

    scenario = Scenario()
    frame = render_frame(scenario, (3.0, 0.2, math.radians(4.0)))
    config = PreprocessConfig()
    X_WO = frame.X_WO.GetAsMatrix4()
    cloud = pp.preprocess_depth(frame.depth, frame.K, X_WO, config)
    assert cloud.valid and cloud.sampling is not None
    X_WS = scenario.station_pose.pose_W().GetAsMatrix4()
    expected = len(expected_station_cloud(X_WS, X_WO, cloud.sampling))
    tree = cKDTree(station_registration_cloud(0.005)[0])
    verification = VerificationConfig()
    whole = check_fit(cloud.points_W, X_WS, X_WO[:3, 3], tree, verification, 0.0, expected)
    assert whole.valid, whole.reason
    assert whole.point_fraction > 0.8
    # Every third point: the same fit and extent, a third of the points.
    sparse = check_fit(cloud.points_W[::3], X_WS, X_WO[:3, 3], tree, verification, 0.0, expected)
    assert sparse.fitness == pytest.approx(whole.fitness, abs=0.05)
    assert sparse.extent_fraction > verification.min_extent_fraction
    assert not sparse.valid and "point fraction" in sparse.reason
    # Without the count (a cloud not made from an image) the measure is not tested.
    unknown = check_fit(cloud.points_W[::3], X_WS, X_WO[:3, 3], tree, verification)
    assert math.isnan(unknown.point_fraction) and unknown.valid
