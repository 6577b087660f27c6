"""BlobDetector through its ports: fixed images, a short simulation, the pose-estimate gate."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from drake_dock.config.features import BlobDetectorConfig
from drake_dock.config.scenario import CameraParams
from drake_dock.perception import features
from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.perception.synthetic_fiducials import render_synthetic
from drake_dock.station import geometry as sg
from drake_dock.systems.blob_detector import BlobDetector
from drake_dock.vehicle import frames

CAMERA = CameraParams().scaled(0.5)  # 320 x 240 keeps the test fast
K = CAMERA.intrinsics()
X_WS = frames.pose_from_planar(0.2, -0.1, 0.3)


def robot_pose_in_front(distance, lateral=0.0, yaw=0.0):
    p_W = X_WS.multiply([distance, lateral, 0.0])
    return np.array([p_W[0], p_W[1], 0.3 + yaw])


def images(frame):
    h, w = frame.depth.shape
    color = ImageRgba8U(w, h)
    color.mutable_data[..., :3] = frame.color
    color.mutable_data[..., 3] = 255
    depth = ImageDepth32F(w, h)
    depth.mutable_data[..., 0] = frame.depth
    return color, depth


def fixed_context(system, frame, pose, estimate=None):
    context = system.CreateDefaultContext()
    color, depth = images(frame)
    system.GetInputPort("color_image").FixValue(context, color)
    system.GetInputPort("depth_image").FixValue(context, depth)
    system.GetInputPort("robot_state").FixValue(context, np.concatenate([pose, np.zeros(3)]))
    if estimate is not False:
        estimate = StationPoseEstimate() if estimate is None else estimate
        system.GetInputPort("station_pose_estimate").FixValue(context, estimate)
    return context


def run_update(system, context):
    state = context.get_discrete_state().Clone()
    system.CalcForcedDiscreteVariableUpdate(context, state)
    context.SetDiscreteState(state)


def outputs(system, context):
    names = ["features_px", "features_normalized", "depths", "features_valid", "timestamp"]
    return {n: system.GetOutputPort(n).Eval(context).copy() for n in names}


def test_ports_and_sizes():
    system = BlobDetector(K)
    sizes = {
        "features_px": 8,
        "features_normalized": 8,
        "depths": 4,
        "features_valid": 4,
        "timestamp": 1,
    }
    for name, size in sizes.items():
        assert system.GetOutputPort(name).size() == size
    assert system.GetInputPort("robot_state").size() == 6
    for name in ("color_image", "depth_image", "station_pose_estimate"):
        system.GetInputPort(name)  # exists
    context = system.CreateDefaultContext()
    out = outputs(system, context)
    assert np.all(out["features_valid"] == 0) and out["timestamp"][0] == -1.0


@pytest.mark.parametrize("estimate", [False, None, "valid"])
def test_detects_and_orders_features_with_depths(estimate):
    pose = robot_pose_in_front(0.9, 0.05, 0.1)
    frame = render_synthetic(pose, X_WS, K, CAMERA.width, CAMERA.height)
    system = BlobDetector(K)
    if estimate == "valid":
        estimate = StationPoseEstimate(X_WS=X_WS, valid=True)
    context = fixed_context(system, frame, pose, estimate)
    run_update(system, context)
    out = outputs(system, context)
    assert np.all(out["features_valid"] == 1)
    np.testing.assert_allclose(out["features_px"].reshape(-1, 2), frame.s_true_px, atol=0.5)
    np.testing.assert_allclose(
        out["features_normalized"].reshape(-1, 2),
        features.pixels_to_normalized(frame.s_true_px, K),
        atol=0.5 / K[0, 0],
    )
    np.testing.assert_allclose(out["depths"], frame.Z_true, atol=0.01)


def test_depth_falls_back_to_the_pose_estimate_prediction():
    pose = robot_pose_in_front(0.9)
    frame = render_synthetic(pose, X_WS, K, CAMERA.width, CAMERA.height)
    frame.depth[:] = np.inf  # no depth returns at all
    system = BlobDetector(K)
    context = fixed_context(system, frame, pose, StationPoseEstimate(X_WS=X_WS, valid=True))
    run_update(system, context)
    out = outputs(system, context)
    _, Z_pred = features.project_fiducials(pose, X_WS, K)
    np.testing.assert_allclose(out["depths"], Z_pred, atol=1e-9)
    assert np.all(out["features_valid"] == 1)


def test_a_wrong_pose_estimate_invalidates_inconsistent_features():
    pose = robot_pose_in_front(0.9)
    frame = render_synthetic(pose, X_WS, K, CAMERA.width, CAMERA.height)
    far_off = frames.pose_from_planar(0.2, 0.4, 0.3)  # 0.5 m sideways: far outside the gate
    system = BlobDetector(K, BlobDetectorConfig(prediction_gate_px=30.0))
    context = fixed_context(system, frame, pose, StationPoseEstimate(X_WS=far_off, valid=True))
    run_update(system, context)
    assert np.all(outputs(system, context)["features_valid"] == 0)
    # The same estimate flagged invalid is ignored.
    context = fixed_context(system, frame, pose, StationPoseEstimate(X_WS=far_off, valid=False))
    run_update(system, context)
    assert np.all(outputs(system, context)["features_valid"] == 1)


def test_prediction_takes_the_upright_station():
    """An estimate slid 8 cm down the station's face and pitched 2.5 deg (a 6-DOF GICP near the
    face, envelope seed 42) predicts the fiducials as the upright station at its planar pose
    does: all four found in the right order, not the lower pair in the upper pair's slots."""
    from pydrake.math import RigidTransform, RollPitchYaw

    pose = robot_pose_in_front(0.5, 0.02)
    frame = render_synthetic(pose, X_WS, K, CAMERA.width, CAMERA.height)
    tilted = RigidTransform(
        X_WS.rotation().multiply(RollPitchYaw(0.0, np.radians(2.5), 0.0).ToRotationMatrix()),
        X_WS.translation() + [0.0, 0.0, -0.08],
    )
    system = BlobDetector(K)
    context = fixed_context(system, frame, pose, StationPoseEstimate(X_WS=tilted, valid=True))
    run_update(system, context)
    out = outputs(system, context)
    assert np.all(out["features_valid"] == 1)
    np.testing.assert_allclose(out["features_px"].reshape(-1, 2), frame.s_true_px, atol=0.5)


def test_periodic_update_in_a_simulator():
    pose = robot_pose_in_front(1.2, -0.05)
    frame = render_synthetic(pose, X_WS, K, CAMERA.width, CAMERA.height)
    config = BlobDetectorConfig(period_s=0.05, offset_s=0.01)  # updates at 0.01, 0.06, 0.11
    system = BlobDetector(K, config)
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    color, depth = images(frame)
    system.GetInputPort("color_image").FixValue(context, color)
    system.GetInputPort("depth_image").FixValue(context, depth)
    system.GetInputPort("robot_state").FixValue(context, np.concatenate([pose, np.zeros(3)]))
    simulator.AdvanceTo(0.12)
    out = outputs(system, context)
    assert out["timestamp"][0] == pytest.approx(0.11)
    assert np.all(out["features_valid"] == 1)
    np.testing.assert_allclose(out["features_px"].reshape(-1, 2), frame.s_true_px, atol=0.5)


def test_nothing_to_see_gives_no_valid_features():
    pose = robot_pose_in_front(1.0)
    frame = render_synthetic(pose, X_WS, K, CAMERA.width, CAMERA.height)
    frame.color[:] = 180
    system = BlobDetector(K)
    context = fixed_context(system, frame, pose)
    run_update(system, context)
    out = outputs(system, context)
    assert np.all(out["features_valid"] == 0)
    assert np.all(np.isfinite(out["features_px"])) and np.all(out["depths"] > 0)


def test_wired_to_the_simulated_robot_side():
    """The detector on the simulated robot side (VTK render + sensor noise) through its ports."""
    from pydrake.systems.framework import DiagramBuilder

    from drake_dock.config.scenario import PlanarPose, Scenario
    from drake_dock.diagram.sim_robot import SimulatedRobot

    scenario = Scenario()
    scenario.camera = CameraParams().scaled(0.5)
    x_face = sg.fiducial_centres_S()[0, 0]
    scenario.robot_initial_pose = PlanarPose(x=x_face + 0.9 + 0.1, y=0.03, yaw_deg=4.0)
    builder = DiagramBuilder()
    robot = builder.AddSystem(SimulatedRobot(scenario))
    K_half = scenario.camera.intrinsics()
    detector = builder.AddSystem(BlobDetector(K_half, scenario.blobs))
    for name in ("color_image", "depth_image", "robot_state"):
        builder.Connect(robot.GetOutputPort(name), detector.GetInputPort(name))
    builder.ExportInput(robot.GetInputPort("thrust_command"), "thrust_command")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.GetInputPort("thrust_command").FixValue(context, np.zeros(4))
    simulator.AdvanceTo(0.04)
    det_context = detector.GetMyContextFromRoot(context)
    out = outputs(detector, det_context)
    pose = scenario.robot_initial_pose
    s_true, Z_true = features.project_fiducials(
        pose.xy_yaw(), frames.pose_from_planar(0.0, 0.0, 0.0), K_half
    )
    assert np.all(out["features_valid"] == 1)
    np.testing.assert_allclose(out["features_px"].reshape(-1, 2), s_true, atol=0.6)
    np.testing.assert_allclose(out["depths"], Z_true, atol=0.02)


def test_timestamp_is_the_image_time_when_connected():
    pose = robot_pose_in_front(1.0)
    frame = render_synthetic(pose, X_WS, K, CAMERA.width, CAMERA.height)
    system = BlobDetector(K)
    context = fixed_context(system, frame, pose)
    context.SetTime(2.0)
    run_update(system, context)
    assert outputs(system, context)["timestamp"][0] == 2.0
    system.GetInputPort("image_time").FixValue(context, [1.9667])
    run_update(system, context)
    assert outputs(system, context)["timestamp"][0] == 1.9667


def test_depth_frames_says_which_frames_give_depths():
    """With ``depth_frames`` the depth image is read only for the frames it accepts: a depth
    image 0.5 m off gives its depths on those, the last depths stay on the others."""
    pose = robot_pose_in_front(1.0)
    frame = render_synthetic(pose, X_WS, K, CAMERA.width, CAMERA.height)
    system = BlobDetector(K, depth_frames=lambda capture_time_s: capture_time_s < 1.0)
    context = fixed_context(system, frame, pose)
    system.GetInputPort("image_time").FixValue(context, [0.5])
    run_update(system, context)
    measured = outputs(system, context)["depths"]
    np.testing.assert_allclose(measured, frame.Z_true, atol=0.01)
    _, far = images(frame)
    far.mutable_data[...] += 0.5
    system.GetInputPort("depth_image").FixValue(context, far)
    system.GetInputPort("image_time").FixValue(context, [1.5])  # not a depth frame
    run_update(system, context)
    np.testing.assert_array_equal(outputs(system, context)["depths"], measured)
    system.GetInputPort("image_time").FixValue(context, [0.9])  # a depth frame
    run_update(system, context)
    np.testing.assert_allclose(outputs(system, context)["depths"], frame.Z_true + 0.5, atol=0.01)


def test_depths_between_depth_frames_follow_the_robot():
    """Between depth frames a feature's depth is the estimate's prediction at the robot's new
    pose plus the offset measured at the last read: the robot moves 10 cm closer with an
    estimate 2 cm off, and the depths are the new view's true ones, not the last frame's."""
    biased = frames.pose_from_planar(*(X_WS.translation()[:2] + [0.02, 0.0]), 0.3)
    estimate = StationPoseEstimate(X_WS=biased, valid=True)
    system = BlobDetector(K, depth_frames=lambda capture_time_s: capture_time_s < 1.0)
    far_pose = robot_pose_in_front(1.0)
    far = render_synthetic(far_pose, X_WS, K, CAMERA.width, CAMERA.height)
    context = fixed_context(system, far, far_pose, estimate)
    system.GetInputPort("image_time").FixValue(context, [0.5])
    run_update(system, context)
    np.testing.assert_allclose(outputs(system, context)["depths"], far.Z_true, atol=0.01)
    near_pose = robot_pose_in_front(0.9)
    near = render_synthetic(near_pose, X_WS, K, CAMERA.width, CAMERA.height)
    color, depth = images(near)
    depth.mutable_data[...] += 0.5  # never read: not a depth frame
    system.GetInputPort("color_image").FixValue(context, color)
    system.GetInputPort("depth_image").FixValue(context, depth)
    system.GetInputPort("robot_state").FixValue(context, np.concatenate([near_pose, np.zeros(3)]))
    system.GetInputPort("image_time").FixValue(context, [1.5])
    run_update(system, context)
    out = outputs(system, context)
    assert np.all(out["features_valid"] == 1)
    np.testing.assert_allclose(out["depths"], near.Z_true, atol=0.01)
    assert np.all(np.abs(out["depths"] - far.Z_true) > 0.08)


@pytest.mark.parametrize(
    "period, offset, rate, latency",
    [(0.1, 0.0005, 30.0, 0.06), (1 / 15, 0.034333, 30.0, 0.06), (0.07, 0.013, 30.0, 0.0)],
)
def test_frames_read_by_is_the_frames_the_reader_sees(period, offset, rate, latency):
    """Against the reader's updates walked one by one: at each, the frame shown is the newest
    whose delivery (capture + latency) came strictly before it."""
    from drake_dock.systems.rgbd_camera import frames_read_by

    seen = set()
    for n in range(200):
        t = offset + n * period
        k = int(np.floor((t - latency) * rate - 1e-9))
        while (k + 1) / rate + latency < t - 1e-12:
            k += 1
        seen.add(k)
    reads = frames_read_by(period, offset, rate, latency)
    last = int((offset + 199 * period - latency) * rate) - 1
    expect = {k for k in seen if 0 <= k <= last}
    assert {k for k in range(last + 1) if reads(k / rate)} == expect
    assert 0 < len(expect) < last + 1 or period <= 1 / rate
