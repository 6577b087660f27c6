"""GicpTracker: station-pose tracking by GICP at >= 10 Hz (5.2.2), and the estimator's wiring.

Each update refines the last estimate against the newest station cloud (from
:class:`~drake_dock.systems.point_cloud_preprocessor.PointCloudPreprocessor`), using the visible
model from the camera pose (:mod:`drake_dock.perception.gicp`). A new initial pose from
:class:`~drake_dock.systems.goicp_initializer.GoIcpInitializer` is adopted once, by its id.

Loss detection: an update is *bad* when the station cloud is invalid, GICP's fitness is below
``min_fitness``, or the refined pose jumped farther than the station can move relative to the
robot since the last good update (``max_speed_m_s``, ``max_yaw_rate_deg_s``). After
``max_bad_updates`` bad updates in a row the estimate turns invalid with ``lost = True`` (a
re-initialisation request the initializer answers). Until then the last good estimate is kept
(valid, ageing). Good estimates are low-pass filtered in the map frame (the station is fixed
there): :func:`blend_poses` with weight 1 - exp(-dt / smoothing_time_constant_s), starting from
the first GICP result after an initialisation.

:func:`add_station_pose_estimator` wires preprocessor -> initializer <-> tracker into a builder.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from drake_dock.config.perception import PerceptionConfig, perception_config_problems
from drake_dock.perception.gicp import GicpModel, refine
from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.perception.preprocess import StationCloud


@dataclasses.dataclass
class TrackerState:
    """The tracker's abstract state."""

    estimate: StationPoseEstimate = dataclasses.field(default_factory=StationPoseEstimate)
    # Initial-pose id adopted last (0: none yet).
    adopted_id: int = 0
    # Bad updates in a row, and the time of the last good one [s].
    bad_updates: int = 0
    last_good_s: float = -math.inf
    # GICP wall-clock time of the last update [s].
    last_runtime_s: float = math.nan
    # Whether the estimate already holds a GICP result (the filter starts from the first one,
    # not from the coarser GO-ICP pose).
    filtering: bool = False


def blend_poses(X_a: np.ndarray, X_b: np.ndarray, alpha: float) -> np.ndarray:
    """Pose a fraction ``alpha`` of the way from X_a to X_b (lerp of position, slerp of
    rotation); alpha = 1 gives X_b."""
    from scipy.spatial.transform import Rotation, Slerp

    alpha = float(min(1.0, max(0.0, alpha)))
    out = np.eye(4)
    out[:3, 3] = (1.0 - alpha) * X_a[:3, 3] + alpha * X_b[:3, 3]
    rotations = Rotation.from_matrix(np.stack([X_a[:3, :3], X_b[:3, :3]]))
    out[:3, :3] = Slerp([0.0, 1.0], rotations)([alpha]).as_matrix()[0]
    return out


def smoothing_weight(dt: float, time_constant_s: float) -> float:
    """Weight of a new estimate in the tracker's low-pass filter (1 when filtering is off)."""
    if time_constant_s <= 0.0 or not math.isfinite(dt):
        return 1.0
    return 1.0 - math.exp(-max(dt, 0.0) / time_constant_s)


def plausible_motion(
    X_prev: np.ndarray,
    X_new: np.ndarray,
    dt: float,
    max_speed: float,
    max_yaw_rate_deg: float,
    period_s: float,
) -> bool:
    """True if the station estimate moved no farther than physically possible in dt."""
    dt = max(dt, period_s)  # allow at least one update period of motion
    dp = float(np.linalg.norm(X_new[:3, 3] - X_prev[:3, 3]))
    R = X_prev[:3, :3].T @ X_new[:3, :3]
    angle = math.degrees(math.acos(min(1.0, max(-1.0, (np.trace(R) - 1.0) / 2.0))))
    return dp <= max_speed * dt and angle <= max_yaw_rate_deg * dt


class GicpTracker(LeafSystem):
    """Refines the station pose with GICP every ``tracking_period_s``.

    .. pydrake_system::

        name: GicpTracker
        input_ports:
        - station_cloud (StationCloud)
        - initial_pose (StationPoseEstimate from GoIcpInitializer)
        output_ports:
        - station_pose_estimate (StationPoseEstimate, source "gicp" or "goicp")
    """

    def __init__(self, model: GicpModel, K: np.ndarray, config: PerceptionConfig | None = None):
        super().__init__()
        self._config = config or PerceptionConfig()
        _check(self._config)
        self._model = model
        self._K = np.asarray(K, dtype=float).copy()
        self._cloud = self.DeclareAbstractInputPort(
            "station_cloud", AbstractValue.Make(StationCloud())
        )
        self._initial = self.DeclareAbstractInputPort(
            "initial_pose", AbstractValue.Make(StationPoseEstimate())
        )
        self._state = self.DeclareAbstractState(AbstractValue.Make(TrackerState()))
        period = self._config.tracking_period_s
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period, self._config.update_offset_s, self._update
        )
        self.DeclareAbstractOutputPort(
            "station_pose_estimate",
            lambda: AbstractValue.Make(StationPoseEstimate()),
            self._output,
            prerequisites_of_calc={self.abstract_state_ticket(self._state)},
        )

    def _output(self, context, output):
        output.set_value(context.get_abstract_state(self._state).get_value().estimate)

    def _update(self, context, state):
        old: TrackerState = context.get_abstract_state(self._state).get_value()
        new = dataclasses.replace(old)
        t = context.get_time()
        initial = self._initial.Eval(context)
        if initial.valid and initial.initialization_id > old.adopted_id:
            new.estimate = dataclasses.replace(initial, lost=False, note="adopted GO-ICP pose")
            new.adopted_id = initial.initialization_id
            new.filtering = False
            new.bad_updates = 0
            new.last_good_s = t
        if new.adopted_id == 0:
            state.get_mutable_abstract_state(self._state).set_value(new)
            return  # nothing to track yet
        if new.estimate.lost:
            state.get_mutable_abstract_state(self._state).set_value(new)
            return  # waiting for a re-initialisation
        cloud = self._cloud.Eval(context)
        g = self._config.gicp
        note = ""
        good = False
        if cloud.valid:
            X_WS_prev = new.estimate.X_WS.GetAsMatrix4()
            result = refine(
                cloud.tracking_points_W,
                self._model,
                np.linalg.inv(X_WS_prev),
                g,
                view=(cloud.X_WO, self._K),
                tracking=new.filtering,
            )
            new.last_runtime_s = result.runtime_s
            X_WS = np.linalg.inv(result.X_SW)
            if result.fitness < g.min_fitness:
                note = f"fitness {result.fitness:.2f} < {g.min_fitness:.2f}"
            elif not plausible_motion(
                X_WS_prev,
                X_WS,
                t - new.last_good_s,
                g.max_speed_m_s,
                g.max_yaw_rate_deg_s,
                self._config.tracking_period_s,
            ):
                note = "implausible jump"
            else:
                good = True
                if new.filtering:
                    alpha = smoothing_weight(t - new.last_good_s, g.smoothing_time_constant_s)
                    X_WS = blend_poses(X_WS_prev, X_WS, alpha)
                new.filtering = True
                new.estimate = dataclasses.replace(
                    new.estimate,
                    X_WS=RigidTransform(X_WS),
                    fitness=result.fitness,
                    inlier_rmse_m=result.inlier_rmse_m,
                    converged=result.converged,
                    valid=True,
                    timestamp_s=cloud.timestamp_s,
                    source="gicp",
                    lost=False,
                    note="",
                )
        else:
            note = f"no station cloud: {cloud.reason}"
        if good:
            new.bad_updates = 0
            new.last_good_s = t
        else:
            new.bad_updates += 1
            lost = new.bad_updates >= g.max_bad_updates
            new.estimate = dataclasses.replace(new.estimate, valid=not lost, lost=lost, note=note)
        state.get_mutable_abstract_state(self._state).set_value(new)

    def last_runtime_s(self, root_context) -> float:
        """GICP wall-clock time of the latest update [s]."""
        context = self.GetMyContextFromRoot(root_context)
        return context.get_abstract_state(self._state).get_value().last_runtime_s


def add_station_pose_estimator(
    builder, scenario, depth_image_port, robot_state_port, systems: dict | None = None
):
    """Add PointCloudPreprocessor -> GoIcpInitializer <-> GicpTracker to ``builder``.

    ``depth_image_port`` (ImageDepth32F) and ``robot_state_port`` (6) are output ports in the
    builder. Returns (station_pose_estimate port, station_cloud port, initializer); the
    initializer answers ``goicp_runtime_s(root_context)``. Systems are named
    ``point_cloud_preprocessor``, ``goicp_initializer`` and ``gicp_tracker`` (and stored in
    ``systems`` if given).
    """
    from drake_dock.perception.gicp import station_gicp_model, station_registration_cloud
    from drake_dock.systems.goicp_initializer import GoIcpInitializer
    from drake_dock.systems.point_cloud_preprocessor import PointCloudPreprocessor

    config = scenario.perception
    K = scenario.camera.intrinsics()
    preprocess = config.preprocess
    if config.voxel_size_m != PerceptionConfig().voxel_size_m:
        preprocess = dataclasses.replace(preprocess, voxel_size_m=config.voxel_size_m)
    preprocessor = builder.AddSystem(PointCloudPreprocessor(K, preprocess, scenario.seed))
    initializer = builder.AddSystem(
        GoIcpInitializer(station_registration_cloud(config.model_spacing_m)[0], config)
    )
    tracker = builder.AddSystem(
        GicpTracker(
            station_gicp_model(config.gicp.model_spacing_m, config.gicp.covariance_neighbours),
            K,
            config,
        )
    )
    for system, name in (
        (preprocessor, "point_cloud_preprocessor"),
        (initializer, "goicp_initializer"),
        (tracker, "gicp_tracker"),
    ):
        system.set_name(name)
        if systems is not None:
            systems[name] = system
    builder.Connect(depth_image_port, preprocessor.GetInputPort("depth_image"))
    builder.Connect(robot_state_port, preprocessor.GetInputPort("robot_state"))
    cloud = preprocessor.GetOutputPort("station_cloud")
    builder.Connect(cloud, initializer.GetInputPort("station_cloud"))
    builder.Connect(cloud, tracker.GetInputPort("station_cloud"))
    builder.Connect(initializer.GetOutputPort("initial_pose"), tracker.GetInputPort("initial_pose"))
    estimate = tracker.GetOutputPort("station_pose_estimate")
    builder.Connect(estimate, initializer.GetInputPort("tracking_status"))
    return estimate, cloud, initializer


def _check(config: PerceptionConfig) -> None:
    problems = perception_config_problems(config)
    if problems:
        raise ValueError("perception config: " + "; ".join(problems))
