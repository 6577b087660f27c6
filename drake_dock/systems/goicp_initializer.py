"""GoIcpInitializer: global station-pose initialisation by GO-ICP with verification (5.2.1)
and a fit check (``pose_verification.check_fit``).

How it cooperates with :class:`~drake_dock.systems.gicp_tracker.GicpTracker` (both read the
preprocessor's ``station_cloud``):

* The initializer's output ``initial_pose`` is a :class:`StationPoseEstimate` held in its state,
  stamped with an ``initialization_id`` that grows with every new accepted solution.
* The tracker adopts an initial pose once (the first time it sees a new id), then refines its
  own estimate with GICP at >= 10 Hz; its ``station_pose_estimate`` output carries
  ``lost = True`` when tracking is lost.
* The initializer reads that estimate back (input ``tracking_status``) and runs GO-ICP when no
  valid pose exists yet, or when the tracker reports loss *of the latest initialisation* (so it
  does not re-run while the tracker has not yet adopted its newest solution).

Both outputs are state, so the loop has no direct feedthrough. GO-ICP runs in a periodic
unrestricted update event and only when needed. In simulation it runs in the update (in
simulated time it takes none). With ``realtime`` (hardware runs, paced to the wall clock) it runs
in a worker process: the update hands the cloud over and returns, and a later update adopts the
answer when it has come, so the loop's commands never wait for a registration.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from drake_dock.config.perception import PerceptionConfig, perception_config_problems
from drake_dock.config.world import ComputeConfig
from drake_dock.perception import goicp
from drake_dock.perception.distance_transform import cached_distance_transform
from drake_dock.perception.expected_cloud import station_scene
from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.perception.pose_verification import estimate_initial_pose
from drake_dock.perception.preprocess import StationCloud
from drake_dock.station.geometry import FRAME_HEIGHT_M
from drake_dock.util.worker_process import WorkerProcess


class GoIcpInitializer(LeafSystem):
    """Runs GO-ICP + verification + fit check when no valid pose exists or tracking is lost.

    .. pydrake_system::

        name: GoIcpInitializer
        input_ports:
        - station_cloud (StationCloud)
        - tracking_status (StationPoseEstimate from the tracker; optional)
        output_ports:
        - initial_pose (StationPoseEstimate, source "goicp")
    """

    def __init__(
        self,
        model_points_S: np.ndarray,
        config: PerceptionConfig | None = None,
        realtime: bool = False,
        compute: ComputeConfig | None = None,
        flip_after_s: float | None = None,
    ):
        """``compute`` (simulation): a registration's result appears its runtime after the
        update that started it: ``fixed_ms``, or the runtime estimated from its counted work
        times ``onboard_slowdown``. ``flip_after_s`` (the goicp_flip fault): the first
        registration started at or after that time returns its 180-degree twin about the
        station's face normal (:func:`face_normal_twin`), as the original GO-ICP does on a
        near-symmetric view; verification has passed it already."""
        super().__init__()
        self._flip_after_s = flip_after_s
        self._compute = compute or ComputeConfig()
        self._config = config or PerceptionConfig()
        _check(self._config)
        self._model = np.asarray(model_points_S, dtype=float).reshape(-1, 3)
        g = self._config.goicp
        # Built (or loaded from the disk cache) once, here, not in the first update.
        self._dt = cached_distance_transform(self._model, g.dt_grid_size, g.dt_extent_factor)
        goicp.warm_up()
        if not realtime:  # the fit check's ray-casting scene (~1 s once), not in an update;
            station_scene()  # a worker builds its own (initial_pose_of_cloud)
        self._worker = None
        self._pending: StationCloud | None = None  # the cloud whose registration is running
        if realtime:
            self._worker = WorkerProcess(
                functools.partial(initial_pose_of_cloud, self._model, g, self._config.verification),
                warm_up_args=(self._model[::50] + [1.5, 0.0, 0.0], np.eye(4)),
            )
        self._cloud = self.DeclareAbstractInputPort(
            "station_cloud", AbstractValue.Make(StationCloud())
        )
        self._status = self.DeclareAbstractInputPort(
            "tracking_status", AbstractValue.Make(StationPoseEstimate())
        )
        self._state = self.DeclareAbstractState(AbstractValue.Make(StationPoseEstimate()))
        # A result still being computed in simulated time: (estimate, time it appears [s]).
        self._computing = self.DeclareAbstractState(AbstractValue.Make(None))
        # Whether the goicp_flip fault has flipped its registration.
        self._flipped = self.DeclareAbstractState(AbstractValue.Make(False))
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            self._config.initializer_period_s, self._config.update_offset_s, self._update
        )
        self.DeclareAbstractOutputPort(
            "initial_pose",
            lambda: AbstractValue.Make(StationPoseEstimate()),
            self._output,
            prerequisites_of_calc={self.all_state_ticket(), self.time_ticket()},
        )
        if self._worker is not None:
            self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)

    def _initialize(self, context, state):
        """Wait for the worker; forget a registration of an earlier simulation still running."""
        self._worker.wait_ready()
        while self._worker.in_flight:
            self._worker.collect()
        self._pending = None

    def close(self) -> None:
        """Stop the worker process, if any (also done when the system is garbage-collected)."""
        if self._worker is not None:
            self._worker.close()

    def _needs_initialization(self, context, current: StationPoseEstimate) -> bool:
        if current.initialization_id == 0 or not current.valid:
            return True
        if not self._status.HasValue(context):
            return False
        status = self._status.Eval(context)
        return bool(status.lost) and status.initialization_id >= current.initialization_id

    def _output(self, context, output):
        computing = context.get_abstract_state(self._computing).get_value()
        if computing is not None and context.get_time() >= computing[1]:
            output.set_value(computing[0])
        else:
            output.set_value(context.get_abstract_state(self._state).get_value())

    def _compute_delay_s(self, result) -> float:
        if self._compute.fixed_ms > 0:
            return 1e-3 * self._compute.fixed_ms
        return result.estimated_runtime_s * self._compute.onboard_slowdown

    def _update(self, context, state):
        current = context.get_abstract_state(self._state).get_value()
        computing = context.get_abstract_state(self._computing).get_value()
        if computing is not None:  # simulation: a result appears at its time
            if context.get_time() < computing[1]:
                return
            current = computing[0]
            state.get_mutable_abstract_state(self._state).set_value(current)
            state.get_mutable_abstract_state(self._computing).set_value(None)
        if self._pending is not None:  # realtime: a registration is running in the worker
            if self._worker.answer_ready():
                cloud, self._pending = self._pending, None
                result = self._fault_flip(context, state, self._worker.collect())
                estimate = self._estimate(current, cloud, result)
                state.get_mutable_abstract_state(self._state).set_value(estimate)
            return
        if not self._needs_initialization(context, current):
            return
        cloud = self._cloud.Eval(context)
        if not cloud.valid:
            estimate = dataclasses.replace(
                current, valid=False, note=f"no station cloud: {cloud.reason}"
            )
            state.get_mutable_abstract_state(self._state).set_value(estimate)
            return
        if self._worker is not None:
            self._worker.submit(cloud.points_W, cloud.X_WO, cloud.sampling)
            self._pending = cloud
            return
        result = estimate_initial_pose(
            cloud.points_W,
            cloud.X_WO,
            self._model,
            self._config.goicp,
            self._config.verification,
            distance_transform=self._dt,
            sampling=cloud.sampling,
        )
        result = self._fault_flip(context, state, result)
        estimate = self._estimate(current, cloud, result)
        delay = self._compute_delay_s(result)
        if delay > 0:
            available = context.get_time() + delay
            state.get_mutable_abstract_state(self._computing).set_value((estimate, available))
        else:
            state.get_mutable_abstract_state(self._state).set_value(estimate)

    def _fault_flip(self, context, state, result):
        """``result``, or its twin when the goicp_flip fault is due (once)."""
        due = self._flip_after_s is not None and context.get_time() >= self._flip_after_s
        if not due or result.X_WS is None or context.get_abstract_state(self._flipped).get_value():
            return result
        state.get_mutable_abstract_state(self._flipped).set_value(True)
        return dataclasses.replace(result, X_WS=face_normal_twin(result.X_WS))

    def _estimate(self, current, cloud: StationCloud, result) -> StationPoseEstimate:
        """The estimate after an initialisation ``result`` on ``cloud``: a new accepted pose, or
        the current one marked not valid with the reason."""
        attempts = current.goicp_attempts + result.attempts
        registrations = current.registrations + 1
        flips = current.rejected_flips + result.rejected_flips
        fits = current.rejected_fits + result.rejected_fits
        if result.X_WS is None:
            return dataclasses.replace(
                current,
                valid=False,
                goicp_attempts=attempts,
                registrations=registrations,
                rejected_flips=flips,
                rejected_fits=fits,
                goicp_runtime_s=result.runtime_s,
                note=result.note,
            )
        return StationPoseEstimate(
            X_WS=RigidTransform(result.X_WS),
            fitness=result.fit.fitness,
            inlier_rmse_m=result.fit.inlier_rmse_m,
            converged=bool(result.goicp.converged),
            valid=True,
            timestamp_s=cloud.timestamp_s,
            source="goicp",
            initialization_id=current.initialization_id + 1,
            goicp_runtime_s=result.runtime_s,
            goicp_attempts=attempts,
            registrations=registrations,
            rejected_flips=flips,
            rejected_fits=fits,
        )


def face_normal_twin(X_WS: np.ndarray) -> np.ndarray:
    """The station pose (4x4) turned 180 degrees about its face normal (its +x) through the
    frame's centre: the twin a 2-fold symmetric view leaves GO-ICP with (upside down, same
    floor position and heading)."""
    X_twin = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.0, 0.0, FRAME_HEIGHT_M])
    return np.asarray(X_WS, dtype=float) @ X_twin.GetAsMatrix4()


def _check(config: PerceptionConfig) -> None:
    problems = perception_config_problems(config)
    if problems:
        raise ValueError("perception config: " + "; ".join(problems))


_worker_distance_transforms: dict = {}


def initial_pose_of_cloud(
    model_points_S, goicp_config, verification_config, points_W, X_WO, sampling=None
):
    """:func:`estimate_initial_pose` in a worker process, with the model's distance transform
    built (or read from the disk cache) once per worker."""
    key = (id(model_points_S), goicp_config.dt_grid_size, goicp_config.dt_extent_factor)
    if key not in _worker_distance_transforms:
        _worker_distance_transforms[key] = cached_distance_transform(
            model_points_S, goicp_config.dt_grid_size, goicp_config.dt_extent_factor
        )
        goicp.warm_up()
        station_scene()
    return estimate_initial_pose(
        points_W,
        X_WO,
        model_points_S,
        goicp_config,
        verification_config,
        distance_transform=_worker_distance_transforms[key],
        sampling=sampling,
    )
