"""The perception LeafSystems through their ports: PointCloudPreprocessor, and GoIcpInitializer +
GicpTracker wired by add_station_pose_estimator (initialisation, tracking, loss, re-init)."""

import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource
from pydrake.systems.sensors import ImageDepth32F
from scipy.spatial.transform import Rotation

from drake_dock.config.perception import PreprocessConfig
from drake_dock.config.scenario import CameraParams, Scenario
from drake_dock.diagram.perception import add_station_pose_estimator
from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.sim.sensor_noise import add_depth_noise
from drake_dock.systems.point_cloud_preprocessor import PointCloudPreprocessor

POSE = (1.9, 0.25, math.radians(5.0))


def _image(depth):
    image = ImageDepth32F(depth.shape[1], depth.shape[0])
    image.mutable_data[:, :, 0] = depth
    return image


@pytest.fixture(scope="module")
def noisy_depth():
    from drake_dock.sim.rendering import render_frame

    scenario = Scenario()
    frame = render_frame(scenario, POSE)
    return add_depth_noise(frame.depth, scenario.noise, np.random.default_rng(0))


def test_preprocessor_ports(noisy_depth):
    scenario = Scenario()
    system = PointCloudPreprocessor(scenario.camera.intrinsics(), scenario.perception.preprocess)
    context = system.CreateDefaultContext()
    context.SetTime(2.0)
    system.GetInputPort("robot_state").FixValue(context, np.r_[POSE, 0, 0, 0])
    system.GetInputPort("depth_image").FixValue(context, _image(noisy_depth))
    cloud = system.GetOutputPort("station_cloud").Eval(context)
    assert cloud.valid and cloud.timestamp_s == 2.0
    assert len(cloud.points) == len(cloud.points_W) > 200
    np.testing.assert_allclose(
        cloud.camera_position_W[:2], [1.9 - 0.1 * math.cos(POSE[2]), 0.25 - 0.1 * math.sin(POSE[2])]
    )
    # A broken frame: invalid, no exception.
    system.GetInputPort("depth_image").FixValue(
        context, _image(np.full(noisy_depth.shape, np.nan, np.float32))
    )
    cloud = system.GetOutputPort("station_cloud").Eval(context)
    assert not cloud.valid and cloud.reason


class _Frames(LeafSystem):
    """Depth frames that vanish (no returns) during [gap_start, gap_end)."""

    def __init__(self, depth, gap_start=math.inf, gap_end=math.inf):
        super().__init__()
        self._good = _image(depth)
        self._empty = _image(np.full(depth.shape, np.inf, np.float32))
        self._gap = (gap_start, gap_end)
        self.DeclareAbstractOutputPort(
            "depth_image", lambda: AbstractValue.Make(ImageDepth32F()), self._calc
        )

    def _calc(self, context, output):
        t = context.get_time()
        output.set_value(self._empty if self._gap[0] <= t < self._gap[1] else self._good)


def _estimator(depth, pipelined=True, **gap):
    scenario = Scenario()
    scenario.perception.pipelined = pipelined
    builder = DiagramBuilder()
    frames = builder.AddSystem(_Frames(depth, **gap))
    state = builder.AddSystem(ConstantVectorSource(np.r_[POSE, 0, 0, 0]))
    estimator = add_station_pose_estimator(builder, scenario)
    builder.Connect(frames.get_output_port(), estimator.depth_image)
    builder.Connect(state.get_output_port(), estimator.robot_state)
    builder.ExportOutput(estimator.station_pose_estimate, "station_pose_estimate")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    systems = {
        name: diagram.GetSubsystemByName(name)
        for name in ("point_cloud_preprocessor", "goicp_initializer", "gicp_tracker")
    }
    return diagram, simulator, systems["goicp_initializer"], systems


def _errors(estimate: StationPoseEstimate):
    X = estimate.X_WS.GetAsMatrix4()  # truth: the identity (station at the map origin)
    return np.linalg.norm(X[:3, 3]), math.degrees(Rotation.from_matrix(X[:3, :3]).magnitude())


@pytest.mark.parametrize("pipelined", [True, False])
def test_initialises_then_tracks(noisy_depth, pipelined):
    diagram, simulator, initializer, systems = _estimator(noisy_depth, pipelined)
    context = simulator.get_mutable_context()
    port = diagram.GetOutputPort("station_pose_estimate")
    simulator.Initialize()
    first = port.Eval(context)
    assert not first.valid and first.source == "none"
    simulator.AdvanceTo(0.55)
    estimate = port.Eval(context)
    assert estimate.valid and estimate.source == "gicp" and not estimate.lost
    assert estimate.initialization_id == 1
    position, angle = _errors(estimate)
    # One static frame decides the error: over ten noise seeds 3.8 mm / 0.28 deg median, the
    # worst 0.66 deg (the voxel grid's point order moves GICP's subsample; 0.42 deg before it).
    assert position < 0.01 and angle < 1.0
    assert estimate.fitness > 0.8
    initial = initializer.GetOutputPort("initial_pose").Eval(
        initializer.GetMyContextFromRoot(context)
    )
    assert initial.goicp_runtime() > 0 and initial.rejected_fits == 0
    assert set(systems) == {"point_cloud_preprocessor", "goicp_initializer", "gicp_tracker"}


@pytest.mark.parametrize("pipelined", [True, False])
def test_loss_requests_reinitialisation(noisy_depth, pipelined):
    diagram, simulator, initializer, _ = _estimator(
        noisy_depth, pipelined, gap_start=0.6, gap_end=1.3
    )
    context = simulator.get_mutable_context()
    port = diagram.GetOutputPort("station_pose_estimate")
    simulator.AdvanceTo(0.55)
    assert port.Eval(context).valid
    simulator.AdvanceTo(1.0)  # > max_bad_updates tracking periods without a station cloud
    lost = port.Eval(context)
    assert lost.lost and not lost.valid and "no station cloud" in lost.note
    simulator.AdvanceTo(2.2)  # the frames are back: GO-ICP again, then tracking
    again = port.Eval(context)
    assert again.valid and not again.lost and again.initialization_id == 2
    position, angle = _errors(again)
    assert position < 0.01 and angle < 1.0


class _CloudSequence(LeafSystem):
    """Station cloud k during tracking period k (k = floor(t / 0.1), the last one after)."""

    def __init__(self, clouds):
        super().__init__()
        self._clouds = clouds
        self.DeclareAbstractOutputPort(
            "station_cloud", lambda: AbstractValue.Make(clouds[0]), self._calc
        )

    def _calc(self, context, output):
        k = min(int(context.get_time() / 0.1), len(self._clouds) - 1)
        output.set_value(self._clouds[k])


def _tracked_poses(clouds, initial, pipelined: bool, ticks: int):
    """X_WS of the GicpTracker after each of its updates, fed ``clouds`` and one initial pose."""
    from pydrake.systems.primitives import ConstantValueSource

    from drake_dock.systems.gicp_tracker import GicpTracker

    scenario = Scenario()
    scenario.perception.pipelined = pipelined
    builder = DiagramBuilder()
    source = builder.AddSystem(_CloudSequence(clouds))
    start = builder.AddSystem(ConstantValueSource(AbstractValue.Make(initial)))
    tracker = builder.AddSystem(GicpTracker(scenario.camera.intrinsics(), scenario.perception))
    builder.Connect(source.get_output_port(), tracker.GetInputPort("station_cloud"))
    builder.Connect(start.get_output_port(), tracker.GetInputPort("initial_pose"))
    simulator = Simulator(builder.Build())
    context = tracker.GetMyContextFromRoot(simulator.get_context())
    port = tracker.GetOutputPort("station_pose_estimate")
    poses = []
    for k in range(ticks):
        simulator.AdvanceTo(0.1 * k + 0.002)  # just after update k
        poses.append(port.Eval(context).X_WS.GetAsMatrix4())
    return poses


def test_pipelined_tracker_gives_the_in_process_poses_one_update_later(noisy_depth):
    from pydrake.math import RigidTransform, RotationMatrix

    from drake_dock.perception.preprocess import preprocess_depth
    from drake_dock.systems.point_cloud_preprocessor import X_WO_from_robot_state

    scenario = Scenario()
    K, X_WO = scenario.camera.intrinsics(), X_WO_from_robot_state(np.r_[POSE, 0, 0, 0])
    clouds = []
    for k in range(5):  # the same view, fresh noise each period
        depth = add_depth_noise(noisy_depth, scenario.noise, np.random.default_rng(k))
        clouds.append(preprocess_depth(depth, K, X_WO, scenario.perception.preprocess, 0.1 * k))
    start = RigidTransform(RotationMatrix.MakeZRotation(math.radians(1.5)), [0.02, 0.0, 0.0])
    initial = StationPoseEstimate(X_WS=start, valid=True, initialization_id=1, source="goicp")
    # A tracker from a start 1.5 cm away first, in this process: its visible models would be
    # near enough to reuse, but a tracker starts with none kept (the worker's is a fresh
    # process).
    nearby = RigidTransform(RotationMatrix.MakeZRotation(math.radians(1.0)), [0.035, 0.0, 0.0])
    _tracked_poses(
        clouds,
        StationPoseEstimate(X_WS=nearby, valid=True, initialization_id=1, source="goicp"),
        False,
        3,
    )
    direct = _tracked_poses(clouds, initial, False, 5)
    pipelined = _tracked_poses(clouds, initial, True, 6)
    np.testing.assert_array_equal(pipelined[0], start.GetAsMatrix4())  # nothing applied yet
    assert not np.allclose(direct[1], direct[3])  # each cloud moves the estimate
    for k in range(5):
        np.testing.assert_allclose(pipelined[k + 1], direct[k], rtol=0, atol=1e-12)


def test_bad_perception_config_fails_at_construction():
    import dataclasses

    from drake_dock.config.perception import PerceptionConfig, perception_config_problems
    from drake_dock.systems.gicp_tracker import GicpTracker

    config = PerceptionConfig()
    assert perception_config_problems(config) == []
    config.gicp = dataclasses.replace(config.gicp, backend="nope")
    config.goicp = dataclasses.replace(config.goicp, trim_fraction=1.5)
    problems = perception_config_problems(config)
    assert any("gicp.backend" in p for p in problems)
    assert any("trim_fraction" in p for p in problems)
    with pytest.raises(ValueError, match="gicp.backend"):
        GicpTracker(Scenario().camera.intrinsics(), config)


class _NoisyFrames(LeafSystem):
    """Depth frame k (fresh noise on ``depth``) during tracking period k."""

    def __init__(self, frames):
        super().__init__()
        self._images = [_image(frame) for frame in frames]
        self.DeclareAbstractOutputPort(
            "depth_image", lambda: AbstractValue.Make(ImageDepth32F()), self._calc
        )

    def _calc(self, context, output):
        k = min(int(context.get_time() / 0.1), len(self._images) - 1)
        output.set_value(self._images[k])


def test_pipelined_preprocessor_gives_each_cloud_one_period_later(noisy_depth):
    from drake_dock.systems.pipelined_preprocessor import PipelinedPointCloudPreprocessor
    from drake_dock.systems.point_cloud_preprocessor import preprocess_frame

    scenario = Scenario()
    K, config, x6 = (
        scenario.camera.intrinsics(),
        scenario.perception.preprocess,
        np.r_[POSE, 0, 0, 0],
    )
    frames = [
        add_depth_noise(noisy_depth, scenario.noise, np.random.default_rng(k)) for k in range(4)
    ]
    height, width = noisy_depth.shape
    builder = DiagramBuilder()
    source = builder.AddSystem(_NoisyFrames(frames))
    state = builder.AddSystem(ConstantVectorSource(x6))
    system = builder.AddSystem(
        PipelinedPointCloudPreprocessor(K, width, height, config, 0, 0.1, 0.0005)
    )
    builder.Connect(source.get_output_port(), system.GetInputPort("depth_image"))
    builder.Connect(state.get_output_port(), system.GetInputPort("robot_state"))
    simulator = Simulator(builder.Build())
    context = system.GetMyContextFromRoot(simulator.get_context())
    port = system.GetOutputPort("station_cloud")
    simulator.Initialize()
    assert not port.Eval(context).valid  # no frame yet
    # Update 0 waits for its own frame; update 1 still shows it; update k >= 2 shows frame k - 1.
    for k, frame_index in enumerate([0, 0, 1, 2]):
        simulator.AdvanceTo(0.1 * k + 0.001)
        cloud = port.Eval(context)
        expected = preprocess_frame(
            frames[frame_index], x6, 0.1 * frame_index + 0.0005, K=K, config=config, seed=0
        )
        assert cloud.valid and cloud.timestamp_s == pytest.approx(expected.timestamp_s)
        np.testing.assert_array_equal(cloud.points_W, expected.points_W)
        np.testing.assert_array_equal(cloud.tracking_points_W, expected.tracking_points_W)
    system.close()


def test_pipelined_preprocessor_reports_a_wrong_size_frame():
    from drake_dock.systems.pipelined_preprocessor import PipelinedPointCloudPreprocessor

    scenario = Scenario()
    system = PipelinedPointCloudPreprocessor(
        scenario.camera.intrinsics(), 64, 48, scenario.perception.preprocess, 0, 0.1, 0.0005
    )
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    system.GetInputPort("depth_image").FixValue(context, _image(np.ones((24, 32), np.float32)))
    system.GetInputPort("robot_state").FixValue(context, np.r_[POSE, 0, 0, 0])
    simulator.AdvanceTo(0.001)
    cloud = system.GetOutputPort("station_cloud").Eval(context)
    assert not cloud.valid and "expected (48, 64, 1)" in cloud.reason
    system.close()


def test_a_bug_in_the_preprocessing_is_an_exception_not_an_invalid_cloud(monkeypatch):
    """A wrong frame is an invalid cloud with its reason; an exception inside the pipeline is a
    bug, and it must reach the simulator (an episode crash with its traceback), not hide as
    "no station" until the time limit."""
    import drake_dock.perception.preprocess as preprocess

    system = PointCloudPreprocessor(CameraParams().intrinsics(), PreprocessConfig(), 0)
    context = system.CreateDefaultContext()
    system.GetInputPort("robot_state").FixValue(context, np.r_[POSE, 0, 0, 0])
    system.GetInputPort("depth_image").FixValue(context, ImageDepth32F(4, 3, 1.0))
    wrong = system.GetOutputPort("station_cloud").Eval(context)
    assert not wrong.valid and wrong.reason

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(preprocess, "preprocess_points", broken)
    context = system.CreateDefaultContext()
    system.GetInputPort("robot_state").FixValue(context, np.r_[POSE, 0, 0, 0])
    system.GetInputPort("depth_image").FixValue(context, ImageDepth32F(64, 48, 1.5))
    with pytest.raises(ZeroDivisionError):
        system.GetOutputPort("station_cloud").Eval(context)
