"""The station-pose estimator of the autonomy side: point-cloud preprocessing (5.1) -> GO-ICP
initialisation with verification (5.2.1) <-> GICP tracking (5.2.2)."""

from dataclasses import dataclass

from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort

from drake_dock.config.scenario import Scenario, perception_config
from drake_dock.perception.gicp import station_registration_cloud
from drake_dock.sim.faults import of_kind
from drake_dock.sim.world import episode_world
from drake_dock.systems.estimate_offset import EstimateOffset
from drake_dock.systems.gicp_tracker import GicpTracker
from drake_dock.systems.goicp_initializer import GoIcpInitializer
from drake_dock.systems.pipelined_preprocessor import PipelinedPointCloudPreprocessor
from drake_dock.systems.point_cloud_preprocessor import PointCloudPreprocessor


@dataclass
class StationPoseEstimator:
    """The estimator's ports inside the builder it was added to."""

    # Inputs to connect: the depth image (ImageDepth32F) and the robot state (6).
    depth_image: InputPort
    robot_state: InputPort
    # The StationPoseEstimate, the preprocessed StationCloud, and GO-ICP's latest registration
    # (a StationPoseEstimate; its ``registrations`` counts them).
    station_pose_estimate: OutputPort
    station_cloud: OutputPort
    initial_pose: OutputPort


def preprocessor_schedule(scenario: Scenario) -> tuple[float, float] | None:
    """(period, offset) [s] of the updates at which the pipelined preprocessor reads the depth
    image; None when it is not pipelined (it then computes when its cloud is read)."""
    config = perception_config(scenario)
    if not config.pipelined:
        return None
    return config.tracking_period_s, 0.5 * config.update_offset_s


def add_station_pose_estimator(
    builder: DiagramBuilder, scenario: Scenario, *, realtime: bool = False
) -> StationPoseEstimator:
    """Add the preprocessor (pipelined in a worker process with ``perception.pipelined``),
    ``goicp_initializer`` and ``gicp_tracker`` to ``builder``. ``realtime`` (hardware runs,
    paced to the wall clock): the pipelined stages never make an update wait for their worker
    processes."""
    config = perception_config(scenario)
    camera = scenario.camera
    K = camera.intrinsics()
    # Depth image -> the station's cloud in the map frame (floor and walls removed).
    schedule = preprocessor_schedule(scenario)
    if schedule is not None:
        preprocessor = PipelinedPointCloudPreprocessor(
            K,
            camera.width,
            camera.height,
            config.preprocess,
            scenario.seed,
            *schedule,
            realtime=realtime,
        )
    else:
        preprocessor = PointCloudPreprocessor(K, config.preprocess, scenario.seed)
    preprocessor = builder.AddNamedSystem("point_cloud_preprocessor", preprocessor)
    cloud = preprocessor.GetOutputPort("station_cloud")

    # GO-ICP when there is no verified pose or tracking was lost; GICP tracks from it.
    model = station_registration_cloud(config.goicp_model_spacing_m)[0]
    compute = None if realtime else scenario.compute  # in simulation, results take time
    flips = of_kind(episode_world(scenario).faults, "goicp_flip")
    initializer = builder.AddNamedSystem(
        "goicp_initializer",
        GoIcpInitializer(
            model,
            config,
            realtime=realtime,
            compute=compute,
            flip_after_s=min((f.start_s for f in flips), default=None),
        ),
    )
    tracker = builder.AddNamedSystem("gicp_tracker", GicpTracker(K, config, realtime=realtime))
    builder.Connect(cloud, initializer.GetInputPort("station_cloud"))
    builder.Connect(cloud, tracker.GetInputPort("station_cloud"))
    builder.Connect(initializer.GetOutputPort("initial_pose"), tracker.GetInputPort("initial_pose"))
    estimate = tracker.GetOutputPort("station_pose_estimate")
    builder.Connect(estimate, initializer.GetInputPort("tracking_status"))
    offsets = of_kind(episode_world(scenario).faults, "estimate_offset")
    if offsets:  # a wrong estimate that passes every check, for the estimate's consumers
        offset = builder.AddNamedSystem("estimate_offset", EstimateOffset(offsets))
        builder.Connect(estimate, offset.GetInputPort("station_pose_estimate"))
        estimate = offset.GetOutputPort("station_pose_estimate")
    return StationPoseEstimator(
        depth_image=preprocessor.GetInputPort("depth_image"),
        robot_state=preprocessor.GetInputPort("robot_state"),
        station_pose_estimate=estimate,
        station_cloud=cloud,
        initial_pose=initializer.GetOutputPort("initial_pose"),
    )
