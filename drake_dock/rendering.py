"""Stand-alone RGB-D rendering of the lab and station from a robot pose (noise-free).

Used by evaluations, benchmarks, the emulator and tests that need camera frames without running
the closed loop. The scene is the simulated robot side (same models, camera and lights as the
diagram), built once per (camera, station pose) and reused.
"""

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder

from drake_dock.scenario import CameraParams, PlanarPose, Scenario


@dataclass
class RenderedFrame:
    """One RGB-D frame and where it was taken."""

    # Colour image (H, W, 3) uint8 RGB.
    color: np.ndarray
    # Depth image (H, W) float32 [m]; +inf beyond range, 0 too close.
    depth: np.ndarray
    # Pose of the optical frame O in the map W.
    X_WO: RigidTransform
    # Intrinsics (2.4).
    K: np.ndarray


class RgbdRenderer:
    """Renders frames of one scene (station pose and camera fixed) from any robot pose."""

    def __init__(self, scenario: Scenario):
        from drake_dock.sim_io import add_simulated_robot

        builder = DiagramBuilder()
        self._robot = add_simulated_robot(builder, scenario)
        builder.ExportInput(self._robot.ports.thrust_command, "thrust_command")
        self._diagram = builder.Build()
        self._context = self._diagram.CreateDefaultContext()
        self._diagram.get_input_port(0).FixValue(self._context, np.zeros(4))
        self._plant_context = self._robot.plant.GetMyMutableContextFromRoot(self._context)
        self._sensor_context = self._robot.sensor.GetMyContextFromRoot(self._context)
        self._K = scenario.camera.intrinsics()

    def render(self, x: float, y: float, yaw: float) -> RenderedFrame:
        from drake_dock.perception.features import X_WO_from_robot_pose
        from drake_dock.sim_io import set_robot_pose

        set_robot_pose(self._robot, self._plant_context, x, y, yaw)
        sensor = self._robot.sensor
        color = sensor.color_image_output_port().Eval(self._sensor_context).data[..., :3].copy()
        depth = sensor.depth_image_32F_output_port().Eval(self._sensor_context).data[..., 0].copy()
        return RenderedFrame(
            color=color, depth=depth, X_WO=X_WO_from_robot_pose((x, y, yaw)), K=self._K.copy()
        )


@lru_cache(maxsize=4)
def _cached_renderer(camera: tuple, station: tuple) -> RgbdRenderer:
    scenario = Scenario()
    scenario.camera = CameraParams(*camera)
    scenario.station_pose = PlanarPose(*station)
    return RgbdRenderer(scenario)


def render_frame(
    scenario: Scenario, robot_pose_xy_yaw, camera: CameraParams | None = None
) -> RenderedFrame:
    """Noise-free RGB-D frame from the robot pose (x [m], y [m], yaw [rad]) in ``scenario``'s lab.

    ``camera`` overrides the scenario's camera (e.g. a lower resolution for tests).
    """
    import dataclasses

    cam = camera or scenario.camera
    key_cam = tuple(getattr(cam, f.name) for f in dataclasses.fields(cam))
    s = scenario.station_pose
    renderer = _cached_renderer(key_cam, (s.x, s.y, s.yaw_deg))
    x, y, yaw = robot_pose_xy_yaw
    return renderer.render(float(x), float(y), float(yaw))
