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

from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.scenario import Scenario
from drake_dock.sensor_noise import add_depth_noise
from drake_dock.systems.gicp_tracker import add_station_pose_estimator
from drake_dock.systems.point_cloud_preprocessor import PointCloudPreprocessor

POSE = (1.9, 0.25, math.radians(5.0))


def _image(depth):
    image = ImageDepth32F(depth.shape[1], depth.shape[0])
    image.mutable_data[:, :, 0] = depth
    return image


@pytest.fixture(scope="module")
def noisy_depth():
    from drake_dock.rendering import render_frame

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


def _estimator(depth, **gap):
    scenario = Scenario()
    builder = DiagramBuilder()
    frames = builder.AddSystem(_Frames(depth, **gap))
    state = builder.AddSystem(ConstantVectorSource(np.r_[POSE, 0, 0, 0]))
    systems = {}
    estimate, cloud, initializer = add_station_pose_estimator(
        builder, scenario, frames.get_output_port(), state.get_output_port(), systems
    )
    builder.ExportOutput(estimate, "station_pose_estimate")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    return diagram, simulator, initializer, systems


def _errors(estimate: StationPoseEstimate):
    X = estimate.X_WS.GetAsMatrix4()  # truth: the identity (station at the map origin)
    return np.linalg.norm(X[:3, 3]), math.degrees(Rotation.from_matrix(X[:3, :3]).magnitude())


def test_initialises_then_tracks(noisy_depth):
    diagram, simulator, initializer, systems = _estimator(noisy_depth)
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
    assert position < 0.01 and angle < 0.5
    assert estimate.fitness > 0.8
    assert initializer.goicp_runtime_s(context) > 0
    assert set(systems) == {"point_cloud_preprocessor", "goicp_initializer", "gicp_tracker"}


def test_loss_requests_reinitialisation(noisy_depth):
    diagram, simulator, initializer, _ = _estimator(noisy_depth, gap_start=0.6, gap_end=1.3)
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
    assert position < 0.01 and angle < 0.5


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
