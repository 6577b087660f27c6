"""GicpTracker: station-pose tracking by GICP at >= 10 Hz (5.2.2), and the estimator's wiring.

Each update refines the last estimate against the newest station cloud (from
:class:`~drake_dock.systems.point_cloud_preprocessor.PointCloudPreprocessor`), using the visible
model from the camera pose (:mod:`drake_dock.perception.gicp`). A new initial pose from
:class:`~drake_dock.systems.goicp_initializer.GoIcpInitializer` is adopted once, by its id.

Loss detection: an update is *bad* when the station cloud is invalid, GICP's fitness is below
``min_fitness``, the refined pose jumped farther than the station can move relative to the
robot since the last good update (``max_speed_m_s``, ``max_yaw_rate_deg_s``), or it is tilted
more than ``verification.floor_tilt_deg`` from the map's up: the station stands on the robot's
floor, and every reader of the estimate uses its planar part only (an upside-down twin can fit
the face well: fitness 0.63 against a gate of 0.5, the goicp_flip fault's test). After
``max_bad_updates`` bad updates in a row the estimate turns invalid with ``lost = True`` (a
re-initialisation request the initializer answers). Until then the last good estimate is kept
(valid, ageing). Good estimates are low-pass filtered in the map frame (the station is fixed
there): :func:`blend_poses` with weight 1 - exp(-dt / smoothing_time_constant_s), starting from
the first GICP result after an initialisation.

:func:`add_station_pose_estimator` wires preprocessor -> initializer <-> tracker into a builder.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from scipy.spatial.transform import Rotation, Slerp

from drake_dock.config.perception import PerceptionConfig, perception_config_problems
from drake_dock.perception.features import X_WO_from_robot_pose
from drake_dock.perception.gicp import (
    refine,
    refine_against_station,
    station_gicp_model_cached,
    station_registration_cloud,
)
from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.perception.pose_verification import off_the_floor
from drake_dock.perception.preprocess import StationCloud
from drake_dock.util.worker_process import WorkerProcess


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
    # Timestamp of the last station cloud refined against [s] (a cloud is refined once).
    last_cloud_s: float = -math.inf
    # Pipelined: the refinement handed to the worker and not applied yet.
    pending: RefineRequest | None = None


@dataclasses.dataclass(frozen=True)
class RefineRequest:
    """What a refinement started from: when, on which cloud, from which estimate."""

    # Time of the update that started it [s]; the result counts as of this time.
    t: float
    cloud_timestamp_s: float
    # The estimate X_WS (4x4) it started from.
    X_WS_prev: np.ndarray
    # Whether that estimate already held a GICP result (tracking refinement, filtered).
    tracking: bool


def blend_poses(X_a: np.ndarray, X_b: np.ndarray, alpha: float) -> np.ndarray:
    """Pose a fraction ``alpha`` of the way from X_a to X_b (lerp of position, slerp of
    rotation); alpha = 1 gives X_b."""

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

    def __init__(
        self, K: np.ndarray, config: PerceptionConfig | None = None, realtime: bool = False
    ):
        """``realtime`` (hardware runs, pipelined only): an update never waits for the worker;
        a refinement still running is applied at a later update, and the worker is not niced."""
        super().__init__()
        self._realtime = bool(realtime)
        self._config = config or PerceptionConfig()
        _check(self._config)
        self._K = np.asarray(K, dtype=float).copy()
        g = self._config.gicp
        self._model = functools.partial(
            station_gicp_model_cached, g.model_spacing_m, g.covariance_neighbours
        )
        self._worker = None
        if self._config.pipelined:
            # The warm-up builds the model and compiles the kernels before the first update.
            self._worker = WorkerProcess(
                functools.partial(
                    refine_against_station, g.model_spacing_m, g.covariance_neighbours, g, self._K
                ),
                warm_up_args=_warm_up_refinement(g.model_spacing_m),
                niceness=0 if realtime else 10,
            )
        else:
            # Built now, not in the first update; the views of earlier trackers in this process
            # forgotten (GicpModel.visible_model reuses the nearest kept one).
            self._model().forget_visible_models()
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
        if self._worker is not None:
            self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclareAbstractOutputPort(
            "station_pose_estimate",
            lambda: AbstractValue.Make(StationPoseEstimate()),
            self._output,
            prerequisites_of_calc={self.abstract_state_ticket(self._state)},
        )

    def _output(self, context, output):
        output.set_value(context.get_abstract_state(self._state).get_value().estimate)

    def _initialize(self, context, state):
        """Wait for the worker; forget a refinement of an earlier simulation still in flight."""
        self._worker.wait_ready()
        while self._worker.in_flight:
            self._worker.collect()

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
            new.pending = self._drop_pending(new.pending)  # it started from the old estimate
        if new.adopted_id == 0 or new.estimate.lost:
            # Nothing to track yet, or waiting for a re-initialisation.
            new.pending = self._drop_pending(new.pending)
            state.get_mutable_abstract_state(self._state).set_value(new)
            return
        if new.pending is not None:  # pipelined: the refinement handed over last update
            if self._realtime and not self._worker.answer_ready():
                state.get_mutable_abstract_state(self._state).set_value(new)
                return  # still running: apply it at a later update, hand over nothing new
            self._apply(new, self._worker.collect(), new.pending)
            new.pending = None
        cloud = self._cloud.Eval(context)
        if not cloud.valid:
            self._count_bad(new, f"no station cloud: {cloud.reason}")
        elif cloud.timestamp_s != old.last_cloud_s:
            request = RefineRequest(
                t, cloud.timestamp_s, new.estimate.X_WS.GetAsMatrix4(), new.filtering
            )
            args = (cloud.tracking_points_W, np.linalg.inv(request.X_WS_prev), cloud.X_WO)
            new.last_cloud_s = cloud.timestamp_s
            if self._worker is None:
                self._apply(new, self._refine(*args, request.tracking), request)
            else:
                self._worker.submit(*args, request.tracking)
                new.pending = request
        state.get_mutable_abstract_state(self._state).set_value(new)

    def _refine(self, points_W, X_SW_init, X_WO, tracking: bool):
        return refine(
            points_W, self._model(), X_SW_init, self._config.gicp, (X_WO, self._K), tracking
        )

    def _drop_pending(self, pending):
        if pending is not None:
            self._worker.collect()
        return None

    def _apply(self, new: TrackerState, result, request: RefineRequest) -> None:
        """Accept or reject the refinement of ``request`` (5.2.2 loss detection) into ``new``."""
        g = self._config.gicp
        new.last_runtime_s = result.runtime_s
        X_WS = np.linalg.inv(result.X_SW)
        t = request.t
        if result.fitness < g.min_fitness:
            self._count_bad(new, f"fitness {result.fitness:.2f} < {g.min_fitness:.2f}")
            return
        tilted = off_the_floor(X_WS, self._config.verification)
        if tilted:
            self._count_bad(new, tilted)
            return
        # The first refinement of an adopted GO-ICP pose may move it by that pose's own error
        # (several cm, several deg at range); only tracking updates must move plausibly.
        if request.tracking and not plausible_motion(
            request.X_WS_prev,
            X_WS,
            t - new.last_good_s,
            g.max_speed_m_s,
            g.max_yaw_rate_deg_s,
            self._config.tracking_period_s,
        ):
            self._count_bad(new, "implausible jump")
            return
        if request.tracking:
            alpha = smoothing_weight(t - new.last_good_s, g.smoothing_time_constant_s)
            X_WS = blend_poses(new.estimate.X_WS.GetAsMatrix4(), X_WS, alpha)
        new.filtering = True
        new.estimate = dataclasses.replace(
            new.estimate,
            X_WS=RigidTransform(X_WS),
            fitness=result.fitness,
            inlier_rmse_m=result.inlier_rmse_m,
            converged=result.converged,
            valid=True,
            timestamp_s=request.cloud_timestamp_s,
            source="gicp",
            lost=False,
            note="",
        )
        new.bad_updates = 0
        new.last_good_s = t

    def _count_bad(self, new: TrackerState, note: str) -> None:
        new.bad_updates += 1
        lost = new.bad_updates >= self._config.gicp.max_bad_updates
        new.estimate = dataclasses.replace(new.estimate, valid=not lost, lost=lost, note=note)

    def close(self) -> None:
        """Stop the worker process, if any (also done when the system is garbage-collected)."""
        if self._worker is not None:
            self._worker.close()

    def last_runtime_s(self, root_context) -> float:
        """GICP wall-clock time of the latest update [s]."""
        context = self.GetMyContextFromRoot(root_context)
        return context.get_abstract_state(self._state).get_value().last_runtime_s


def _warm_up_refinement(spacing_m: float) -> tuple:
    """Arguments of one refinement (the station's own cloud, seen from 1.5 m in front) that
    builds the model and compiles the kernels in the worker."""

    points = station_registration_cloud(max(spacing_m, 0.01))[0]
    X_WO = X_WO_from_robot_pose((1.5, 0.0, 0.0)).GetAsMatrix4()
    return points, np.eye(4), X_WO, False, True  # (tracking False, warm_up True)


def _check(config: PerceptionConfig) -> None:
    problems = perception_config_problems(config)
    if problems:
        raise ValueError("perception config: " + "; ".join(problems))
