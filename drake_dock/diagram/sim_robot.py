"""The simulated robot side: one sub-diagram that exports the robot-side ports
(:mod:`drake_dock.diagram.ports`), built from the simulated world's models."""

import dataclasses

import numpy as np
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import PlanarJoint
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource

from drake_dock.config.scenario import Scenario
from drake_dock.sim.camera_faults import episode_camera_faults
from drake_dock.sim.faults import of_kind
from drake_dock.sim.models import add_free_flyer, add_lab_and_station, mismatched_free_flyer_sdf
from drake_dock.sim.rendering import RgbdRenderer
from drake_dock.sim.stereo_depth import depth_noise_model
from drake_dock.sim.world import DrawnWorld, episode_world
from drake_dock.station.contact import ContactParams
from drake_dock.systems.disturbance_force import DisturbanceForce
from drake_dock.systems.docking_contact import DockingContact
from drake_dock.systems.odometry_sensor import ODOMETRY_KINDS, DataAge, OdometrySensor
from drake_dock.systems.rgbd_camera import SampledRgbdCamera
from drake_dock.systems.thruster_actuator import ThrusterActuator
from drake_dock.systems.thruster_allocation import ThrusterAllocation


class SimulatedRobot(Diagram):
    """MultibodyPlant free-flyer on a PlanarJoint among the station and the lab, its thruster
    allocation (3.3)-(3.4), the docking interface's contact and the noisy RGB-D camera.

    .. pydrake_system::

        name: SimulatedRobot
        input_ports:
        - thrust_command (4)
        - color_window (4, with camera.color_window: the window color_image_window draws)
        output_ports:
        - robot_state (6: the plant's planar state, exact)
        - color_image (ImageRgba8U)
        - color_image_window (ImageRgba8U, with camera.color_window)
        - depth_image (ImageDepth32F)
        - frame_time (1: capture time of the frames shown, -1 before the first arrives)
        - data_age (2: zeros, the simulation's data are never late)
        - query_object (SceneGraph's, for visualisers)

    ``with_camera=False`` leaves out the camera (plant-only tests): then there are no image or
    frame_time outputs. The camera renders its own copy of the scene (SampledRgbdCamera with
    :class:`drake_dock.sim.rendering.RgbdRenderer`), so this scene graph has no render engine;
    that copy is the episode's real world (true camera, station as built), this plant the CAD.
    """

    def __init__(self, scenario: Scenario, *, with_camera: bool = True):
        super().__init__()
        builder = DiagramBuilder()
        world = episode_world(scenario)
        # The plant: no gravity (air bearings carry the weight), the lab, the welded station and
        # the free-flyer on its PlanarJoint at the scenario's start, with the drawn mismatch of
        # mass, inertia and centre of mass to the controller's model.
        plant_config = MultibodyPlantConfig(time_step=scenario.simulation.plant_time_step_s)
        plant, scene_graph = AddMultibodyPlant(plant_config, builder)
        plant.mutable_gravity_field().set_gravity_vector(np.zeros(3))
        add_lab_and_station(plant, scenario)
        robot, base, joint = add_free_flyer(plant, _free_flyer_model(world))
        plant.Finalize()
        pose0 = scenario.robot_initial_pose
        joint.set_default_translation([pose0.x, pose0.y])
        joint.set_default_rotation(pose0.yaw_rad)
        state = plant.get_state_output_port(robot)

        # Forces on the hull: the thrusters (through their valves), the docking interface's
        # contact, and the disturbances the controller does not model.
        thrust_command = _add_thrusters(builder, scenario, world, state)
        contact = builder.AddNamedSystem(
            "docking_contact",
            DockingContact(
                scenario.station_pose.xy_yaw(),
                scenario.vehicle,
                ContactParams(magnet=scenario.simulation.magnet_capture),
                world.faults,
            ),
        )
        builder.Connect(state, contact.GetInputPort("robot_state"))
        force_sources = [builder.GetSubsystemByName("thruster_allocation"), contact]
        disturbance = scenario.disturbance
        if any(world.tilt_force_W_n) or disturbance.drag_n_s_m > 0:
            drag = disturbance.drag_n_s_m
            force = DisturbanceForce(world.tilt_force_W_n, drag)
            force_sources.append(builder.AddNamedSystem("disturbance", force))
            builder.Connect(state, force_sources[-1].GetInputPort("robot_state"))
        # Each is a planar wrench in the map on the base's origin: the PlanarJoint's generalized
        # force (x, y, yaw), summed in C++ (a vector port per source: spatial-force lists cost
        # ~40 us per source and evaluation in Python, 1000 evaluations per simulated second).
        if plant.num_velocities() != 3 or joint.velocity_start() != 0:
            raise RuntimeError("the plant's only mobility must be the free-flyer's PlanarJoint")
        forces = builder.AddNamedSystem("applied_forces", Adder(len(force_sources), 3))
        for i, source in enumerate(force_sources):
            builder.Connect(source.GetOutputPort("planar_wrench_W"), forces.get_input_port(i))
        builder.Connect(forces.get_output_port(), plant.get_applied_generalized_force_input_port())

        # What the autonomy knows of the state: the exact plant state, or odometry as an EKF
        # fed by motion capture delivers it.
        builder.ExportInput(thrust_command, "thrust_command")
        builder.ExportOutput(state, "true_state")
        odometry = _add_odometry(builder, scenario, state, world)
        builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
        if with_camera:
            # The true camera draws the station as built (this episode's calibration and build
            # errors) and its faults; its frames arrive camera.latency_s after capture, stamped
            # with it.
            cam = scenario.camera
            renderer = RgbdRenderer(scenario, world=world)
            camera = builder.AddNamedSystem(
                "rgbd_camera",
                SampledRgbdCamera(
                    cam.width,
                    cam.height,
                    cam.rate_hz,
                    scenario.noise,
                    scenario.seed,
                    renderer,
                    latency_s=cam.latency_s,
                    depth_noise=depth_noise_model(renderer.camera, scenario.noise),
                    faults=episode_camera_faults(scenario, world, renderer),
                ),
            )
            builder.Connect(state, camera.GetInputPort("robot_state"))
            for name in ("color_image", "depth_image", "frame_time"):
                builder.ExportOutput(camera.GetOutputPort(name), name)
            if cam.color_window:  # the colour frame drawn where the blob detector looks
                builder.ExportInput(camera.GetInputPort("color_window"), "color_window")
                builder.ExportOutput(
                    camera.GetOutputPort("color_image_window"), "color_image_window"
                )
        _export_state_and_age(builder, scenario, odometry, state, camera if with_camera else None)
        builder.BuildInto(self)
        self.set_name("robot")
        self._planar_joint = joint
        self._model_instance = robot

    @property
    def plant(self) -> MultibodyPlant:
        return self.GetSubsystemByName("plant")

    @property
    def scene_graph(self):
        return self.GetSubsystemByName("scene_graph")

    @property
    def planar_joint(self) -> PlanarJoint:
        return self._planar_joint

    def set_pose(self, root_context, x: float, y: float, yaw: float, velocity=(0.0, 0.0, 0.0)):
        """Put the free-flyer at (x, y, yaw) with planar velocity (vx, vy, omega)."""
        plant_context = self.plant.GetMyContextFromRoot(root_context)
        joint = self._planar_joint
        joint.set_translation(plant_context, [x, y])
        joint.set_rotation(plant_context, yaw)
        joint.set_translational_velocity(plant_context, list(velocity[:2]))
        joint.set_angular_velocity(plant_context, velocity[2])


def _free_flyer_model(world: DrawnWorld):
    """The free-flyer's SDF: the nominal one, or one with the drawn plant mismatch."""
    nominal = world.mass_scale == 1.0 and world.inertia_scale == 1.0 and not any(world.com_offset_m)
    if nominal:
        return None
    return mismatched_free_flyer_sdf(world.mass_scale, world.inertia_scale, world.com_offset_m)


def _add_thrusters(builder, scenario: Scenario, world: DrawnWorld, state):
    """ThrusterAllocation (3.3)-(3.4) with the plant's thrust (F_max times the drawn thrust
    scale), behind the valves (ThrusterActuator) when PWM, per-thruster force scales, a compute
    delay or a thruster failure are on; returns the thrust-command input to export."""
    vehicle = dataclasses.replace(
        scenario.vehicle, max_thrust_n=scenario.vehicle.max_thrust_n * world.thrust_scale
    )
    allocation = builder.AddNamedSystem("thruster_allocation", ThrusterAllocation(vehicle))
    builder.Connect(state, allocation.GetInputPort("robot_state"))
    actuation = scenario.actuation
    delayed = scenario.compute.onboard_slowdown > 0 or scenario.compute.fixed_ms > 0
    scaled = any(scale != 1.0 for scale in world.thruster_scales)
    failures = of_kind(world.faults, "thruster_failure")
    if actuation.thrusters == "continuous" and not scaled and not delayed and not failures:
        return allocation.GetInputPort("thrust_command")
    actuator = builder.AddNamedSystem(
        "thruster_actuator", ThrusterActuator(actuation, world.thruster_scales, failures)
    )
    builder.Connect(
        actuator.GetOutputPort("applied_command"), allocation.GetInputPort("thrust_command")
    )
    return actuator.GetInputPort("thrust_command")


def _odometry_on(config) -> bool:
    return bool(
        config.latency_s > 0
        or config.dropout > 0
        or config.position_sigma_m > 0
        or config.yaw_sigma_deg > 0
        or config.velocity_sigma_m_s > 0
        or config.yaw_rate_sigma_deg_s > 0
    )


def _add_odometry(builder, scenario: Scenario, state, world: DrawnWorld):
    """The OdometrySensor when odometry is anything but exact (or has faults), else None."""
    faults = of_kind(world.faults, *ODOMETRY_KINDS)
    if not _odometry_on(scenario.odometry) and not faults:
        return None
    sensor = builder.AddNamedSystem(
        "odometry", OdometrySensor(scenario.odometry, scenario.seed, faults)
    )
    builder.Connect(state, sensor.GetInputPort("true_state"))
    return sensor


def _export_state_and_age(builder, scenario, odometry, state, camera) -> None:
    """robot_state (odometry or exact) and data_age (the ages of the odometry sample and the
    frame behind the outputs; zeros when both are exact and instant)."""
    if odometry is None:
        builder.ExportOutput(state, "robot_state")
    else:
        builder.ExportOutput(odometry.GetOutputPort("robot_state"), "robot_state")
    if odometry is None and (camera is None or scenario.camera.latency_s == 0):
        zero_age = builder.AddNamedSystem("data_age", ConstantVectorSource(np.zeros(2)))
        builder.ExportOutput(zero_age.get_output_port(), "data_age")
        return
    age = builder.AddNamedSystem("data_age", DataAge())
    if odometry is not None:
        builder.Connect(
            odometry.GetOutputPort("measurement_time"), age.GetInputPort("odometry_time")
        )
    if camera is not None:
        builder.Connect(camera.GetOutputPort("frame_time"), age.GetInputPort("frame_time"))
    builder.ExportOutput(age.GetOutputPort("data_age"), "data_age")
