"""The autonomy side: perception -> blob features -> supervisor -> weight scheduler -> MPVS
controller, one sub-diagram whose inputs are the robot-side outputs of
:mod:`drake_dock.diagram.ports`, so the same diagram flies the simulated and the real robot."""

from pydrake.systems.framework import Diagram, DiagramBuilder

from drake_dock.config.scenario import Scenario, resolved_recovery
from drake_dock.diagram.perception import add_station_pose_estimator, preprocessor_schedule
from drake_dock.diagram.ports import OPTIONAL_ROBOT_OUTPUTS, ROBOT_OUTPUTS
from drake_dock.sim.world import episode_world
from drake_dock.systems.blind_brake import BlindBrake
from drake_dock.systems.blob_detector import BlobDetector
from drake_dock.systems.docking_supervisor import DockingSupervisor
from drake_dock.systems.hybrid_weight_scheduler import HybridWeightScheduler
from drake_dock.systems.mpvs_controller import make_controller
from drake_dock.systems.oracle_station_pose import OracleStationPose
from drake_dock.systems.pose_estimate_vector import PoseEstimateVector
from drake_dock.systems.proximity_guard import ProximityGuard
from drake_dock.systems.rgbd_camera import frames_read_by
from drake_dock.systems.state_at_frame_time import StateAtFrameTime
from drake_dock.systems.thruster_monitor import ThrusterMonitor

# The autonomy side's outputs, by the system that computes them.
EXPORTED_OUTPUTS = {
    "blind_brake": ("thrust_command", "blind_brake"),
    "controller": (
        "predicted_trajectory",
        "solve_time_ms",
        "solver_status",
        "features_time",
    ),
    "supervisor": ("phase", "abort_reason", "reference", "attempt"),
    "scheduler": ("weights", "lyapunov"),
    "blob_detector": ("features_px", "features_valid", "depths", "color_window"),
    "pose_estimate_vector": ("pose_estimate",),
    "thruster_monitor": ("thruster_fault",),
}


def pipeline_depth_frames(scenario: Scenario, oracle_station_pose: bool = False):
    """Which depth frames the pipelined point-cloud preprocessor reads, as a function of their
    capture time (:func:`~drake_dock.systems.rgbd_camera.frames_read_by`); None when it is not
    pipelined or there is none (``oracle_station_pose``): then it reads when its cloud is."""
    schedule = None if oracle_station_pose else preprocessor_schedule(scenario)
    if schedule is None:
        return None
    return frames_read_by(*schedule, scenario.camera.rate_hz, scenario.camera.latency_s)


def camera_frames_read(scenario: Scenario, oracle_station_pose: bool = False) -> dict:
    """{"color": ..., "depth": ...}: which simulated camera frames the autonomy reads, each a
    function of the capture time [s]: colour the blob detector's (every update), depth the
    pipelined preprocessor's, else the blob detector's (it then reads depth at every update).
    A recorder that takes these frames costs the camera no extra drawing."""
    camera = scenario.camera
    color = frames_read_by(
        scenario.blobs.period_s, scenario.blobs.offset_s, camera.rate_hz, camera.latency_s
    )
    depth = pipeline_depth_frames(scenario, oracle_station_pose)
    return {"color": color, "depth": color if depth is None else depth}


class Autonomy(Diagram):
    """The docking autonomy of the thesis (chapter 5) as one sub-diagram.

    .. pydrake_system::

        name: Autonomy
        input_ports:
        - robot_state (6)
        - color_image (ImageRgba8U)
        - depth_image (ImageDepth32F)
        - frame_time (1)
        - data_age (2)
        - color_image_window (ImageRgba8U, optional: the colour image within color_window)
        output_ports:
        - thrust_command (4)
        - color_window (4: the blob detector's next search window, for a camera that draws it)
        - phase, abort_reason, reference, attempt (supervisor); weights, lyapunov (scheduler)
        - features_px, features_valid, depths (blob detector)
        - station_pose_estimate (StationPoseEstimate), pose_estimate (4), station_cloud
        - predicted_trajectory, solve_time_ms, solver_status, features_time (controller)

    ``oracle_station_pose`` replaces the point-cloud pipeline by the true station pose (control
    ablations only; never the default); then there is no station_cloud output. ``realtime``
    (hardware runs): the pipelined perception stages never wait for their worker processes.
    """

    def __init__(
        self, scenario: Scenario, *, oracle_station_pose: bool = False, realtime: bool = False
    ):
        super().__init__()
        builder = DiagramBuilder()
        K = scenario.camera.intrinsics()
        # Each exported input feeds these systems' inputs of the same name.
        consumers: dict[str, list] = {name: [] for name in ROBOT_OUTPUTS | OPTIONAL_ROBOT_OUTPUTS}

        # The frames' consumers pair them with the state at their capture time.
        at_frame = builder.AddNamedSystem("state_at_frame_time", StateAtFrameTime())
        for name in ("robot_state", "data_age"):
            consumers[name].append(at_frame.GetInputPort(name))
        frame_state = at_frame.GetOutputPort("state_at_frame")
        # Station pose: GO-ICP + GICP on the depth image (5.1)-(5.2), or the oracle.
        estimate, registrations, cloud = _add_station_pose(
            builder, scenario, oracle_station_pose, realtime, consumers, frame_state
        )
        # The four blob fiducials in the colour image (thesis 6.2.2), gated by the estimate.
        camera = scenario.camera
        # In simulation the detector reads the depth of the frames the point-cloud pipeline
        # draws anyway (every third of its own at 15 Hz; 10 instead of 20 depth frames a second,
        # ~9 ms each with the stereo model), and keeps each fiducial's depth in between.
        depth_frames = None
        if not realtime:
            depth_frames = pipeline_depth_frames(scenario, oracle_station_pose)
        blobs = builder.AddNamedSystem(
            "blob_detector",
            BlobDetector(
                K,
                scenario.blobs,
                image_size=(camera.width, camera.height),
                depth_frames=depth_frames,
            ),
        )
        builder.Connect(estimate, blobs.GetInputPort("station_pose_estimate"))
        builder.Connect(frame_state, blobs.GetInputPort("robot_state"))
        for name in ("color_image", "depth_image", "color_image_window"):
            consumers[name].append(blobs.GetInputPort(name))
        consumers["frame_time"].append(blobs.GetInputPort("image_time"))
        # Supervisor (phases, references, aborts), weights (5.15)-(5.17), MPVS (5.18)-(5.19).
        _add_control(builder, scenario, estimate, blobs, consumers)
        if cloud is not None:  # closing on what the camera saw of the station: BRAKE
            guard = builder.AddNamedSystem(
                "proximity_guard", ProximityGuard(scenario.vehicle, scenario.control.period_s)
            )
            builder.Connect(cloud, guard.GetInputPort("station_cloud"))
            consumers["robot_state"].append(guard.GetInputPort("robot_state"))
            supervisor = builder.GetSubsystemByName("supervisor")
            builder.Connect(guard.GetOutputPort("proximity"), supervisor.GetInputPort("proximity"))
        if registrations is not None:  # GO-ICP's registrations pace SEARCH's stop-and-look
            supervisor = builder.GetSubsystemByName("supervisor")
            builder.Connect(registrations, supervisor.GetInputPort("initial_pose"))

        # The robot-side outputs are this side's inputs; its results its outputs.
        for name, ports in consumers.items():
            builder.ExportInput(ports[0], name)
            for port in ports[1:]:
                builder.ConnectInput(name, port)
        for system_name, names in EXPORTED_OUTPUTS.items():
            if not builder.HasSubsystemNamed(system_name):
                continue  # (the thruster monitor can be off)
            system = builder.GetSubsystemByName(system_name)
            for name in names:
                builder.ExportOutput(system.GetOutputPort(name), name)
        builder.BuildInto(self)
        self.set_name("autonomy")


def _add_station_pose(builder, scenario, oracle: bool, realtime: bool, consumers, frame_state):
    """The station-pose estimate port (GO-ICP + GICP, or the oracle), GO-ICP's registration port
    and the station cloud port (both None for the oracle); adds the pose vector and, with
    perception, the exported station cloud (made with ``frame_state``, the robot state at the
    depth frame's capture)."""
    registrations = cloud = None
    if oracle:
        system = OracleStationPose(scenario.station_pose.pose_W())
        estimate = builder.AddNamedSystem("oracle_station_pose", system).get_output_port()
    else:
        estimator = add_station_pose_estimator(builder, scenario, realtime=realtime)
        consumers["depth_image"].append(estimator.depth_image)
        builder.Connect(frame_state, estimator.robot_state)
        estimate = estimator.station_pose_estimate
        builder.ExportOutput(estimator.station_cloud, "station_cloud")
        registrations, cloud = estimator.initial_pose, estimator.station_cloud
    builder.ExportOutput(estimate, "station_pose_estimate")
    pose_vector = builder.AddNamedSystem("pose_estimate_vector", PoseEstimateVector())
    builder.Connect(estimate, pose_vector.GetInputPort("station_pose_estimate"))
    return estimate, registrations, cloud


def _add_control(builder, scenario, estimate, blobs, consumers) -> None:
    """Supervisor, weight scheduler and controller, wired to each other, the estimate and the
    fiducials."""
    K, control = scenario.camera.intrinsics(), scenario.control
    supervisor = builder.AddNamedSystem(
        "supervisor",
        DockingSupervisor(control.supervisor, scenario.docking, resolved_recovery(scenario)),
    )
    scheduler = builder.AddNamedSystem(
        "scheduler", HybridWeightScheduler(scenario.weighting, K, control.period_s)
    )
    # In simulation a solve's runtime comes from counted work, never from the wall clock.
    simulated = scenario.io == "sim"
    compute = scenario.compute if simulated else None
    faults = episode_world(scenario).faults  # solver_stall applies to the controller's solves
    controller = builder.AddNamedSystem(
        "controller", make_controller(control, scenario.vehicle, K, compute, simulated, faults)
    )
    for system in (supervisor, scheduler, controller):
        builder.Connect(estimate, system.GetInputPort("station_pose_estimate"))
        builder.Connect(
            blobs.GetOutputPort("features_valid"), system.GetInputPort("features_valid")
        )
        consumers["robot_state"].append(system.GetInputPort("robot_state"))
    for system in (scheduler, controller):
        for name in ("features_px", "depths"):
            builder.Connect(blobs.GetOutputPort(name), system.GetInputPort(name))
        for name in ("phase", "reference"):
            builder.Connect(supervisor.GetOutputPort(name), system.GetInputPort(name))
    for name in ("solver_failures", "fov_slack"):
        builder.Connect(controller.GetOutputPort(name), supervisor.GetInputPort(name))
    builder.Connect(
        controller.GetOutputPort("predicted_twist"), scheduler.GetInputPort("predicted_twist")
    )
    builder.Connect(scheduler.GetOutputPort("weights"), controller.GetInputPort("weights"))
    builder.Connect(blobs.GetOutputPort("timestamp"), controller.GetInputPort("features_time"))
    consumers["data_age"].append(supervisor.GetInputPort("data_age"))
    # After the stale-odometry abort: one bounded brake on the dead-reckoned momentum.
    brake = builder.AddNamedSystem(
        "blind_brake", BlindBrake(scenario.vehicle, scenario.recovery.blind_brake_max_s)
    )
    builder.Connect(
        controller.GetOutputPort("thrust_command"), brake.GetInputPort("thrust_command")
    )
    consumers["robot_state"].append(brake.GetInputPort("robot_state"))
    consumers["data_age"].append(brake.GetInputPort("data_age"))
    for name in ("phase", "abort_reason"):
        builder.Connect(supervisor.GetOutputPort(name), brake.GetInputPort(name))
    # A stuck thruster, from the odometry against the command in effect: the controller flies
    # around it, the supervisor decides whether the run goes on.
    if control.thruster_monitor.enabled:
        monitor = builder.AddNamedSystem(
            "thruster_monitor", ThrusterMonitor(scenario.vehicle, control.thruster_monitor)
        )
        consumers["robot_state"].append(monitor.GetInputPort("robot_state"))
        builder.Connect(
            controller.GetOutputPort("thrust_command"), monitor.GetInputPort("thrust_command")
        )
        builder.Connect(estimate, monitor.GetInputPort("station_pose_estimate"))
        for system in (controller, supervisor):
            builder.Connect(
                monitor.GetOutputPort("thruster_fault"), system.GetInputPort("thruster_fault")
            )
