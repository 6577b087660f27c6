"""The simulated world's models: the free-flyer on a PlanarJoint, the station and the lab parsed
into a MultibodyPlant, the camera's Drake configuration and render engine, and the true camera of
an episode (its calibration error). Used by the simulated robot side
(:mod:`drake_dock.diagram.sim_robot`) and by the camera's own render scene
(:mod:`drake_dock.sim.rendering`)."""

import dataclasses
import hashlib
import os
import re
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    LightParameter,
    MakeRenderEngineGl,
    MakeRenderEngineVtk,
    RenderEngineGlParams,
    RenderEngineVtkParams,
    Rgba,
    SceneGraph,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import PlanarJoint
from pydrake.systems.sensors import CameraConfig, RgbdSensor

from drake_dock.config.scenario import CameraParams, Scenario
from drake_dock.sim.world import DrawnWorld
from drake_dock.util.display import ensure_display, set_software_render_threads
from drake_dock.util.paths import MODELS_DIR, cache_dir
from drake_dock.vehicle.frames import X_BC, X_BO, X_CO

RENDERER_NAME = "vtk"


def camera_config(camera: CameraParams, name: str = "camera") -> CameraConfig:
    """Drake CameraConfig of the scenario's camera (pose set separately: X_BO of eq. (3.1))."""
    config = CameraConfig()
    config.name = name
    config.width = camera.width
    config.height = camera.height
    config.focal = CameraConfig.FocalLength(x=camera.fx, y=camera.fy)
    config.center_x = camera.cx
    config.center_y = camera.cy
    config.fps = camera.rate_hz
    config.clipping_near = 0.02
    config.clipping_far = 20.0
    config.z_near = camera.depth_min_m
    config.z_far = camera.depth_max_m
    config.renderer_name = RENDERER_NAME
    config.rgb = True
    config.depth = True
    config.background = Rgba(0.85, 0.87, 0.9, 1.0)
    return config


# The lab's free floor (models/lab.sdf: the floor 8 x 7 m centred at (1.0, 0.5); the back wall's
# face at x = -1.2, the side wall's at y = 2.5): (x_min, x_max, y_min, y_max) in the map [m].
LAB_FREE_FLOOR_XY = (-1.2, 5.0, -3.0, 2.5)


def on_lab_floor(x: float, y: float, clearance_m: float) -> bool:
    """Is (x, y) on the lab's free floor, at least ``clearance_m`` from its walls and edges?"""
    x_min, x_max, y_min, y_max = LAB_FREE_FLOOR_XY
    return bool(
        x_min + clearance_m <= x <= x_max - clearance_m
        and y_min + clearance_m <= y <= y_max - clearance_m
    )


def add_lab_and_station(
    plant: MultibodyPlant,
    scenario: Scenario,
    *,
    station_sdf=None,
    station_first: bool = False,
    weld_station: bool = True,
):
    """Parse the lab (welded at the origin) and the station (welded at scenario.station_pose).

    ``station_sdf`` replaces models/station.sdf (the GL render scene's variant); with
    ``station_first`` the station is parsed, and so registered with the renderer, first. With
    ``weld_station=False`` the station is a free body (a render scene whose station can move,
    see RgbdRenderer.set_station_pose), at scenario.station_pose by default."""
    parser = Parser(plant)
    station_file = str(station_sdf or MODELS_DIR / "station.sdf")
    if station_first:
        station = parser.AddModels(station_file)[0]
    lab = parser.AddModels(str(MODELS_DIR / "lab.sdf"))[0]  # static: welded at its SDF pose
    if not station_first:
        station = parser.AddModels(station_file)[0]
    pose = scenario.station_pose
    if not weld_station:
        plant.SetDefaultFloatingBaseBodyPose(
            plant.GetBodyByName("station_link", station), pose.pose_W()
        )
        return lab, station
    plant.WeldFrames(
        plant.world_frame(),
        plant.GetFrameByName("station_link", station),
        pose.pose_W(),
    )
    return lab, station


def add_free_flyer(plant: MultibodyPlant, sdf_path: Path | None = None):
    """Parse the free-flyer (models/free_flyer.sdf, or ``sdf_path``: e.g. the plant-mismatched
    :func:`mismatched_free_flyer_sdf`) and put it on a PlanarJoint (x, y, yaw in the map's x-y
    plane)."""
    robot = Parser(plant).AddModels(str(sdf_path or MODELS_DIR / "free_flyer.sdf"))[0]
    base = plant.GetBodyByName("base_link", robot)
    joint = plant.AddJoint(PlanarJoint("planar", plant.world_frame(), base.body_frame()))
    return robot, base, joint


def lab_lights() -> list[LightParameter]:
    """Ceiling light from above plus a dim headlight, so the floor is not black at grazing view."""
    return [
        LightParameter(
            type="directional", frame="world", direction=[0.3, 0.2, -1.0], intensity=0.55
        ),
        LightParameter(
            type="directional", frame="camera", direction=[0.0, 0.0, 1.0], intensity=0.85
        ),
    ]


def ensure_renderer(scene_graph: SceneGraph, engine: str = "vtk") -> None:
    """Add the camera's render engine ("vtk" or "gl", CameraParams.renderer) with the lab's
    lights, once."""
    if scene_graph.HasRenderer(RENDERER_NAME):
        return
    set_software_render_threads()
    if engine == "gl":
        ensure_display()
        params, make = RenderEngineGlParams(), MakeRenderEngineGl
    else:
        params, make = RenderEngineVtkParams(), MakeRenderEngineVtk
    params.lights = lab_lights()
    scene_graph.AddRenderer(RENDERER_NAME, make(params))


def true_camera(camera: CameraParams, world: DrawnWorld) -> CameraParams:
    """The camera the episode's images are taken with: ``camera``'s focal lengths scaled by
    world.focal_scale and its principal point moved by world.principal_point_px (u, v) [px].
    ``camera`` itself (the nominal one, which perception and IBVS use) when both are nil."""
    du, dv = world.principal_point_px
    if world.focal_scale == 1.0 and du == 0.0 and dv == 0.0:
        return camera
    s = world.focal_scale
    return dataclasses.replace(
        camera, fx=camera.fx * s, fy=camera.fy * s, cx=camera.cx + du, cy=camera.cy + dv
    )


def true_X_BO(world: DrawnWorld) -> RigidTransform:
    """Pose of the true optical frame in the base: eq. (3.1)'s camera link C moved by
    world.mount_position_m (base axes) and turned by world.mount_yaw_deg about the base's z
    (about its own origin), then X_CO. Eq. (3.1)'s X_BO when both are nil."""
    offset = np.asarray(world.mount_position_m, dtype=float)
    if world.mount_yaw_deg == 0.0 and not offset.any():
        return X_BO()
    X_BC_nominal = X_BC()
    R_BC = RotationMatrix.MakeZRotation(np.radians(world.mount_yaw_deg)) @ X_BC_nominal.rotation()
    return RigidTransform(R_BC, X_BC_nominal.translation() + offset) @ X_CO()


def add_rgbd_sensor(
    builder,
    plant,
    scene_graph,
    base_body,
    camera: CameraParams,
    X_BO_sensor: RigidTransform | None = None,
) -> RgbdSensor:
    """Drake RgbdSensor on the robot at ``X_BO_sensor`` (default X_BO, the optical frame of eq.
    (3.1)), rendered by ``camera.renderer`` (VTK or GL)."""
    ensure_renderer(scene_graph, camera.renderer)
    color_camera, depth_camera = camera_config(camera).MakeCameras()
    sensor = builder.AddSystem(
        RgbdSensor(
            parent_id=plant.GetBodyFrameIdOrThrow(base_body.index()),
            X_PB=X_BO() if X_BO_sensor is None else X_BO_sensor,
            color_camera=color_camera,
            depth_camera=depth_camera,
        )
    )
    sensor.set_name("rgbd_sensor")
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor


def mismatched_free_flyer_sdf(mass_scale: float, inertia_scale: float, com_xy_m) -> Path:
    """models/free_flyer.sdf with its mass and inertia scaled and its centre of mass moved by
    ``com_xy_m`` in the base's x-y plane (the plant the controller's model (3.13) does not know);
    written once per value under the cache directory, mesh paths made absolute."""
    text = (MODELS_DIR / "free_flyer.sdf").read_text()
    inertial = re.search(r"<inertial>.*?</inertial>", text, flags=re.S).group(0)
    mass = float(re.search(r"<mass>([^<]+)</mass>", inertial).group(1)) * mass_scale

    def scaled(match):
        return f"<{match.group(1)}>{float(match.group(2)) * inertia_scale:.9g}</{match.group(1)}>"

    new = re.sub(r"<mass>[^<]+</mass>", f"<mass>{mass:.9g}</mass>", inertial)
    new = re.sub(r"<(i[xyz]{2})>([^<]+)</i[xyz]{2}>", scaled, new)
    pose = re.search(r"<pose>([^<]+)</pose>", new).group(1).split()
    pose[0] = f"{float(pose[0]) + com_xy_m[0]:.9g}"
    pose[1] = f"{float(pose[1]) + com_xy_m[1]:.9g}"
    new = re.sub(r"<pose>[^<]+</pose>", "<pose>" + " ".join(pose) + "</pose>", new, count=1)
    text = text.replace(inertial, new)
    text = re.sub(
        r"<uri>(?!/|file:|package:)([^<]+)</uri>",
        lambda m: f"<uri>{MODELS_DIR / m.group(1)}</uri>",
        text,
    )
    key = hashlib.sha1(text.encode()).hexdigest()[:16]
    path = cache_dir() / "models" / f"free_flyer_{key}.sdf"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_suffix(f".{os.getpid()}.tmp")
        partial.write_text(text)
        partial.replace(path)
    return path
