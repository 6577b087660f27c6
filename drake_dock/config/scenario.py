"""The Scenario: every parameter of one docking episode, loaded from YAML with yaml_load_typed.

A scenario file holds either the fields of :class:`Scenario` at top level, or named scenarios as
top-level keys (choose one with ``scenario_name``). Unknown or mistyped keys are errors that name
the key and the file (:class:`ScenarioError`).
"""

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RigidTransform

from drake_dock.config.control import ControlConfig, WeightingConfig
from drake_dock.config.faults import FaultConfig, fault_problems
from drake_dock.config.features import BlobDetectorConfig
from drake_dock.config.hardware import HardwareConfig, LcmConfig
from drake_dock.config.options import (
    CONTROLLERS,
    DEPTH_MODELS,
    FORMULATIONS,
    IO_KINDS,
    NLP_SOLVERS,
    RENDERERS,
    SOLVERS,
    THRUSTER_MODELS,
    WEIGHTING_MODES,
    one_of,
)
from drake_dock.config.perception import PerceptionConfig, perception_config_problems
from drake_dock.config.ros2 import Ros2Config
from drake_dock.config.world import (
    ActuationConfig,
    CalibrationError,
    ComputeConfig,
    DisturbanceConfig,
    MismatchConfig,
    OdometryConfig,
    RecoveryConfig,
    StationBuildError,
)
from drake_dock.station.docking import DockingTolerances
from drake_dock.vehicle.dynamics import VehicleParams
from drake_dock.vehicle.frames import pose_from_planar


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file and the problem."""


@dataclass
class PlanarPose:
    """A pose on the floor: position [m] in the map frame and heading of the body's +x [deg]."""

    x: float = 0.0
    y: float = 0.0
    yaw_deg: float = 0.0

    @property
    def yaw_rad(self) -> float:
        return math.radians(self.yaw_deg)

    def xy_yaw(self) -> tuple[float, float, float]:
        """(x [m], y [m], yaw [rad])."""
        return (self.x, self.y, self.yaw_rad)

    def pose_W(self) -> RigidTransform:
        """The pose as a RigidTransform in the map (z = 0)."""
        return pose_from_planar(*self.xy_yaw())


@dataclass
class RandomizeConfig:
    """Ranges [lo, hi] from which the robot's start is drawn uniformly; empty = off.

    The position either in the map frame (x, y [m]) or around the station: ``station_x_m`` the
    distance in front of the station along its +x [m] and ``bearing_deg`` the start's direction
    seen from the station, from its +x (the start's y in the station frame is
    station_x_m * tan(bearing)). The heading ``yaw_deg`` is a map-frame heading.
    """

    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    yaw_deg: list[float] = field(default_factory=list)
    station_x_m: list[float] = field(default_factory=list)
    bearing_deg: list[float] = field(default_factory=list)
    # Redraw (and count) starts from which the station is out of view; false: every draw is an
    # episode, the robot SEARCHes for the station.
    redraw_out_of_view: bool = True


@dataclass
class NoiseConfig:
    """RGB-D sensor noise; all zero gives the ideal render."""

    # Standard deviation of depth noise at 1 m range [m]; grows as z^2.
    depth_sigma_at_1m: float = 0.002
    # Standard deviation of additive colour-pixel noise [intensity levels of 255].
    pixel_sigma: float = 2.0
    # Fraction of depth pixels dropped (set to no-return) per frame [0, 1].
    dropout: float = 0.01


@dataclass
class CameraParams:
    """The RGB-D camera (colour and depth share intrinsics and pose, eq. (3.1))."""

    width: int = 640
    height: int = 480
    # Focal lengths and principal point [px], eq. (2.4).
    fx: float = 500.0
    fy: float = 500.0
    cx: float = 320.0
    cy: float = 240.0
    # Frame rate [Hz].
    rate_hz: float = 30.0
    # Depth range of the sensor [m]; outside it the depth image holds no return.
    depth_min_m: float = 0.1
    depth_max_m: float = 6.0
    # Render engine: "vtk" (Drake's RenderEngineVtk, headless) or "gl" (RenderEngineGl: about
    # twice as fast on this machine's software OpenGL; needs an X display, a private Xvfb is
    # started when there is none, see drake_dock/util/display.py).
    renderer: str = "vtk"
    # Simulation only: draw the colour frame only within the window the blob detector searches
    # first when it asks for one (the same pixels; the whole frame when that search fails).
    color_window: bool = True
    # Delay from a frame's capture to its delivery to the autonomy [s] (the frame carries its
    # capture time).
    latency_s: float = 0.0
    # Depth error model: "gaussian" (noise.depth_sigma_at_1m * z^2, independent per pixel) or
    # "stereo" (disparity noise: sigma_z = z^2 sigma_d / (f b), spatially correlated, holes in
    # the occlusion shadow beside depth edges and mixed-depth pixels along them).
    depth_model: str = "gaussian"
    # Stereo baseline [m] and disparity noise [px] of depth_model stereo.
    baseline_m: float = 0.063
    disparity_sigma_px: float = 0.1
    # Correlation length of the stereo depth error [px] (the matcher's window).
    disparity_correlation_px: float = 4.0
    # The true camera's difference from this (nominal) one; perception and IBVS use the nominal.
    calibration_error: CalibrationError = field(default_factory=CalibrationError)

    def intrinsics(self) -> np.ndarray:
        """K of eq. (2.4)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, factor: float) -> "CameraParams":
        """The same camera at another resolution (intrinsics scale with it)."""
        return dataclasses.replace(
            self,
            width=int(round(self.width * factor)),
            height=int(round(self.height * factor)),
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=self.cx * factor,
            cy=self.cy * factor,
        )


# simulation.integrator's choices (Drake's integrator names).
INTEGRATORS = ("runge_kutta2", "runge_kutta3")


@dataclass
class SimulationConfig:
    """Simulator settings."""

    # Time step of the MultibodyPlant [s]; 0 = continuous (error-controlled integration, which
    # matches the prediction model (3.13) to < 1 mm over 10 s; a 1 ms discrete plant drifts 0.08°).
    plant_time_step_s: float = 0.0
    # Integrator of the continuous plant: runge_kutta2, fixed steps of integrator_step_s (every
    # 2 ms the valves' update ends a step anyway, so the steps never cross a switch: 0.4 um from
    # a 1e-10 reference over 10 s of PWM thrust, at 2 instead of 3 force evaluations a step), or
    # runge_kutta3, error-controlled to integrator_accuracy (relative; the simulator's default
    # maximum step).
    integrator: str = "runge_kutta2"
    integrator_step_s: float = 0.002
    integrator_accuracy: float = 1e-6
    # Target real-time rate for interactive runs (0 = as fast as possible).
    target_realtime_rate: float = 0.0
    # Model a magnetic capture force near contact (the real station has one).
    magnet_capture: bool = False


@dataclass
class Scenario:
    """One docking episode. Keys marked (contract) are set by outside checks
    (docs/architecture.md)."""

    # Random seed of sensor noise and start-pose draws (contract).
    seed: int = 0
    # Robot start: position [m], heading of its +x [deg]; it docks backwards (contract).
    robot_initial_pose: PlanarPose = field(
        default_factory=lambda: PlanarPose(x=1.9, y=0.25, yaw_deg=5.0)
    )
    # Station pose; its docking face points along yaw (contract).
    station_pose: PlanarPose = field(default_factory=PlanarPose)
    # Start-pose randomisation (contract); empty lists keep robot_initial_pose.
    randomize: RandomizeConfig = field(default_factory=RandomizeConfig)
    # Hybrid weight scheduling (contract).
    weighting: WeightingConfig = field(default_factory=WeightingConfig)
    # Sensor noise (contract).
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    # Episode time limit [s] (contract).
    max_duration_s: float = 90.0
    # Vehicle parameters (mass, inertia, thrusters).
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    camera: CameraParams = field(default_factory=CameraParams)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    blobs: BlobDetectorConfig = field(default_factory=BlobDetectorConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    # When the cones count as mated: for the supervisor (on its estimate) and the judge (on the
    # ground truth) alike.
    docking: DockingTolerances = field(default_factory=DockingTolerances)
    # The real robot's world (drake_dock.config.world); all off by default, on in sim.yaml.
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    compute: ComputeConfig = field(default_factory=ComputeConfig)
    actuation: ActuationConfig = field(default_factory=ActuationConfig)
    mismatch: MismatchConfig = field(default_factory=MismatchConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    station_build_error: StationBuildError = field(default_factory=StationBuildError)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    # Injected faults (drake_dock.config.faults), each applied by the system that owns its signal.
    faults: list[FaultConfig] = field(default_factory=list)
    # How the world's ranges are taken: "midpoint" (drake-dock dock) or "random" (drawn from the
    # seed; campaigns set it).
    world_draw: str = "midpoint"
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    # Which I/O the diagram uses: sim, lcm, mavlink or ros2.
    io: str = "sim"
    lcm: LcmConfig = field(default_factory=LcmConfig)
    # Hardware variant: command rate, safety limits, MAVLink link, logging (io = lcm, mavlink or
    # ros2).
    hardware: HardwareConfig = field(default_factory=HardwareConfig)
    # ROS 2 robot side (io = ros2): topics, frames, services, PX4 over uXRCE-DDS.
    ros2: Ros2Config = field(default_factory=Ros2Config)


def load_scenario(
    filename: str | Path | None = None,
    *,
    scenario_name: str | None = None,
    data: str | None = None,
) -> Scenario:
    """Load a Scenario from ``filename`` (then overrides from the YAML string ``data``).

    Raises :class:`ScenarioError` with a one-line message naming the file and the bad key.
    """

    scenario = Scenario()
    if filename is not None:
        path = Path(filename)
        if not path.is_file():
            raise ScenarioError(f"scenario file not found: {path}")
        raw = _read_yaml(path)
        if scenario_name is not None:
            if not isinstance(raw, dict) or scenario_name not in raw:
                raise ScenarioError(f"{path}: no scenario named {scenario_name!r}")
            raw = raw[scenario_name]
        _check_against_schema(raw, Scenario, where=str(path), prefix="")
        try:
            scenario = yaml_load_typed(
                filename=str(path), child_name=scenario_name, defaults=scenario
            )
        except (RuntimeError, ValueError, TypeError, AssertionError) as error:
            raise ScenarioError(f"{path}: {_first_line(error)}") from None
    if data:
        try:
            raw = yaml.safe_load(data)
        except yaml.YAMLError as error:
            raise ScenarioError(f"override {data!r}: not valid YAML ({error})") from None
        _check_against_schema(raw, Scenario, where="override", prefix="")
        try:
            scenario = yaml_load_typed(data=data, defaults=scenario)
        except (RuntimeError, ValueError, TypeError, AssertionError) as error:
            raise ScenarioError(f"override {data!r}: {_first_line(error)}") from None
    validate_scenario(scenario, source=str(filename) if filename else "<defaults>")
    return scenario


def validate_scenario(scenario: Scenario, source: str = "<scenario>") -> None:
    """Check value ranges the type system cannot; raise ScenarioError naming key and source."""

    def fail(key: str, why: str) -> None:
        raise ScenarioError(f"{source}: {key}: {why}")

    if scenario.weighting.mode not in WEIGHTING_MODES:
        fail("weighting.mode", f"{scenario.weighting.mode!r} is not {one_of(WEIGHTING_MODES)}")
    for key in ("x", "y", "yaw_deg", "station_x_m", "bearing_deg"):
        bounds = getattr(scenario.randomize, key)
        if bounds and (len(bounds) != 2 or bounds[0] > bounds[1]):
            fail(f"randomize.{key}", f"expected [lo, hi] with lo <= hi, got {bounds}")
    r = scenario.randomize
    if (r.station_x_m or r.bearing_deg) and (r.x or r.y):
        fail("randomize", "give either map-frame x/y or station_x_m/bearing_deg, not both")
    if bool(r.station_x_m) != bool(r.bearing_deg):
        fail("randomize", "station_x_m and bearing_deg go together")
    if r.bearing_deg and max(abs(b) for b in r.bearing_deg) >= 90.0:
        fail("randomize.bearing_deg", f"must lie inside (-90, 90) deg, got {r.bearing_deg}")
    noise = scenario.noise
    if noise.depth_sigma_at_1m < 0 or noise.pixel_sigma < 0:
        fail("noise", "standard deviations must be >= 0")
    if not 0.0 <= noise.dropout < 1.0:
        fail("noise.dropout", f"must be in [0, 1), got {noise.dropout}")
    if scenario.max_duration_s <= 0:
        fail("max_duration_s", f"must be > 0, got {scenario.max_duration_s}")
    if scenario.camera.width < 16 or scenario.camera.height < 16:
        fail("camera", "width and height must be at least 16 px")
    if scenario.camera.renderer not in RENDERERS:
        fail("camera.renderer", f"{scenario.camera.renderer!r} is not {one_of(RENDERERS)}")
    blobs = scenario.blobs
    if blobs.period_s <= 0 or not 0.0 <= blobs.offset_s < blobs.period_s:
        fail(
            "blobs",
            f"need period_s > 0 and 0 <= offset_s < period_s, got {blobs.period_s}, "
            f"{blobs.offset_s}",
        )
    if scenario.vehicle.mass_kg <= 0 or min(scenario.vehicle.inertia_kg_m2) <= 0:
        fail("vehicle", "mass and inertia must be positive")
    if len(scenario.vehicle.inertia_kg_m2) != 3:
        fail("vehicle.inertia_kg_m2", "expected 3 principal moments")
    if scenario.camera.depth_model not in DEPTH_MODELS:
        fail("camera.depth_model", f"{scenario.camera.depth_model!r} is not {one_of(DEPTH_MODELS)}")
    if scenario.actuation.thrusters not in THRUSTER_MODELS:
        fail(
            "actuation.thrusters",
            f"{scenario.actuation.thrusters!r} is not {one_of(THRUSTER_MODELS)}",
        )
    if scenario.world_draw not in ("midpoint", "random"):
        fail("world_draw", f"{scenario.world_draw!r} is not midpoint or random")
    odometry = scenario.odometry
    if odometry.rate_hz <= 0 or odometry.latency_s < 0 or not 0.0 <= odometry.dropout < 1.0:
        fail("odometry", "need rate_hz > 0, latency_s >= 0 and dropout in [0, 1)")
    if scenario.camera.latency_s < 0:
        fail("camera.latency_s", f"must be >= 0, got {scenario.camera.latency_s}")
    actuation = scenario.actuation
    if actuation.pwm_period_s <= 0 or not 0 <= actuation.min_pulse_s <= actuation.pwm_period_s:
        fail("actuation", "need pwm_period_s > 0 and 0 <= min_pulse_s <= pwm_period_s")
    if scenario.compute.onboard_slowdown < 0 or scenario.compute.fixed_ms < 0:
        fail("compute", "onboard_slowdown and fixed_ms must be >= 0")
    if scenario.recovery.max_attempts < 1:
        fail("recovery.max_attempts", f"must be >= 1, got {scenario.recovery.max_attempts}")
    if scenario.simulation.integrator not in INTEGRATORS:
        fail(
            "simulation.integrator",
            f"unknown {scenario.simulation.integrator!r} (known: {', '.join(INTEGRATORS)})",
        )
    if not scenario.simulation.integrator_step_s > 0:
        fail(
            "simulation.integrator_step_s",
            f"must be > 0, got {scenario.simulation.integrator_step_s}",
        )
    budget = scenario.recovery.mission_budget_s
    if budget is not None and (not isinstance(budget, int | float) or not budget > 0):
        fail("recovery.mission_budget_s", f"must be > 0 s (or null), got {budget}")
    if not 0.0 <= scenario.recovery.blind_brake_max_s <= 10.0:
        fail(
            "recovery.blind_brake_max_s",
            f"must be in [0, 10] s, got {scenario.recovery.blind_brake_max_s}",
        )
    if scenario.io not in IO_KINDS:
        fail("io", f"{scenario.io!r} is not {one_of(IO_KINDS)}")
    for key, why in fault_problems(scenario.faults):
        fail(key, why)

    problems = perception_config_problems(scenario.perception)
    if problems:
        fail(f"perception.{problems[0].split(':')[0]}", problems[0].split(":", 1)[1].strip())
    control = scenario.control
    if control.solver not in SOLVERS:
        fail("control.solver", f"{control.solver!r} is not {one_of(SOLVERS)}")
    if control.formulation not in FORMULATIONS:
        fail("control.formulation", f"{control.formulation!r} is not {one_of(FORMULATIONS)}")
    if control.formulation == "nlp" and control.solver not in NLP_SOLVERS:
        fail("control.solver", f"the full NLP needs {one_of(NLP_SOLVERS)}, not {control.solver!r}")
    if control.controller not in CONTROLLERS:
        fail("control.controller", f"{control.controller!r} is not {one_of(CONTROLLERS)}")
    if control.horizon_steps < 1 or control.period_s <= 0 or control.horizon_step_s <= 0:
        fail("control", "horizon_steps, period_s and horizon_step_s must be positive")
    supervisor = control.supervisor
    if not 1 <= supervisor.features_min_valid <= 4:
        fail(
            "control.supervisor.features_min_valid",
            f"must be 1 to 4 (there are four fiducials), got {supervisor.features_min_valid}",
        )
    if supervisor.search_rate_deg_s <= 0 or supervisor.search_budget_s <= 0:
        fail("control.supervisor", "search_rate_deg_s and search_budget_s must be positive")


def _read_yaml(path: Path):

    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise ScenarioError(f"{path}: not valid YAML ({_first_line(error)})") from None


def _check_against_schema(raw, cls, *, where: str, prefix: str) -> None:
    """Name the first unknown key or mistyped value of ``raw`` against dataclass ``cls``."""

    if raw is None:
        return
    if not isinstance(raw, dict):
        raise ScenarioError(
            f"{where}: {prefix.rstrip('.') or 'top level'}: expected a mapping, got {raw!r}"
        )
    hints = typing.get_type_hints(cls)
    for key, value in raw.items():
        path = f"{prefix}{key}"
        if key not in hints:
            known = ", ".join(sorted(hints))
            raise ScenarioError(f"{where}: unknown key {path!r} (known here: {known})")
        kind = hints[key]
        if dataclasses.is_dataclass(kind):
            _check_against_schema(value, kind, where=where, prefix=f"{path}.")
        elif kind in (int, float):
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if kind is int and isinstance(value, float) and not value.is_integer():
                ok = False
            if not ok:
                raise ScenarioError(f"{where}: {path}: expected a number, got {value!r}")
        elif kind is bool and not isinstance(value, bool):
            raise ScenarioError(f"{where}: {path}: expected true or false, got {value!r}")
        elif kind is str and not isinstance(value, str):
            raise ScenarioError(f"{where}: {path}: expected a string, got {value!r}")
        elif typing.get_origin(kind) is list:
            item = typing.get_args(kind)[0]
            if not isinstance(value, list):
                hint = " (a range: [lo, hi] or [value])" if item is float else ""
                raise ScenarioError(f"{where}: {path}: expected a list{hint}, got {value!r}")
            if dataclasses.is_dataclass(item):
                for i, entry in enumerate(value):
                    _check_against_schema(entry, item, where=where, prefix=f"{path}[{i}].")


def _first_line(error: Exception) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


def draw_initial_pose(scenario: Scenario, rng: np.random.Generator) -> PlanarPose:
    """The robot's start: robot_initial_pose, or a uniform draw from ``randomize`` ranges."""
    r = scenario.randomize
    base = scenario.robot_initial_pose
    if r.station_x_m:
        x_S = float(rng.uniform(*r.station_x_m))
        y_S = x_S * np.tan(np.radians(rng.uniform(*r.bearing_deg)))
        station = scenario.station_pose
        c, s = np.cos(np.radians(station.yaw_deg)), np.sin(np.radians(station.yaw_deg))
        return PlanarPose(
            x=float(station.x + c * x_S - s * y_S),
            y=float(station.y + s * x_S + c * y_S),
            yaw_deg=float(rng.uniform(*r.yaw_deg)) if r.yaw_deg else base.yaw_deg,
        )
    return PlanarPose(
        x=float(rng.uniform(*r.x)) if r.x else base.x,
        y=float(rng.uniform(*r.y)) if r.y else base.y,
        yaw_deg=float(rng.uniform(*r.yaw_deg)) if r.yaw_deg else base.yaw_deg,
    )


def resolved_recovery(scenario: Scenario) -> RecoveryConfig:
    """The scenario's recovery settings with the mission budget's default filled in: the
    episode's max_duration_s less the supervisor's brake_timeout_s, so that a mission out of
    time has braked to rest before the episode ends (none for episodes shorter than that)."""
    recovery = scenario.recovery
    if recovery.mission_budget_s is not None:
        return recovery
    budget = scenario.max_duration_s - scenario.control.supervisor.brake_timeout_s
    if budget <= 0:  # an episode shorter than a brake (a scripted test): no budget
        return recovery
    return dataclasses.replace(recovery, mission_budget_s=budget)


def predicted_depth_sigma_at_1m(camera: CameraParams, noise: NoiseConfig) -> float:
    """The depth noise the camera's depth model predicts at 1 m [m]; it grows as z^2. Stereo:
    sigma_d / (f b) (sigma_z = z^2 sigma_d / (f b)); gaussian: noise.depth_sigma_at_1m."""
    if camera.depth_model == "stereo":
        return camera.disparity_sigma_px / (camera.fx * camera.baseline_m)
    return noise.depth_sigma_at_1m


def perception_config(scenario: Scenario) -> PerceptionConfig:
    """``scenario.perception`` with what it leaves to the camera filled in: GO-ICP's, GICP's and
    the preprocessor's predicted depth noise (``depth_sigma_at_1m_m`` None ->
    :func:`predicted_depth_sigma_at_1m`)."""
    config = scenario.perception
    sigma = predicted_depth_sigma_at_1m(scenario.camera, scenario.noise)
    if config.goicp.depth_sigma_at_1m_m is None:
        goicp = dataclasses.replace(config.goicp, depth_sigma_at_1m_m=sigma)
        config = dataclasses.replace(config, goicp=goicp)
    if config.gicp.depth_sigma_at_1m_m is None:
        gicp = dataclasses.replace(config.gicp, depth_sigma_at_1m_m=sigma)
        config = dataclasses.replace(config, gicp=gicp)
    if config.preprocess.depth_sigma_at_1m_m is None:
        preprocess = dataclasses.replace(config.preprocess, depth_sigma_at_1m_m=sigma)
        config = dataclasses.replace(config, preprocess=preprocess)
    return config
