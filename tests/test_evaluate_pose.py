"""``drake-dock evaluate-pose``: Table 6.1's files and columns, and the pose-error maths."""

import csv
import math

import numpy as np
from scipy.spatial.transform import Rotation

from drake_dock.config.scenario import Scenario
from drake_dock.evaluation import pose_experiment as ep


def test_pose_errors_are_distance_and_geodesic_angle():
    X_true = np.eye(4)
    X_est = np.eye(4)
    X_est[:3, :3] = Rotation.from_euler("xyz", [3, -4, 12], degrees=True).as_matrix()
    X_est[:3, 3] = [0.03, -0.04, 0.0]
    position, angle = ep.pose_errors(X_est, X_true)
    assert math.isclose(position, 0.05)
    assert math.isclose(angle, Rotation.from_matrix(X_est[:3, :3]).magnitude() * 180 / math.pi)


def test_evaluation_poses_see_the_station_at_the_thesis_distances():
    scenario = Scenario()
    scenario.station_pose.x, scenario.station_pose.y, scenario.station_pose.yaw_deg = 0.5, -0.2, 30
    poses = ep.robot_poses_W(scenario)
    distances = [math.hypot(x - 0.5, y + 0.2) for x, y, _ in poses]
    np.testing.assert_allclose(distances, [1.6, 2.13, 2.13], atol=0.01)
    # The camera (robot -x) looks at the station: robot heading within 10 deg of the station's.
    assert all(abs(math.degrees(yaw) - 30) <= 10 for _, _, yaw in poses)


def test_command_writes_the_table(tmp_path):
    from drake_dock.cli import main

    scenario = tmp_path / "scenario.yaml"
    scenario.write_text("station_pose: {x: 0.3, y: 0.2, yaw_deg: 20.0}\nseed: 3\n")
    out = tmp_path / "out"
    code = main(["evaluate-pose", "--scenario", str(scenario), "--out", str(out), "--trials", "1"])
    for name in ("pose_table.csv", "pose_table.md", "pose_trials.csv", "pose_table.png"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader(open(out / "pose_table.csv")))
    assert [r["pose"] for r in rows] == ["1", "2", "3"]
    assert set(ep.COLUMNS) == set(rows[0])
    for r in rows:
        assert float(r["gicp_position_error_m"]) < 0.01
        assert float(r["gicp_attitude_error_deg"]) < 0.5
        assert float(r["success_rate_pct"]) == 100.0
        assert float(r["goicp_runtime_s"]) > 0
    assert code == 0
    assert "Table 6.1" in (out / "pose_table.md").read_text()


def test_bad_trial_count_is_a_user_error(tmp_path, capsys):
    from drake_dock.cli import main

    scenario = tmp_path / "scenario.yaml"
    scenario.write_text("seed: 1\n")
    assert main(["evaluate-pose", "--scenario", str(scenario), "--trials", "0"]) == 2
    assert "--trials" in capsys.readouterr().err


def _depth_error_correlation(camera, rng_seed=0):
    """Error of one noisy depth frame at the first evaluation pose, and the correlation of
    horizontally neighbouring errors on the station."""
    scenario = Scenario()
    scenario.camera = camera
    world_camera = ep.WorldCamera(scenario)
    frame = world_camera.frame(ep.robot_poses_W(scenario)[0])
    noisy = world_camera.noisy_depth(frame, np.random.default_rng(rng_seed))
    valid = np.isfinite(frame.depth) & (frame.depth < 2.0) & np.isfinite(noisy) & (noisy > 0)
    error = np.where(valid, noisy - frame.depth, np.nan)
    a, b = error[:, :-1].ravel(), error[:, 1:].ravel()
    both = np.isfinite(a) & np.isfinite(b)
    return error, float(np.corrcoef(a[both], b[both])[0, 1])


def test_the_frames_carry_the_scenarios_depth_error_model():
    """Table 6.1 and the bench's perception stages see the camera's own depth errors: stereo
    (correlated between neighbours, sigma_z = z^2 sigma_d / (f b)) in the realistic world,
    independent Gaussian in the ideal one."""
    import dataclasses

    from drake_dock.config.scenario import CameraParams

    gaussian = CameraParams().scaled(0.5)
    stereo = dataclasses.replace(
        gaussian,
        depth_model="stereo",
        baseline_m=0.063,
        disparity_sigma_px=0.5,
        disparity_correlation_px=2.0,
    )
    _, gaussian_correlation = _depth_error_correlation(gaussian)
    error, stereo_correlation = _depth_error_correlation(stereo)
    assert abs(gaussian_correlation) < 0.1
    assert stereo_correlation > 0.5
    # sigma_z at ~1.5 m: 1.5^2 * 0.5 / (f * 0.063) with the half-resolution focal length.
    expected = 1.5**2 * 0.5 / (stereo.fx * 0.063)
    assert 0.5 * expected < np.nanstd(error) < 2.0 * expected
