"""Blob detection and fiducial ordering: synthetic projection-based images (exact ground truth)
with distractors, blur, occlusion and dim light, and real VTK renders of the station."""

import cv2
import numpy as np
import pytest
from pydrake.math import RigidTransform

from drake_dock.config.features import BlobDetectorConfig
from drake_dock.config.scenario import CameraParams, Scenario
from drake_dock.perception import blobs, features
from drake_dock.perception.synthetic_fiducials import add_distractors, render_synthetic
from drake_dock.station import geometry as sg
from drake_dock.vehicle import frames

K = CameraParams().intrinsics()
X_WS = frames.pose_from_planar(0.3, -0.2, 0.4)


def in_view_pose(rng, distance=(0.45, 2.5), lateral=(-0.4, 0.4), yaw=(-0.5, 0.5)):
    """A random robot pose from which all four fiducials are fully inside the image."""
    while True:
        p_W = X_WS.multiply([rng.uniform(*distance), rng.uniform(*lateral), 0.0])
        pose = np.array([p_W[0], p_W[1], 0.4 + rng.uniform(*yaw)])
        s, Z = features.project_fiducials(pose, X_WS, K)
        r = K[0, 0] * sg.FIDUCIAL_RADIUS_M / Z + 2
        if np.all((s[:, 0] > r) & (s[:, 0] < 640 - r) & (s[:, 1] > r) & (s[:, 1] < 480 - r)):
            return pose


def detect(img, config=None, s_pred=None, Z_pred=None):
    candidates = blobs.detect_blob_candidates(img, config)
    return blobs.match_fiducials(candidates, K, config, s_pred, Z_pred)


def test_ordering_is_never_wrong_over_200_random_poses():
    rng = np.random.default_rng(2026)
    wrong = missing = 0
    errors = []
    for _ in range(200):
        pose = in_view_pose(rng)
        frame = render_synthetic(pose, X_WS, K, rng=rng, with_depth=False)
        match = detect(frame.color)
        error = np.linalg.norm(match.s_px - frame.s_true_px, axis=1)
        wrong += int(np.any(error[match.valid] > 3.0))
        missing += int(np.count_nonzero(~match.valid))
        errors.extend(error[match.valid])
    assert wrong == 0
    assert missing <= 10  # of 800 features (a fiducial merged into dark texture may drop out)
    assert np.sqrt(np.mean(np.square(errors))) < 0.3


def test_a_camera_mounted_4_mm_off_its_height_keeps_all_four_near_the_seat():
    """The layout fit assumes the camera's nominal height; a mount 4 mm off shifts the image by
    7 px at 0.3 m, more than the fit's fixed residual. Its tolerance grows with 1/depth (the
    height tolerance), so all four stay matched, in order, from 0.3 to 0.5 m."""
    rng = np.random.default_rng(36)
    X_WS_low = RigidTransform(X_WS.rotation(), X_WS.translation() + [0.0, 0.0, -0.004])
    for _ in range(6):
        pose = in_view_pose(rng, distance=(0.3, 0.5), lateral=(-0.03, 0.03), yaw=(-0.05, 0.05))
        frame = render_synthetic(pose, X_WS_low, K, rng=rng, with_depth=False)
        match = detect(frame.color)
        assert np.all(match.valid), match.valid
        np.testing.assert_allclose(match.s_px, frame.s_true_px, atol=1.0)


def test_distractor_disks_are_rejected():
    rng = np.random.default_rng(4)
    for _ in range(10):
        pose = in_view_pose(rng, distance=(0.6, 1.5))
        frame = render_synthetic(pose, X_WS, K, rng=rng)
        radius = K[0, 0] * sg.FIDUCIAL_RADIUS_M / np.mean(frame.Z_true)
        add_distractors(frame.color, rng, 6, radius, frame.s_true_px)
        match = detect(frame.color)
        error = np.linalg.norm(match.s_px - frame.s_true_px, axis=1)
        assert np.all(error[match.valid] < 1.0)
        assert np.count_nonzero(match.valid) >= 3


def test_look_alikes_alone_are_not_fiducials():
    """Solid disks, coloured disks and rings with a too-large centre are never candidates. A
    square with a light centre can pass as a fiducial merged with dark surroundings (the disk is
    cut out of the dark region around a light centre); only the layout check stops it."""
    rng = np.random.default_rng(5)
    img = np.full((480, 640, 3), 120, np.uint8)
    centres = add_distractors(img, rng, 8, 12.0, np.array([[-100.0, -100.0]]))
    candidates = blobs.detect_blob_candidates(img)
    not_square = np.array([c for i, c in enumerate(centres) if i % 4 != 2])
    for c in candidates:
        assert np.min(np.linalg.norm(not_square - c.centre_px, axis=1)) > 20.0
    assert not np.any(blobs.match_fiducials(candidates, K).valid)


def test_a_true_layout_candidate_set_with_an_extra_fiducial_look_alike():
    """A fifth, perfect fiducial at a wrong place: the layout fit must pick the right four."""
    rng = np.random.default_rng(6)
    pose = in_view_pose(rng, distance=(0.8, 1.2), lateral=(-0.1, 0.1), yaw=(-0.1, 0.1))
    frame = render_synthetic(pose, X_WS, K, rng=rng)
    radius = K[0, 0] * sg.FIDUCIAL_RADIUS_M / np.mean(frame.Z_true)
    centre = frame.s_true_px.mean(axis=0) + [0.0, 60.0]
    cv2.circle(frame.color, tuple(int(v) for v in centre), int(radius * 1.8), (219,) * 3, -1)
    cv2.circle(frame.color, tuple(int(v) for v in centre), int(radius), (15,) * 3, -1)
    cv2.circle(frame.color, tuple(int(v) for v in centre), int(radius * 0.39), (247,) * 3, -1)
    candidates = blobs.detect_blob_candidates(frame.color)
    assert len(candidates) == 5
    match = blobs.match_fiducials(candidates, K)
    np.testing.assert_allclose(match.s_px, frame.s_true_px, atol=0.6)


def test_mirrored_layout_is_not_accepted():
    """The image flipped left-right shows the mirror image of the layout: no upright camera sees
    the real layout like that, so nothing may be ordered (a wrong order is worse than none)."""
    rng = np.random.default_rng(7)
    bad = 0
    for _ in range(20):
        pose = in_view_pose(rng, distance=(0.6, 2.0))
        frame = render_synthetic(pose, X_WS, K, rng=rng)
        flipped = np.ascontiguousarray(frame.color[:, ::-1])
        bad += int(np.any(detect(flipped).valid))
    assert bad == 0


def test_blur_and_dim_light_and_noise():
    rng = np.random.default_rng(8)
    for _ in range(10):
        pose = in_view_pose(rng, distance=(0.5, 1.5))
        frame = render_synthetic(pose, X_WS, K, rng=rng)
        for img, tolerance in (
            (cv2.GaussianBlur(frame.color, (0, 0), 1.5), 1.0),
            ((frame.color * 0.3).astype(np.uint8), 1.0),
            (
                np.clip(frame.color + rng.normal(0, 4, frame.color.shape), 0, 255).astype(np.uint8),
                1.0,
            ),
        ):
            match = detect(img)
            error = np.linalg.norm(match.s_px - frame.s_true_px, axis=1)
            assert np.all(match.valid)
            assert np.all(error < tolerance)


def test_occlusion_of_one_fiducial_keeps_the_other_three_in_order():
    rng = np.random.default_rng(9)
    for hidden in range(4):
        pose = in_view_pose(rng, distance=(0.6, 1.6))
        frame = render_synthetic(pose, X_WS, K, rng=rng)
        r = K[0, 0] * sg.FIDUCIAL_RADIUS_M / frame.Z_true[hidden]
        u, v = frame.s_true_px[hidden]
        cv2.rectangle(
            frame.color,
            (int(u - 1.5 * r), int(v - 1.5 * r)),
            (int(u + 1.5 * r), int(v + 1.5 * r)),
            (190, 185, 180),
            -1,
        )
        match = detect(frame.color)
        assert not match.valid[hidden]
        others = np.arange(4) != hidden
        assert np.all(match.valid[others])
        np.testing.assert_allclose(match.s_px[others], frame.s_true_px[others], atol=0.6)


def test_partial_occlusion_is_never_misordered():
    rng = np.random.default_rng(10)
    for k in range(12):
        pose = in_view_pose(rng, distance=(0.6, 1.6))
        frame = render_synthetic(pose, X_WS, K, rng=rng)
        hidden = k % 4
        r = K[0, 0] * sg.FIDUCIAL_RADIUS_M / frame.Z_true[hidden]
        u, v = frame.s_true_px[hidden]
        # A bar across a third of the disk.
        cv2.rectangle(
            frame.color,
            (int(u - 2 * r), int(v + 0.3 * r)),
            (int(u + 2 * r), int(v + 2 * r)),
            (90, 90, 90),
            -1,
        )
        match = detect(frame.color)
        error = np.linalg.norm(match.s_px - frame.s_true_px, axis=1)
        assert np.all(error[match.valid] < 3.0)


def test_two_fiducials_are_ordered_only_with_a_pose_estimate():
    rng = np.random.default_rng(11)
    pose = in_view_pose(rng, distance=(0.7, 1.2))
    frame = render_synthetic(pose, X_WS, K, rng=rng)
    for hidden in (0, 3):
        r = K[0, 0] * sg.FIDUCIAL_RADIUS_M / frame.Z_true[hidden]
        u, v = frame.s_true_px[hidden]
        cv2.circle(frame.color, (int(u), int(v)), int(1.6 * r), (219,) * 3, -1)
    assert not np.any(detect(frame.color).valid)
    # A pose estimate 2 cm / 1 deg off still orders the two that are left.
    X_WS_est = X_WS @ frames.pose_from_planar(0.02, -0.02, np.radians(1.0))
    s_pred, Z_pred = features.project_fiducials(pose, X_WS_est, K)
    match = detect(frame.color, None, s_pred, Z_pred)
    assert match.method == "prediction"
    np.testing.assert_array_equal(match.valid, [False, True, True, False])
    np.testing.assert_allclose(match.s_px[1:3], frame.s_true_px[1:3], atol=0.6)


def test_layout_fit_recovers_the_camera_pose_and_depths():
    rng = np.random.default_rng(12)
    pose = in_view_pose(rng)
    s, Z = features.project_fiducials(pose, X_WS, K)
    xy = features.pixels_to_normalized(s, K)
    params, rms = blobs.fit_upright_camera(
        xy[None], sg.fiducial_centres_S()[None], blobs.camera_height_m()
    )
    X_SO = X_WS.inverse() @ features.X_WO_from_robot_pose(pose)
    p_SO = X_SO.translation()
    z_O_S = X_SO.rotation().matrix()[:, 2]
    np.testing.assert_allclose(params[0, :2], p_SO[:2], atol=1e-6)
    assert np.cos(params[0, 2] - np.arctan2(z_O_S[1], z_O_S[0])) > 1 - 1e-9
    assert rms[0] < 1e-9


def test_robust_depths_ignore_dropouts_and_missing_returns():
    rng = np.random.default_rng(13)
    depth = np.full((60, 80), 1.5, np.float32) + rng.normal(0, 0.002, (60, 80)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.3] = np.inf
    depth[10:20, 10:20] = np.inf
    s = np.array([[40.2, 30.7], [15.0, 15.0], [np.nan, np.nan], [79.6, 59.5]])
    Z = blobs.robust_depths(depth, s, 2)
    assert abs(Z[0] - 1.5) < 0.005 and abs(Z[3] - 1.5) < 0.005
    assert np.isnan(Z[1]) and np.isnan(Z[2])


@pytest.fixture(scope="module")
def renders():
    from drake_dock.sim.rendering import render_frame

    scenario = Scenario()
    station = scenario.station_pose
    X = station.pose_W()
    out = []
    for distance, lateral, yaw in (
        (1.0, 0.05, 0.08),
        (1.0, -0.1, -0.1),
        (2.0, 0.1, 0.1),
        (2.0, -0.15, -0.05),
    ):
        # Camera at ``distance`` from the fiducial plane (it sits 0.1 m behind the base).
        x_face = sg.fiducial_centres_S()[0, 0]
        p_W = X.multiply([x_face + distance + 0.1, lateral, 0.0])
        pose = (p_W[0], p_W[1], station.yaw_rad + yaw)
        frame = render_frame(scenario, pose)
        s_true, Z_true = features.project_fiducials(pose, X, frame.K)
        out.append((distance, frame, s_true, Z_true))
    return out


def test_accuracy_on_noise_free_renders(renders):
    config = BlobDetectorConfig()
    for distance, frame, s_true, Z_true in renders:
        candidates = blobs.detect_blob_candidates(frame.color, config)
        match = blobs.match_fiducials(candidates, frame.K, config)
        assert np.all(match.valid), distance
        rms = np.sqrt(np.mean(np.sum((match.s_px - s_true) ** 2, axis=1)))
        assert rms <= (0.5 if distance <= 1.0 else 1.0), (distance, rms)
        Z = blobs.robust_depths(frame.depth, match.s_px)
        np.testing.assert_allclose(Z, Z_true, atol=0.01)


def test_compiled_layout_fit_matches_the_numpy_reference():
    rng = np.random.default_rng(14)
    cand, fid = blobs._assignments(5, 4)
    P = sg.fiducial_centres_S()[fid]
    xy = rng.uniform(-0.4, 0.4, (len(cand), 4, 2))
    s, _ = features.project_fiducials(in_view_pose(rng), X_WS, K)
    xy[0] = features.pixels_to_normalized(s, K)[fid[0]]
    hc = blobs.camera_height_m()
    for refine_below in (np.inf, 0.05):
        p1, r1 = blobs.fit_upright_camera(xy, P, hc, refine_below=refine_below)
        p2, r2 = blobs.fit_upright_camera_reference(xy, P, hc, refine_below=refine_below)
        finite = np.isfinite(r2)
        np.testing.assert_array_equal(np.isfinite(r1), finite)
        np.testing.assert_allclose(r1[finite], r2[finite], atol=1e-9)
        np.testing.assert_allclose(p1[finite], p2[finite], atol=1e-7)


def test_search_window_gives_the_full_frame_result_and_falls_back():
    rng = np.random.default_rng(15)
    pose = in_view_pose(rng, distance=(1.5, 2.2), lateral=(-0.1, 0.1), yaw=(-0.1, 0.1))
    frame = render_synthetic(pose, X_WS, K, rng=rng, with_depth=False)
    config = BlobDetectorConfig()
    full = blobs.detect_fiducials(frame.color, K, config)
    assert blobs.roi_window(full.s_px, frame.color.shape, config) is not None
    windowed = blobs.detect_fiducials(frame.color, K, config, roi_hint_px=full.s_px)
    assert np.all(windowed.valid)
    np.testing.assert_allclose(windowed.s_px, full.s_px, atol=0.05)
    # A hint in the wrong corner finds nothing in its window: the whole image is searched.
    wrong_hint = np.array([[10.0, 10.0], [60.0, 10.0], [20.0, 50.0], [50.0, 30.0]])
    fallback = blobs.detect_fiducials(frame.color, K, config, roi_hint_px=wrong_hint)
    np.testing.assert_allclose(fallback.s_px, full.s_px, atol=1e-9)
