"""The one builder: the docking diagram from a Scenario, simulated or hardware robot side.

The robot side (:func:`drake_dock.sim_io.add_simulated_robot`, or the hardware I/O when
``scenario.io`` is ``lcm``/``mavlink``) offers :class:`~drake_dock.io_ports.RobotIoPorts`; the
autonomy side (perception, supervisor, scheduler, controller) only ever sees those ports.
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.perception import DepthImageToPointCloud
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from drake_dock.io_ports import RobotIoPorts
from drake_dock.scenario import Scenario
from drake_dock.systems.camera_pose import CameraPose


@dataclass
class ThrustSchedule:
    """A scripted thrust sequence: u_k held from times[k] to times[k + 1] (zero-order hold)."""

    # Switching times [s], increasing, starting at 0.
    times: list[float]
    # Commands, one row of 4 values in [-1, 1] per switching time.
    commands: list[list[float]]

    def trajectory(self) -> PiecewisePolynomial:
        times = np.asarray(self.times, dtype=float)
        commands = np.asarray(self.commands, dtype=float)
        if times.ndim != 1 or commands.shape != (times.size, 4):
            raise ValueError("ThrustSchedule needs one 4-vector command per switching time")
        # ZOH needs a final breakpoint; hold the last command for an extra second.
        t = np.append(times, times[-1] + 1.0)
        u = np.vstack([commands, commands[-1]]).T
        return PiecewisePolynomial.ZeroOrderHold(t, u)


def demo_thrust_schedule() -> ThrustSchedule:
    """A few seconds of scripted thrust that keep the station in view: back up, sway, brake."""
    return ThrustSchedule(
        times=[0.0, 2.0, 3.0, 4.0, 5.0, 7.0],
        commands=[
            [-0.5, -0.5, 0.0, 0.0],
            [0.04, -0.04, 0.3, 0.3],
            [-0.04, 0.04, -0.3, -0.3],
            [0.0, 0.0, 0.0, 0.0],
            [0.5, 0.5, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0],
        ],
    )


@dataclass
class DockingDiagram:
    """The built diagram and the handles the runners need."""

    diagram: Diagram
    scenario: Scenario
    meshcat: Meshcat | None
    # Named subsystems (robot side, perception, control, ...), for contexts and ports.
    systems: dict = field(default_factory=dict)
    # Named loggers of vector signals (VectorLogSink).
    loggers: dict = field(default_factory=dict)
    # The simulated robot handles (None for hardware).
    robot: object | None = None
    # The robot side's ports (hardware: HardwareRobotIoPorts, whose .hardware closes the links).
    ports: RobotIoPorts | None = None

    def close(self) -> None:
        """Stop the worker processes of the pipelined stages (:func:`close_systems`)."""
        close_systems(self.systems)


def close_systems(systems: dict) -> None:
    """Call ``close()`` on the systems that have one (the pipelined stages' worker processes).

    Call it when done with a diagram: a built diagram lives in reference cycles, so garbage
    collection may come late, and a process that runs many episodes would gather idle workers."""
    for system in systems.values():
        close = getattr(system, "close", None)
        if callable(close):
            close()


def add_robot_side(builder: DiagramBuilder, scenario: Scenario, meshcat: Meshcat | None):
    """The robot side for ``scenario.io``; returns (RobotIoPorts, simulated robot or None)."""
    if scenario.io == "sim":
        from drake_dock.sim_io import add_simulated_robot

        robot = add_simulated_robot(builder, scenario)
        if meshcat is not None:
            # 30 poses per second are plenty for a replay; the default 64 Hz cost ~6 % of the loop.
            params = MeshcatVisualizerParams(
                role=Role.kIllustration, prefix="scene", publish_period=1.0 / 30.0
            )
            MeshcatVisualizer.AddToBuilder(builder, robot.scene_graph, meshcat, params)
        return robot.ports, robot
    from drake_dock.hardware.hardware_io import add_hardware_io

    return add_hardware_io(builder, scenario), None


def build_diagram(
    scenario: Scenario,
    *,
    meshcat: Meshcat | None = None,
    thrust_schedule: ThrustSchedule | None = None,
    log_period_s: float = 0.05,
    oracle_station_pose: bool = False,
) -> DockingDiagram:
    """Build the docking diagram of ``scenario``.

    With ``thrust_schedule`` the thrust comes from that scripted sequence (the ``view`` command);
    otherwise from the autonomy side (perception -> supervisor -> scheduler -> MPVS controller).
    """
    builder = DiagramBuilder()
    ports, robot = add_robot_side(builder, scenario, meshcat)
    systems: dict = {}
    loggers: dict = {}

    camera_pose = builder.AddSystem(CameraPose())
    camera_pose.set_name("camera_pose")
    builder.Connect(ports.robot_state, camera_pose.GetInputPort("robot_state"))
    systems["camera_pose"] = camera_pose

    if robot is not None:
        from drake_dock.sim_io import camera_config

        depth_camera = camera_config(scenario.camera).MakeCameras()[1]
        to_cloud = builder.AddSystem(DepthImageToPointCloud(depth_camera.core().intrinsics()))
        to_cloud.set_name("depth_to_point_cloud")
        builder.Connect(ports.depth_image, to_cloud.depth_image_input_port())
        builder.Connect(camera_pose.GetOutputPort("X_WO"), to_cloud.camera_pose_input_port())
        systems["depth_to_point_cloud"] = to_cloud

    if thrust_schedule is not None:
        source = builder.AddSystem(TrajectorySource(thrust_schedule.trajectory()))
        source.set_name("scripted_thrust")
        builder.Connect(source.get_output_port(), ports.thrust_command)
        thrust_port = source.get_output_port()
    else:
        from drake_dock.autonomy import add_autonomy

        thrust_port = add_autonomy(
            builder,
            scenario,
            ports,
            systems,
            loggers,
            meshcat,
            log_period_s=log_period_s,
            oracle_station_pose=oracle_station_pose,
        )

    loggers["robot_state"] = add_vector_log(
        builder, ports.robot_state, log_period_s, "log_robot_state"
    )
    loggers["thrust"] = add_vector_log(builder, thrust_port, log_period_s, "log_thrust")
    diagram = builder.Build()
    diagram.set_name("drake_dock")
    return DockingDiagram(diagram, scenario, meshcat, systems, loggers, robot, ports)


def add_vector_log(builder, port, period_s: float, name: str) -> VectorLogSink:
    """A VectorLogSink named ``name`` sampling the vector output ``port`` every ``period_s``."""
    sink = builder.AddSystem(VectorLogSink(port.size(), period_s))
    sink.set_name(name)
    builder.Connect(port, sink.get_input_port())
    return sink
