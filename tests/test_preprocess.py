"""Point-cloud preprocessing (5.1): back-projection, oriented plane removal, station left over;
degenerate images give an invalid cloud, never an exception."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from drake_dock.config.perception import PreprocessConfig
from drake_dock.config.scenario import Scenario
from drake_dock.perception import preprocess as pp
from drake_dock.perception.gicp import station_registration_cloud


@pytest.fixture(scope="module")
def frame():
    from drake_dock.sim.rendering import render_frame

    return render_frame(Scenario(), (1.9, 0.25, math.radians(5.0)))


def test_back_projection_inverts_the_pinhole_model():
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    depth = np.full((480, 640), np.inf, dtype=np.float32)
    depth[100, 400] = 2.0
    depth[300, 50] = 1.5
    points = pp.depth_to_points_O(depth, K)
    assert points.shape == (2, 3)
    for p in points:
        u = K[0, 0] * p[0] / p[2] + K[0, 2]
        v = K[1, 1] * p[1] / p[2] + K[1, 2]
        assert (round(v), round(u)) in {(100, 400), (300, 50)}
    # A window and a stride only select pixels.
    assert len(pp.depth_to_points_O(depth, K, window=(390, 90, 410, 110))) == 1
    assert len(pp.depth_to_points_O(depth, K, stride=2)) == 2


@pytest.mark.parametrize("leaf", [0.012, 0.006, 0.05])
def test_voxel_grid_matches_open3d(leaf):
    """The voxel centroids are Open3D's voxel_down_sample's (any order), for clustered points
    with negative coordinates, duplicates and a single far point."""
    import open3d as o3d

    rng = np.random.default_rng(3)
    points = np.vstack(
        [
            rng.normal([-1.5, 2.0, 0.3], 0.2, size=(4000, 3)),
            rng.uniform(-0.05, 0.05, size=(500, 3)),
            np.repeat([[0.25, -0.25, 0.125]], 7, axis=0),
            [[30.0, -40.0, 5.0]],
        ]
    )
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    expected = np.asarray(cloud.voxel_down_sample(leaf).points)
    got = pp.voxel_downsample(points, leaf)
    assert got.shape == expected.shape
    np.testing.assert_allclose(got[np.lexsort(got.T)], expected[np.lexsort(expected.T)], atol=1e-12)
    assert len(pp.voxel_downsample(points[:0], leaf)) == 0


def test_plane_orientation_constraint():
    assert pp.classify_plane([0, 0, 1], 10) == "floor"
    assert pp.classify_plane([0, 0.05, -1], 10) == "floor"
    assert pp.classify_plane([1, 0, 0.1], 10) == "wall"
    assert pp.classify_plane([1, 0, 1], 10) == "other"


def test_render_leaves_the_station_without_floor_and_wall(frame):
    cloud = pp.preprocess_depth(frame.depth, frame.K, frame.X_WO.GetAsMatrix4(), timestamp_s=1.5)
    assert cloud.valid, cloud.reason
    assert cloud.timestamp_s == 1.5
    kinds = sorted(kind for kind, _, _ in cloud.planes)
    assert kinds == ["floor", "wall"]
    floor = next(p for p in cloud.planes if p[0] == "floor")
    assert abs(floor[2]) < 0.01  # the floor plane z = 0
    # What is left lies on the station (at the origin of the default scenario).
    model = station_registration_cloud(0.005)[0]
    for points in (cloud.points_W, cloud.tracking_points_W):
        d, _ = cKDTree(model).query(points)
        assert np.mean(d < 0.02) > 0.97
        assert 200 < len(points) < 8000
    assert len(cloud.tracking_points_W) > 2 * len(cloud.points_W)
    # ... and covers it: the panel, both front posts and the funnel are all there.
    p = cloud.points_W
    assert p[:, 1].min() < -0.12 and p[:, 1].max() > 0.12
    assert p[:, 2].max() > 0.6 and p[:, 0].max() > 0.15
    # Voxel grid: no two points closer than about a voxel.
    d2, _ = cKDTree(p).query(p, k=2)
    assert np.median(d2[:, 1]) > 0.6 * PreprocessConfig().voxel_size_m


@pytest.mark.parametrize(
    "depth",
    [
        np.zeros((0, 0), dtype=np.float32),
        np.full((48, 64), np.nan, dtype=np.float32),
        np.full((48, 64), np.inf, dtype=np.float32),
        np.zeros((48, 64), dtype=np.float32),
    ],
    ids=["empty", "all-nan", "no-return", "zeros"],
)
def test_degenerate_images_give_an_invalid_cloud(depth):
    K = np.array([[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]])
    cloud = pp.preprocess_depth(depth, K, np.eye(4))
    assert not cloud.valid and cloud.reason
    assert cloud.points_W.shape == (0, 3)


def test_a_tiny_cloud_is_invalid():
    K = np.array([[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]])
    depth = np.full((48, 64), np.inf, dtype=np.float32)
    depth[20:23, 30:33] = 1.0  # nine points
    cloud = pp.preprocess_depth(depth, K, np.eye(4))
    assert not cloud.valid and "points left" in cloud.reason


def test_a_large_vertical_plane_is_a_wall_but_a_station_face_is_not():
    rng = np.random.default_rng(0)
    y, z = np.meshgrid(np.linspace(-1.5, 1.5, 120), np.linspace(0.05, 2.0, 80))
    wall = np.column_stack([np.full(y.size, -1.2), y.ravel(), z.ravel()])
    panel_y, panel_z = np.meshgrid(np.linspace(-0.14, 0.14, 30), np.linspace(0.4, 0.62, 24))
    panel = np.column_stack([np.full(panel_y.size, 0.076), panel_y.ravel(), panel_z.ravel()])
    points = np.vstack([wall, panel]) + rng.normal(0, 0.001, (len(wall) + len(panel), 3))
    config = PreprocessConfig(plane_min_points=100)
    rest, planes = pp.remove_planes(points, config)
    assert [kind for kind, _, _ in planes] == ["wall"]
    assert len(rest) == len(panel)  # the station's panel, a smaller vertical plane, stays


def test_a_station_face_found_first_does_not_hide_the_wall_behind_it():
    """The face has more points than the side wall, so RANSAC finds it first; it is set aside
    (kept), and the wall is still removed."""
    rng = np.random.default_rng(2)
    y, z = np.meshgrid(np.linspace(-0.14, 0.14, 40), np.linspace(0.05, 0.65, 80))
    face = np.column_stack([np.full(y.size, 0.07), y.ravel(), z.ravel()])
    x, z = np.meshgrid(np.linspace(-1.0, 1.0, 60), np.linspace(0.05, 1.0, 30))
    wall = np.column_stack([x.ravel(), np.full(x.size, 2.5), z.ravel()])
    assert len(face) > len(wall)
    points = np.vstack([face, wall]) + rng.normal(0, 0.001, (len(face) + len(wall), 3))
    rest, planes = pp.remove_planes(points, PreprocessConfig(plane_min_points=100))
    assert [kind for kind, _, _ in planes] == ["wall"]
    assert abs(planes[0][1][1]) == pytest.approx(1.0, abs=0.01)  # the wall at y = 2.5
    assert len(rest) == len(face)


def test_far_from_the_camera_a_wall_takes_its_noise_with_it():
    """Beyond the fixed wall clearance, points within wall_clearance_sigmas of the depth noise
    predicted at their range go with a removed wall: 3.8 m out (sigma 4.6 cm) a point 6 cm off
    the wall goes, 1.5 m out (sigma 0.7 cm) it stays."""
    y, z = np.meshgrid(np.linspace(-1.5, 1.5, 60), np.linspace(0.05, 1.5, 30))
    wall = np.column_stack([np.full(y.size, -1.2), y.ravel(), z.ravel()])
    off_wall = np.array([[-1.14, 0.0, 0.5], [-1.14, 1.0, 0.5]])  # 6 cm in front of it
    config = PreprocessConfig(plane_min_points=100, depth_sigma_at_1m_m=0.0032)
    far_camera, near_camera = np.array([2.6, 0.0, 0.5]), np.array([0.36, 0.0, 0.5])
    rest, planes = pp.remove_planes(np.vstack([wall, off_wall]), config, camera_W=far_camera)
    assert [kind for kind, _, _ in planes] == ["wall"] and len(rest) == 0
    rest, _ = pp.remove_planes(np.vstack([wall, off_wall]), config, camera_W=near_camera)
    assert len(rest) == 2
    # Without a camera (or a noise model) the fixed clearance.
    rest, _ = pp.remove_planes(np.vstack([wall, off_wall]), config)
    assert len(rest) == 2


def test_a_far_noisy_wall_is_found_with_a_band_as_wide_as_its_noise():
    """Envelope seed 7: a wall 3.9 m out, its stereo noise (sigma 7 cm along the rays) left too
    few points within the fixed 1.2 cm band to count as a plane, and the noise stayed."""
    rng = np.random.default_rng(4)
    camera = np.array([2.9, -1.4, 0.5])
    x, z = np.meshgrid(np.linspace(2.0, 5.0, 35), np.linspace(0.05, 1.2, 25))
    wall = np.column_stack([x.ravel(), np.full(x.size, 2.5), z.ravel()])
    rays = wall - camera
    ranges = np.linalg.norm(rays, axis=1)
    sigma_1m = 0.0048
    noisy = wall + rays / ranges[:, None] * rng.normal(0, sigma_1m * ranges**2)[:, None]
    with_noise = PreprocessConfig(depth_sigma_at_1m_m=sigma_1m)
    rest, planes = pp.remove_planes(noisy, with_noise, camera_W=camera)
    assert [kind for kind, _, _ in planes] == ["wall"] and len(rest) < 0.05 * len(noisy)
    # With the fixed band alone the wall is not found: the noise would stay.
    rest, planes = pp.remove_planes(noisy, PreprocessConfig(), camera_W=camera)
    assert planes == [] and len(rest) == len(noisy)


def test_noise_in_the_plane_of_a_station_face_does_not_make_it_a_wall():
    """Stereo noise scatters points through the face's plane all over the room: their bounding
    rectangle spans metres, their connected patch is the face's (the extent test reads the
    patch)."""
    rng = np.random.default_rng(3)
    y, z = np.meshgrid(np.linspace(-0.14, 0.14, 30), np.linspace(0.05, 0.65, 60))
    face = np.column_stack([np.full(y.size, 0.07), y.ravel(), z.ravel()])
    scatter = np.column_stack(
        [np.full(150, 0.07), rng.uniform(-2.0, 2.0, 150), rng.uniform(0.05, 1.2, 150)]
    )
    points = np.vstack([face, scatter]) + rng.normal(0, 0.001, (len(face) + len(scatter), 3))
    normal = np.array([1.0, 0.0, 0.0])
    assert np.ptp(points[:, 1]) > pp.MIN_WALL_EXTENT_M  # the old rectangle: a wall
    assert pp._in_plane_extent(points, normal) < pp.MIN_WALL_EXTENT_M
    rest, planes = pp.remove_planes(points, PreprocessConfig(plane_min_points=100))
    assert planes == [] and len(rest) == len(points)


def test_obstacles_are_every_cluster_above_the_floor_not_only_the_station():
    station = station_registration_cloud(0.012)[0]
    station = station[station[:, 0] > 0.0]
    angle, z = np.meshgrid(np.linspace(0, 2 * np.pi, 30, endpoint=False), np.arange(0, 0.5, 0.01))
    crate = np.column_stack(  # a post aside: a cluster that is not the station
        [1.1 + 0.05 * np.cos(angle.ravel()), 1.1 + 0.05 * np.sin(angle.ravel()), z.ravel()]
    )
    cloud = pp.preprocess_points(np.vstack([station, crate]), np.array([2.0, 0.0, 0.3]))
    assert cloud.valid
    assert np.all(np.linalg.norm(cloud.points_W[:, :2], axis=1) < 0.4)  # the station
    crate_seen = cloud.obstacle_points_W[cloud.obstacle_points_W[:, 0] > 0.9]
    assert len(crate_seen) > 0.5 * np.sum(crate[:, 2] >= 0.05)
    assert cloud.obstacle_points_W[:, 2].min() >= PreprocessConfig().obstacle_min_height_m


def test_station_cluster_beats_a_larger_wall_remnant():
    rng = np.random.default_rng(1)
    station = station_registration_cloud(0.012)[0]
    station = station[station[:, 0] > 0.0]
    x, z = np.meshgrid(np.arange(-1.2, -0.3, 0.01), np.arange(0.02, 1.2, 0.01))
    strip = np.column_stack([x.ravel(), np.full(x.size, 2.5), z.ravel()])
    assert len(strip) > len(station)
    points = np.vstack([station, strip]) + rng.normal(0, 0.001, (len(station) + len(strip), 3))
    kept = pp.station_cluster(points, PreprocessConfig())
    assert len(kept) > 0.95 * len(station)
    assert np.all(np.abs(kept[:, 1]) < 0.3)  # nothing of the strip at y = 2.5
    # Only the strip: no station-sized cluster at all.
    assert len(pp.station_cluster(strip, PreprocessConfig())) == 0


def test_tracking_pass_reads_fewer_pixels_near_the_station_for_the_same_surface():
    """At 0.6 m the tracking pass strides over pixels (a pixel spans 1.2 mm, the voxels 6 mm);
    the strided cloud lies on the same surface as the full-resolution one."""
    from drake_dock.sim.rendering import render_frame

    K = Scenario().camera.intrinsics()
    config = PreprocessConfig()
    assert pp.tracking_stride(2.0, K, config) == 1
    assert pp.tracking_stride(0.5, K, config) == 3
    assert pp.tracking_stride(0.5, K, PreprocessConfig(tracking_samples_per_voxel=0)) == 1
    frame = render_frame(Scenario(), (0.6, 0.02, 0.02))
    X_WO = frame.X_WO.GetAsMatrix4()
    strided = pp.preprocess_depth(frame.depth, frame.K, X_WO, config)
    full = pp.preprocess_depth(
        frame.depth, frame.K, X_WO, PreprocessConfig(tracking_samples_per_voxel=0)
    )
    assert strided.valid and full.valid
    assert len(strided.tracking_points_W) > 0.6 * len(full.tracking_points_W)
    d, _ = cKDTree(full.tracking_points_W).query(strided.tracking_points_W)
    assert np.median(d) < 0.003 and np.percentile(d, 95) < 0.006
