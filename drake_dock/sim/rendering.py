"""Stand-alone RGB-D rendering of the lab and station from a robot pose (noise-free).

Used by evaluations, benchmarks, the emulator and tests that need camera frames without running
the closed loop. The scene is the simulated robot side (same models, camera and lights as the
diagram), built once per (camera, station pose) and reused.
"""

import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from pydrake.geometry import ColorRenderCamera, RenderCameraCore
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo

from drake_dock.config.scenario import CameraParams, PlanarPose, Scenario
from drake_dock.perception.features import X_WO_from_robot_pose
from drake_dock.sim.models import (
    add_free_flyer,
    add_lab_and_station,
    add_rgbd_sensor,
    true_camera,
    true_X_BO,
)
from drake_dock.sim.station_build import built_station_sdf
from drake_dock.sim.world import DrawnWorld
from drake_dock.util.paths import MODELS_DIR, cache_dir
from drake_dock.vehicle.frames import pose_from_planar

# Colour windows are drawn in blocks of this many pixels (fewer render-target sizes for the engine),
# at least this many pixels beyond the window asked for (VTK's anti-aliasing pass changes the
# pixels next to an image's border).
WINDOW_BLOCK_PX = 32
WINDOW_GUARD_PX = 8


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
    """Renders frames of one scene (station pose and camera fixed) from any robot pose.

    The scene is a diagram of its own: the plant with the lab, the station and the free-flyer on
    its PlanarJoint, a SceneGraph with the camera's render engine and a Drake RgbdSensor at X_BO.
    Only the robot's pose changes between frames. The simulated camera (SampledRgbdCamera) renders
    through one of these, so that a frame can be drawn after the simulation moved on.

    With ``world`` (an episode's :func:`drake_dock.sim.world.episode_world`) the scene is the real
    one: the true camera (:func:`~drake_dock.sim.models.true_camera` at
    :func:`~drake_dock.sim.models.true_X_BO`) draws the station as built
    (:mod:`drake_dock.sim.station_build`). Without it, or when the world's errors are all nil,
    the nominal camera draws the CAD station (the same images, bit for bit). Frames carry the
    nominal X_WO and K either way: what perception assumes.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        world: DrawnWorld | None = None,
        station_drawn_first: bool = True,
        movable_station: bool | None = None,
    ):
        """``station_drawn_first`` (GL only): draw the station before the lab (see
        :func:`gl_station_sdf`); False renders the same models as the simulation's scene.
        ``movable_station``: the station is a free body that :meth:`set_station_pose` moves;
        else it is welded where the scenario puts it. Default: movable when the world has a
        station_bump fault."""

        world = world or DrawnWorld()
        if movable_station is None:
            movable_station = any(fault.kind == "station_bump" for fault in world.faults)
        # The true camera, which the images are drawn with.
        self.camera = true_camera(scenario.camera, world)
        self.X_BO = true_X_BO(world)
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
        station_sdf = built_station_sdf(world)
        if station_drawn_first and scenario.camera.renderer == "gl":
            station_sdf = gl_station_sdf(station_sdf)
            _, station = add_lab_and_station(
                plant,
                scenario,
                station_sdf=station_sdf,
                station_first=True,
                weld_station=not movable_station,
            )
        else:
            _, station = add_lab_and_station(
                plant, scenario, station_sdf=station_sdf, weld_station=not movable_station
            )
        self._station_body = plant.GetBodyByName("station_link", station)
        self._plant = plant
        self._station_pose = scenario.station_pose.xy_yaw()
        _, base, self._joint = add_free_flyer(plant)
        plant.Finalize()
        self._sensor = add_rgbd_sensor(builder, plant, scene_graph, base, self.camera, self.X_BO)
        self._diagram = builder.Build()
        self._context = self._diagram.CreateDefaultContext()
        self._plant_context = plant.GetMyMutableContextFromRoot(self._context)
        self._sensor_context = self._sensor.GetMyContextFromRoot(self._context)
        self._pose = None
        self._K = scenario.camera.intrinsics()
        # The colour image of color_rgba_window (outside the window drawn last: zeros).
        self._window_image = None
        self._window_drawn = None

    def _set_pose(self, x: float, y: float, yaw: float) -> None:
        pose = (float(x), float(y), float(yaw))
        if pose != self._pose:  # setting the same pose again would discard the cached images
            self._joint.set_translation(self._plant_context, pose[:2])
            self._joint.set_rotation(self._plant_context, pose[2])
            self._pose = pose

    def set_station_pose(self, x: float, y: float, yaw: float) -> None:
        """Draw the station at (x, y, yaw) from now on (a renderer made with
        ``movable_station``)."""
        pose = (float(x), float(y), float(yaw))
        if pose != self._station_pose:  # the same pose again would discard the cached images
            X_WS = pose_from_planar(*pose)
            self._plant.SetFreeBodyPose(self._plant_context, self._station_body, X_WS)
            self._station_pose = pose

    def color_rgba(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Colour image (H, W, 4) uint8 RGBA from the robot pose; a view, valid until the next
        call."""
        self._set_pose(x, y, yaw)
        return self._sensor.color_image_output_port().Eval(self._sensor_context).data

    def color_rgba_window(self, x: float, y: float, yaw: float, window) -> tuple[np.ndarray, tuple]:
        """(image, drawn): the colour image (H, W, 4) uint8 RGBA from the robot pose with only
        the pixels of ``drawn`` (x0, y0, x1, y1) [px] rendered, zeros elsewhere; ``drawn`` holds
        ``window`` (x0, y0, x1, y1), grown by WINDOW_GUARD_PX, to contain the principal point
        (Drake's cameras must) and to blocks of WINDOW_BLOCK_PX. Within ``window`` the pixels are
        those of :meth:`color_rgba` (a camera of the window's size whose principal point is moved
        by the window's corner; GL: the same to a rare rounding pixel); cheaper by the pixels not
        drawn. A view, valid until the next call."""
        self._set_pose(x, y, yaw)
        camera = self._sensor.default_color_render_camera()
        core, info = camera.core(), camera.core().intrinsics()
        drawn = _block_window(window, info)
        x0, y0, x1, y1 = drawn
        crop = CameraInfo(
            x1 - x0,
            y1 - y0,
            info.focal_x(),
            info.focal_y(),
            info.center_x() - x0,
            info.center_y() - y0,
        )
        crop_camera = ColorRenderCamera(
            RenderCameraCore(
                core.renderer_name(), crop, core.clipping(), core.sensor_pose_in_camera_body()
            ),
            False,
        )
        query = self._sensor.query_object_input_port().Eval(self._sensor_context)
        pixels = query.RenderColorImage(
            crop_camera, self._sensor.default_parent_frame_id(), self._sensor.default_X_PB()
        ).data
        if self._window_image is None:
            self._window_image = np.zeros((info.height(), info.width(), 4), np.uint8)
        elif self._window_drawn is not None:
            a0, b0, a1, b1 = self._window_drawn
            self._window_image[b0:b1, a0:a1] = 0
        self._window_image[y0:y1, x0:x1] = pixels
        self._window_drawn = drawn
        return self._window_image, drawn

    def depth(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Depth image (H, W, 1) float32 [m] from the robot pose; a view, valid until the next
        call."""
        self._set_pose(x, y, yaw)
        return self._sensor.depth_image_32F_output_port().Eval(self._sensor_context).data

    def render(self, x: float, y: float, yaw: float) -> RenderedFrame:

        color = self.color_rgba(x, y, yaw)[..., :3].copy()
        depth = self.depth(x, y, yaw)[..., 0].copy()
        return RenderedFrame(
            color=color, depth=depth, X_WO=X_WO_from_robot_pose((x, y, yaw)), K=self._K.copy()
        )


def _block_window(window, info) -> tuple[int, int, int, int]:
    """``window`` (x0, y0, x1, y1) [px] grown by WINDOW_GUARD_PX, to hold the principal point of
    ``info`` (a CameraInfo) strictly inside and to whole blocks of WINDOW_BLOCK_PX, within the
    image."""
    block, guard = WINDOW_BLOCK_PX, WINDOW_GUARD_PX
    x0, y0, x1, y1 = (float(v) for v in window)
    x0, y0, x1, y1 = x0 - guard, y0 - guard, x1 + guard, y1 + guard
    cx, cy = info.center_x(), info.center_y()
    x0 = max(int(np.floor(min(x0, cx - 1.0) / block)) * block, 0)
    y0 = max(int(np.floor(min(y0, cy - 1.0) / block)) * block, 0)
    x1 = min(int(np.ceil(max(x1, cx + 1.0) / block)) * block, info.width())
    y1 = min(int(np.ceil(max(y1, cy + 1.0) / block)) * block, info.height())
    return x0, y0, x1, y1


def gl_station_sdf(source: Path | None = None) -> Path:
    """The station model ``source`` (default models/station.sdf; or the station as built,
    :func:`~drake_dock.sim.station_build.built_station_sdf`) for Drake's GL engine, drawn before
    the lab: each colour becomes a uniform texture of that colour (GL's textured shader gives the
    same pixels, within one level).

    The GL engine draws textured geometry before untextured, each in the order it was
    registered. So the lab's textured backdrop was drawn, and shaded, first, then hidden behind
    the station: wasted work near the station, where it fills the view. With the station
    textured and registered first the hidden backdrop is cut by the depth test. Perception role
    only (no illustration, which would ignore the maps). Written once per model text (version,
    build offsets) under the cache directory; VTK renders differently with the maps, so only GL
    uses this.
    """

    text = Path(source or MODELS_DIR / "station.sdf").read_text()
    key = hashlib.sha1(f"{MODELS_DIR}\n{text}".encode()).hexdigest()[:12]
    out = cache_dir() / "render_models" / key
    target = out / "station.sdf"
    if target.exists():
        return target
    out.mkdir(parents=True, exist_ok=True)

    def textured(match: re.Match) -> str:
        rgba = [float(v) for v in match.group(1).split()]
        name = "colour_" + "_".join(f"{round(v * 1000):04d}" for v in rgba[:3]) + ".png"
        bgr = np.array([round(v * 255) for v in rgba[2::-1]], np.uint8)
        partial = out / f"{name}.{os.getpid()}.png"
        cv2.imwrite(str(partial), np.tile(bgr, (4, 4, 1)))
        partial.replace(out / name)
        return f"<drake:diffuse_map>{name}</drake:diffuse_map><diffuse>{match.group(1)}</diffuse>"

    def visual(match: re.Match) -> str:
        block = match.group(0)
        if "<mesh>" not in block:  # the guide's mesh has no texture coordinates: untextured
            block = re.sub(r"<diffuse>([^<]*)</diffuse>", textured, block)
        return block.replace(">", '><drake:illustration_properties enabled="false"/>', 1)

    text = re.sub(r"<visual name=.*?</visual>", visual, text, flags=re.S)
    text = text.replace("<uri>meshes/", f"<uri>{MODELS_DIR / 'meshes'}/")
    partial = out / f"station.sdf.{os.getpid()}"
    partial.write_text(text)
    partial.replace(target)  # whole file or none, for concurrent episodes
    return target


# Renderers of render_frame, newest last: {(camera repr, station x, y, yaw_deg): renderer}.
_RENDERERS: dict[tuple, RgbdRenderer] = {}
_MAX_RENDERERS = 4


def _cached_renderer(camera: CameraParams, station: PlanarPose) -> RgbdRenderer:
    """The renderer of a (nominal) camera and station pose, built once. The camera is keyed by
    its dataclass repr, which holds every field: its calibration_error is not hashable."""
    key = (repr(camera), station.x, station.y, station.yaw_deg)
    renderer = _RENDERERS.pop(key, None)
    if renderer is None:
        scenario = Scenario()
        scenario.camera = camera
        scenario.station_pose = station
        renderer = RgbdRenderer(scenario)
    _RENDERERS[key] = renderer
    while len(_RENDERERS) > _MAX_RENDERERS:
        _RENDERERS.pop(next(iter(_RENDERERS)))
    return renderer


def render_frame(
    scenario: Scenario, robot_pose_xy_yaw, camera: CameraParams | None = None
) -> RenderedFrame:
    """Noise-free RGB-D frame from the robot pose (x [m], y [m], yaw [rad]) in ``scenario``'s lab.

    ``camera`` overrides the scenario's camera (e.g. a lower resolution for tests).
    """

    renderer = _cached_renderer(camera or scenario.camera, scenario.station_pose)
    x, y, yaw = robot_pose_xy_yaw
    return renderer.render(float(x), float(y), float(yaw))
