"""The colour window: the simulated camera draws only the window the blob detector searches
first (camera.color_window), with the whole frame's pixels and noise there, and the detector
reads the whole frame only when that window does not give all four fiducials."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import ImageRgba8U

from drake_dock.config.scenario import CameraParams, NoiseConfig, PlanarPose, Scenario
from drake_dock.diagram.ports import connect_by_name
from drake_dock.perception import blobs
from drake_dock.perception.synthetic_fiducials import render_synthetic
from drake_dock.sim.rendering import WINDOW_BLOCK_PX, WINDOW_GUARD_PX, RgbdRenderer
from drake_dock.sim.sensor_noise import add_color_noise, rounded_gaussian_table
from drake_dock.station import geometry as sg
from drake_dock.systems.blob_detector import BlobDetector
from drake_dock.systems.rgbd_camera import SampledRgbdCamera
from drake_dock.vehicle import frames

MASK64 = (1 << 64) - 1


def splitmix64(seed: int, i: int) -> int:
    """The i-th (1-based) output of SplitMix64 from ``seed`` (Steele et al. 2014), in Python."""
    z = (seed + i * 0x9E3779B97F4A7C15) & MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    return z ^ (z >> 31)


def test_colour_noise_of_a_pixel_is_its_own_in_any_window():
    config = NoiseConfig(pixel_sigma=2.0)
    image = np.random.default_rng(1).integers(0, 256, (24, 32, 4), dtype=np.uint8)
    whole = add_color_noise(image, config, np.random.default_rng(7))
    window = (5, 3, 20, 17)
    part = add_color_noise(image, config, np.random.default_rng(7), window)
    np.testing.assert_array_equal(part[3:17, 5:20], whole[3:17, 5:20])
    outside = np.ones(image.shape[:2], bool)
    outside[3:17, 5:20] = False
    np.testing.assert_array_equal(part[outside], image[outside])
    # Pixel (row 10, column 12), channel 1, from an independent SplitMix64.
    seed = int(np.random.default_rng(7).integers(0, 2**63 - 1))
    z = splitmix64(seed, 10 * 32 + 12 + 1)
    table = rounded_gaussian_table(2.0)
    expected = np.clip(int(image[10, 12, 1]) + int(table[(z >> 16) & 0xFFFF]), 0, 255)
    assert whole[10, 12, 1] == expected
    np.testing.assert_array_equal(whole[..., 3], image[..., 3])


def _scenario():
    scenario = Scenario()
    scenario.camera = CameraParams().scaled(0.5)  # 320 x 240, VTK
    return scenario


@pytest.mark.parametrize("window", [(120, 90, 200, 150), (10, 10, 60, 50), (250, 200, 320, 240)])
def test_a_window_render_draws_the_whole_frames_pixels_there(window):
    renderer = RgbdRenderer(_scenario())
    pose = (1.3, 0.05, np.radians(3.0))
    whole = renderer.color_rgba(*pose).copy()
    image, drawn = renderer.color_rgba_window(*pose, window)
    x0, y0, x1, y1 = drawn
    camera = renderer.camera
    # The window, grown to blocks and to hold the principal point, within the image.
    guard = WINDOW_GUARD_PX
    assert x0 <= max(window[0] - guard, 0) and y0 <= max(window[1] - guard, 0)
    assert x1 >= min(window[2] + guard, camera.width) and y1 >= min(window[3] + guard, 240)
    assert x0 < camera.cx < x1 and y0 < camera.cy < y1
    assert x0 % WINDOW_BLOCK_PX == 0 and y0 % WINDOW_BLOCK_PX == 0
    assert x1 in (camera.width, *range(0, camera.width, WINDOW_BLOCK_PX))
    # The pixels of the window asked for; VTK's anti-aliasing changes those next to the drawn
    # window's border, which the guard keeps outside it.
    a0, b0, a1, b1 = window
    differs = np.any(image[b0:b1, a0:a1] != whole[b0:b1, a0:a1], axis=2)
    assert differs.mean() < 1e-3  # a rounding pixel at an edge, at most
    outside = image.copy()
    outside[y0:y1, x0:x1] = 0
    assert not outside.any()


class WindowRecordingRenderer:
    """Pixels that encode their column, row and the pose; records every call."""

    W, H = 64, 48

    def __init__(self):
        self.calls = []

    def _pixels(self, x):
        rows, cols = np.mgrid[0 : self.H, 0 : self.W]
        image = np.zeros((self.H, self.W, 4), np.uint8)
        image[..., 0], image[..., 1], image[..., 2] = cols, rows, int(100 * x) % 256
        image[..., 3] = 255
        return image

    def color_rgba(self, x, y, yaw):
        self.calls.append(("color", None))
        return self._pixels(x)

    def color_rgba_window(self, x, y, yaw, window):
        self.calls.append(("window", tuple(window)))
        image = np.zeros((self.H, self.W, 4), np.uint8)
        x0, y0, x1, y1 = window
        image[y0:y1, x0:x1] = self._pixels(x)[y0:y1, x0:x1]
        return image, tuple(window)

    def depth(self, x, y, yaw):
        return np.ones((self.H, self.W, 1), np.float32)


def test_the_camera_draws_the_window_it_is_asked_for_with_the_frames_noise():
    renderer = WindowRecordingRenderer()
    noise = NoiseConfig(pixel_sigma=3.0)
    camera = SampledRgbdCamera(renderer.W, renderer.H, 30.0, noise, 4, renderer)
    context = camera.CreateDefaultContext()
    camera.GetInputPort("robot_state").FixValue(context, [0.7, 0, 0, 0, 0, 0])
    camera.ExecuteInitializationEvents(context)
    window = (8, 4, 40, 30)
    camera.GetInputPort("color_window").FixValue(context, window)
    part = camera.GetOutputPort("color_image_window").Eval(context).data.copy()
    assert renderer.calls == [("window", window)]
    whole = camera.GetOutputPort("color_image").Eval(context).data
    np.testing.assert_array_equal(part[4:30, 8:40], whole[4:30, 8:40])
    assert not part[:4].any() and not part[30:].any()
    # No window (x1 <= x0): the whole frame, drawn once for both outputs.
    camera.GetInputPort("color_window").FixValue(context, np.zeros(4))
    np.testing.assert_array_equal(
        camera.GetOutputPort("color_image_window").Eval(context).data, whole
    )
    assert [call[0] for call in renderer.calls] == ["window", "color"]
    # A window of a frame already drawn whole is taken from it: no render.
    camera.GetInputPort("color_window").FixValue(context, window)
    np.testing.assert_array_equal(
        camera.GetOutputPort("color_image_window").Eval(context).data, whole
    )
    assert [call[0] for call in renderer.calls] == ["window", "color"]


CAMERA = CameraParams().scaled(0.5)
K = CAMERA.intrinsics()
X_WS = frames.pose_from_planar(0.2, -0.1, 0.3)


def _frame_and_pose(distance=1.0):
    p_W = X_WS.multiply([distance, 0.02, 0.0])
    pose = np.array([p_W[0], p_W[1], 0.3 + 0.03])
    return render_synthetic(pose, X_WS, K, CAMERA.width, CAMERA.height), pose


def _rgba(rgb):
    image = ImageRgba8U(rgb.shape[1], rgb.shape[0])
    image.mutable_data[..., :3] = rgb
    image.mutable_data[..., 3] = 255
    return image


def _detector_context(color_rgb, window_rgb, pose, depth):
    from pydrake.systems.sensors import ImageDepth32F

    system = BlobDetector(K, image_size=(CAMERA.width, CAMERA.height))
    context = system.CreateDefaultContext()
    system.GetInputPort("color_image").FixValue(context, _rgba(color_rgb))
    if window_rgb is not None:
        system.GetInputPort("color_image_window").FixValue(context, _rgba(window_rgb))
    image = ImageDepth32F(CAMERA.width, CAMERA.height)
    image.mutable_data[..., 0] = depth
    system.GetInputPort("depth_image").FixValue(context, image)
    system.GetInputPort("robot_state").FixValue(context, np.concatenate([pose, np.zeros(3)]))
    return system, context


def _update(system, context):
    state = context.get_discrete_state().Clone()
    system.CalcForcedDiscreteVariableUpdate(context, state)
    context.SetDiscreteState(state)
    return system.GetOutputPort("features_px").Eval(context).copy(), system.GetOutputPort(
        "features_valid"
    ).Eval(context).copy()


def test_the_detector_asks_for_its_search_window_and_reads_the_whole_frame_only_without_it():
    frame, pose = _frame_and_pose()
    black = np.zeros_like(frame.color)
    # First update: no detection, no estimate, so no window (zeros): the whole frame is read.
    system, context = _detector_context(frame.color, None, pose, frame.depth)
    assert not system.GetOutputPort("color_window").Eval(context).any()
    s_whole, valid = _update(system, context)
    assert np.all(valid == 1)
    # All four found: the next window is the one blobs.roi_window draws around them.
    window = system.GetOutputPort("color_window").Eval(context)
    expected = blobs.roi_window(s_whole.reshape(-1, 2), frame.color.shape, system.config)
    np.testing.assert_array_equal(window, expected)
    # The window image alone is enough: a black whole frame is never needed.
    x0, y0, x1, y1 = (int(v) for v in window)
    windowed = black.copy()
    windowed[y0:y1, x0:x1] = frame.color[y0:y1, x0:x1]
    system.GetInputPort("color_image").FixValue(context, _rgba(black))
    system.GetInputPort("color_image_window").FixValue(context, _rgba(windowed))
    s_window, valid = _update(system, context)
    assert np.all(valid == 1)
    np.testing.assert_allclose(s_window, s_whole, atol=1e-9)
    # A window without the fiducials: the whole frame is searched.
    system.GetInputPort("color_image").FixValue(context, _rgba(frame.color))
    system.GetInputPort("color_image_window").FixValue(context, _rgba(black))
    s_fallback, valid = _update(system, context)
    assert np.all(valid == 1)
    np.testing.assert_allclose(s_fallback, s_whole, atol=1e-9)


def test_without_the_image_size_there_is_no_window():
    frame, pose = _frame_and_pose()
    system = BlobDetector(K)
    context = system.CreateDefaultContext()
    system.GetInputPort("robot_state").FixValue(context, np.concatenate([pose, np.zeros(3)]))
    assert not system.GetOutputPort("color_window").Eval(context).any()


@pytest.mark.parametrize("color_window", [True, False])
def test_the_simulated_robot_and_the_detector_find_the_same_features_with_or_without_it(
    color_window,
):
    """Wired by port name as the builder does; the features against the true projection."""
    from drake_dock.diagram.sim_robot import SimulatedRobot
    from drake_dock.perception import features

    scenario = _scenario()
    scenario.camera.color_window = color_window
    x_face = sg.fiducial_centres_S()[0, 0]
    scenario.robot_initial_pose = PlanarPose(x=x_face + 1.0, y=0.03, yaw_deg=4.0)
    builder = DiagramBuilder()
    robot = builder.AddSystem(SimulatedRobot(scenario))
    camera = scenario.camera
    K_half = camera.intrinsics()
    detector = builder.AddSystem(
        BlobDetector(K_half, scenario.blobs, image_size=(camera.width, camera.height))
    )
    connected = connect_by_name(builder, robot, detector) + connect_by_name(
        builder, detector, robot
    )
    assert ("color_window" in connected) == color_window
    builder.ExportInput(robot.GetInputPort("thrust_command"), "thrust_command")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.GetInputPort("thrust_command").FixValue(context, np.zeros(4))
    simulator.AdvanceTo(0.5)  # several updates: the window is in use after the first
    det_context = detector.GetMyContextFromRoot(context)
    assert detector.GetOutputPort("color_window").Eval(det_context).any()
    pose = scenario.robot_initial_pose
    s_true, _ = features.project_fiducials(
        pose.xy_yaw(), frames.pose_from_planar(0.0, 0.0, 0.0), K_half
    )
    assert np.all(detector.GetOutputPort("features_valid").Eval(det_context) == 1)
    s = detector.GetOutputPort("features_px").Eval(det_context).reshape(-1, 2)
    np.testing.assert_allclose(s, s_true, atol=0.6)
