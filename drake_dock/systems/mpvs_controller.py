"""MpvsController: the MPVS controller (5.18)-(5.19) as a LeafSystem (thin wrapper of
:class:`drake_dock.control.mpvs_policy.MpvsPolicy`, or of a baseline policy)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_dock.config.control import ControlConfig
from drake_dock.config.world import ComputeConfig
from drake_dock.control.baselines import make_policy
from drake_dock.control.mpvs_policy import (
    STATUS_IDLE,
    ControlOutput,
    MpvsPolicy,
    counted_runtime_s,
    wall_clock_runtime_s,
)
from drake_dock.control.supervisor_logic import station_xy_yaw_from_estimate
from drake_dock.control.thruster_reallocation import allocate_around, command_bounds
from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.systems.thruster_monitor import fault_from_vector
from drake_dock.vehicle.dynamics import VehicleParams


@dataclass
class ControllerState:
    """What the controller keeps between updates: the held command, the warm start and the
    facts of the latest update that its outputs report."""

    # Command u (4, in [-1, 1]) of the latest update, in effect from effective_s [s]; before
    # that the previous one (a solve takes simulated time: compute.onboard_slowdown/fixed_ms).
    u: np.ndarray = field(default_factory=lambda: np.zeros(4))
    u_previous: np.ndarray = field(default_factory=lambda: np.zeros(4))
    effective_s: float = 0.0
    # The plan U (N, 4) of the latest update (warm start) and that update's time [s] (None:
    # no plan yet).
    plan: np.ndarray | None = None
    plan_time_s: float | None = None
    # Consecutive failed updates; solve time [ms]; MpvsPolicy status code; FOV slack [m].
    failures: int = 0
    solve_time_ms: float = 0.0
    status: int = STATUS_IDLE
    fov_slack: float = 0.0
    # Predicted planar states of the plan (N + 1, 6).
    trajectory: np.ndarray | None = None
    # The last valid station pose estimate (x, y, yaw; None: none yet). The station does not
    # move in the map: while the tracker has lost it (the supervisor's pose_lost_timeout_s
    # decides when that ends the attempt) the controller flies on it.
    last_station: np.ndarray | None = None
    # features_time input as of the latest update [s] (-1 unknown).
    features_time: float = -1.0
    # The latest solve was slowed by a solver_stall fault: the solver is busy until effective_s
    # (the updates before then are skipped).
    stalled: bool = False


class MpvsController(LeafSystem):
    """Periodic (ControlConfig.period_s, 15 Hz) MPVS update; zero-order hold on the command.

    .. pydrake_system::

        name: MpvsController
        input_ports:
        - robot_state (6: x, y, yaw, vx, vy, omega)
        - station_pose_estimate (StationPoseEstimate)
        - features_px (8: u1, v1, ..., u4, v4 [px])
        - depths (4 [m])
        - features_valid (4: 1 = valid)
        - weights (2: w_p, w_s)
        - reference (6: planar pose + velocity)
        - phase (1: supervisor Phase code)
        - features_time (1, optional: capture time of the frame behind features_px [s])
        - thruster_fault (3, optional: the ThrusterMonitor's; the commands fly around it)
        output_ports:
        - thrust_command (4, in [-1, 1])
        - predicted_trajectory ((N + 1) * 6: planar states of the plan, row-major)
        - predicted_twist (3: vx, vy, omega of the plan one step ahead)
        - solve_time_ms (1)
        - solver_status (1: 0 ok, 1 failed, 2 over time, 3 bad input, 4 idle)
        - solver_failures (1: consecutive failures)
        - fov_slack (1: FOV cone violation (5.5) of the current state [m])
        - features_time (1: features_time as of the latest update, -1 unknown: which frame the
          command was computed from, for frame-to-command latency)

    All results are a :class:`ControllerState` in abstract state, written by the periodic update;
    outputs only copy. In ABORT and DOCKED the command is zero (but for the cancellation of a
    stuck-on thruster, :func:`drake_dock.control.thruster_reallocation.allocate_around`; the
    policy plans within its command_bounds). ``policy`` may be any object
    with the MpvsPolicy ``step`` interface (e.g.
    :class:`drake_dock.control.baselines.BaselinePolicy`).
    """

    def __init__(
        self,
        control: ControlConfig,
        vehicle: VehicleParams,
        K: np.ndarray,
        policy=None,
        compute: ComputeConfig | None = None,
        counted_runtime: bool = False,
        faults=(),
    ):
        """``compute``: a solve's command takes effect its runtime after the update (fixed_ms, or
        the runtime times onboard_slowdown); ``counted_runtime``: runtimes come from counted
        work (simulation) instead of the wall clock (hardware). ``faults``: the episode's
        DrawnFaults; a ``solver_stall {extra_ms}`` adds its time to every solve that starts
        while it lasts (the command of such a solve takes effect that much later, and the
        ticks that fall while it runs are skipped: one solver)."""
        super().__init__()
        self._cfg = control
        self._compute = compute or ComputeConfig()
        self._stalls = tuple(f for f in faults if f.kind == "solver_stall")
        runtime = counted_runtime_s if counted_runtime else wall_clock_runtime_s
        self._policy = (
            policy if policy is not None else MpvsPolicy(control, vehicle, K, runtime_s=runtime)
        )
        self._N = N = int(control.horizon_steps)
        self._state_port = self.DeclareVectorInputPort("robot_state", 6)
        self._station = self.DeclareAbstractInputPort(
            "station_pose_estimate", AbstractValue.Make(StationPoseEstimate())
        )
        self._features = self.DeclareVectorInputPort("features_px", 8)
        self._depths = self.DeclareVectorInputPort("depths", 4)
        self._valid = self.DeclareVectorInputPort("features_valid", 4)
        self._weights = self.DeclareVectorInputPort("weights", 2)
        self._reference = self.DeclareVectorInputPort("reference", 6)
        self._phase = self.DeclareVectorInputPort("phase", 1)
        self._features_time = self.DeclareVectorInputPort("features_time", 1)
        self._thruster = self.DeclareVectorInputPort("thruster_fault", 3)
        self._state = self.DeclareAbstractState(
            AbstractValue.Make(ControllerState(trajectory=np.zeros((N + 1, 6))))
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(control.period_s, 0.0, self._update)
        delayed = self._compute.fixed_ms > 0 or self._compute.onboard_slowdown > 0
        delayed = delayed or bool(self._stalls)
        ticket = {self.abstract_state_ticket(self._state)}
        if delayed:  # the command in effect depends on the time since the update
            self.DeclareVectorOutputPort(
                "thrust_command",
                4,
                self._calc_delayed_command,
                prerequisites_of_calc={*ticket, self.time_ticket()},
            )
        for name, size, value in (
            *([] if delayed else [("thrust_command", 4, lambda held: held.u)]),
            ("predicted_trajectory", 6 * (N + 1), lambda held: held.trajectory.reshape(-1)),
            ("predicted_twist", 3, lambda held: held.trajectory[min(1, N), 3:6]),
            ("solve_time_ms", 1, lambda held: [held.solve_time_ms]),
            ("solver_status", 1, lambda held: [float(held.status)]),
            ("solver_failures", 1, lambda held: [float(held.failures)]),
            ("fov_slack", 1, lambda held: [held.fov_slack]),
            ("features_time", 1, lambda held: [held.features_time]),
        ):
            self.DeclareVectorOutputPort(
                name,
                size,
                self._make_output(value),
                prerequisites_of_calc={self.abstract_state_ticket(self._state)},
            )

    def _held(self, context) -> ControllerState:
        return context.get_abstract_state(self._state).get_value()

    def _calc_delayed_command(self, context, output: BasicVector):
        held = self._held(context)
        output.SetFromVector(held.u if context.get_time() >= held.effective_s else held.u_previous)

    def _compute_delay_s(self, t: float) -> float:
        """Simulated time of the computation of the update at ``t`` [s], stalls included."""
        stall = sum(f.extra_s for f in self._stalls if f.active(t))
        if self._compute.fixed_ms > 0:
            return 1e-3 * self._compute.fixed_ms + stall
        runtime = getattr(self._policy, "last_runtime_s", 0.0)
        return runtime * self._compute.onboard_slowdown + stall

    def _make_output(self, value):
        def calc(context, output: BasicVector):
            output.SetFromVector(value(self._held(context)))

        return calc

    def _update(self, context, state):
        old = self._held(context)
        if old.stalled and context.get_time() < old.effective_s:
            return  # the solver is still busy with a stalled solve: this tick is skipped
        policy = self._policy
        # The policy's warm start and failure count live in this system's state.
        if hasattr(policy, "U_prev"):
            policy.U_prev = np.zeros((self._N, 4)) if old.plan is None else old.plan.copy()
            policy.last_time = old.plan_time_s
        policy.failures = old.failures
        fault = None
        if self._thruster.HasValue(context):
            fault = fault_from_vector(self._thruster.Eval(context))
        policy.u_lower, policy.u_upper = command_bounds(fault) if fault else (None, None)
        station = station_xy_yaw_from_estimate(self._station.Eval(context), finite_only=False)
        if station is None:
            station = old.last_station
        out: ControlOutput = policy.step(
            context.get_time(),
            self._state_port.Eval(context),
            station,
            self._features.Eval(context),
            self._depths.Eval(context),
            self._valid.Eval(context) > 0.5,
            self._weights.Eval(context),
            self._reference.Eval(context),
            int(round(self._phase.Eval(context)[0])),
        )
        features_time = old.features_time
        if self._features_time.HasValue(context):
            features_time = float(self._features_time.Eval(context)[0])
        t = context.get_time()
        in_effect = old.u if t >= old.effective_s else old.u_previous
        new = ControllerState(
            u=allocate_around(np.clip(np.nan_to_num(out.u), -1.0, 1.0), fault),
            u_previous=in_effect,
            effective_s=t + self._compute_delay_s(t),
            stalled=any(f.active(t) for f in self._stalls),
            plan=np.nan_to_num(out.U_plan).reshape(self._N, 4),
            plan_time_s=getattr(policy, "last_time", None),
            failures=int(out.consecutive_failures),
            solve_time_ms=float(out.solve_time_ms),
            status=int(out.status),
            fov_slack=float(out.fov_slack),
            trajectory=np.nan_to_num(out.Z_pred[:, :6]),
            features_time=features_time,
            last_station=station_to_keep(station, old.last_station),
        )
        state.get_mutable_abstract_state(self._state).set_value(new)


def station_to_keep(station, last):
    """The station pose to keep for updates without an estimate: this one when finite."""
    if station is None or not np.all(np.isfinite(station)):
        return last
    return np.array(station, dtype=float)


def make_controller(
    control: ControlConfig,
    vehicle: VehicleParams,
    K: np.ndarray,
    compute: ComputeConfig | None = None,
    counted_runtime: bool = False,
    faults=(),
):
    """The controller of ``control.controller``: MPVS (this OCP), or the IBVS / PBVS baseline
    policy (:mod:`drake_dock.control.baselines`) behind the same ports."""
    policy = None if control.controller == "mpvs" else make_policy(control, vehicle, K)
    return MpvsController(control, vehicle, K, policy, compute, counted_runtime, faults)
