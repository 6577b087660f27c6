"""Docking supervisor logic: SEARCH -> ALIGN -> DOCK -> DOCKED, with brake, retreat and retry.

* SEARCH: no verified station pose yet. Hold the position on odometry for ``search_settle_s``
  (GO-ICP may be running on the current view), then turn in place in steps of
  ``search_step_deg`` at ``search_rate_deg_s`` (towards the last known station, if any),
  looking after each step until GO-ICP has registered a cloud taken there, until a verified
  pose arrives (-> ALIGN), or end after ``search_budget_s`` (station_not_found: brake, ABORT).
* ALIGN (PBVS): reference = the aligned pose, ``align_standoff_m`` in front of the docked pose
  along the station's +x, from the pose estimate.
* DOCK (hybrid): reference = the intermediate pose between the aligned and the docked pose (6.1.2),
  then the docked pose once the robot is within ``intermediate_tolerance_m`` of it or has passed it
  along the docking axis. ``features_min_valid`` (3) fiducials suffice.
* DOCKED: from the estimate, cones mated (lateral, yaw, gap, speed within the scenario's
  DockingTolerances, the judge's) for their dwell. Final.
* A failure in ALIGN/DOCK (features lost, pose lost, solver failures, FOV slack, stale camera, a
  missed mating: touching but not mated for ``missed_mating_timeout_s``, or near the seat but
  off its axis or heading beyond ``seat_approach_max_*``, a DOCK attempt longer
  than ``dock_timeout_s``) -> BRAKE: the controller stops the robot on odometry. At rest, with
  attempts left (``recovery.max_attempts`` tries in all), RETREAT to the aligned pose of the last
  known station (the FOV constraint re-acquires it), then ALIGN (or SEARCH when the estimate is
  gone) and a new attempt; without attempts left, or for a final reason (station_not_found),
  ABORT at rest.
* Outside DOCK, closing on what the depth camera last saw of the station faster than it could
  stop before it (``proximity_*``; control/proximity.py) is a failure too (station_proximity:
  BRAKE): a wrong estimate must not fly the robot into the station.
* The mission's budget (``recovery.mission_budget_s``) spent in any phase: BRAKE, then ABORT
  at rest, reason mission_timeout (an episode's time limit no longer finds the robot moving).
* ABORT (final; zero thrust): after BRAKE, or at once when the odometry is stale (nothing to
  brake on in closed loop; the blind brake, systems/blind_brake.py, then cancels the
  dead-reckoned momentum once, within recovery.blind_brake_max_s).
* A thruster declared stuck (control/thruster_monitor.py): stuck off, the controller flies
  around it (control/thruster_reallocation.py) and the attempt goes on; stuck on, BRAKE (the
  controller cancels it with its opposite) and ABORT at rest, reason thruster_failure, the
  cancellation held.

The thesis's own code has none of this (it stops on the first failure); the retry follows the
docking stacks of practice (Nav2's docking server: back to the staging pose, ``max_retries``).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from drake_dock.config.control import SupervisorConfig
from drake_dock.config.world import RecoveryConfig
from drake_dock.control.proximity import closing_too_fast
from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.station.docking import DockingTolerances, docking_errors
from drake_dock.station.geometry import docked_robot_pose_W, state_in_station
from drake_dock.vehicle.dynamics import wrap_angle
from drake_dock.vehicle.frames import planar_from_pose


class Phase(enum.IntEnum):
    SEARCH = 0
    ALIGN = 1
    DOCK = 2
    DOCKED = 3
    ABORT = 4
    BRAKE = 5
    RETREAT = 6


# Phases that end the episode.
FINAL_PHASES = frozenset({Phase.DOCKED, Phase.ABORT})
# Phases in which the controller flies the robot to the supervisor's reference.
CONTROLLED_PHASES = frozenset({Phase.SEARCH, Phase.ALIGN, Phase.DOCK, Phase.BRAKE, Phase.RETREAT})
# Phases that need a station pose estimate for the controller (features, FOV constraint).
VISUAL_PHASES = frozenset({Phase.ALIGN, Phase.DOCK})


class AbortReason(enum.IntEnum):
    NONE = 0
    FEATURES_LOST = 1
    POSE_LOST = 2
    SOLVER_FAILURES = 3
    FOV_SLACK = 4
    STALE_DATA = 5  # the odometry (or the link that brings it): nothing to brake on
    CAMERA_STALE = 6
    STATION_NOT_FOUND = 7
    MISSED_MATING = 8
    DOCK_TIMEOUT = 9
    RETREAT_TIMEOUT = 10
    THRUSTER_FAILURE = 11
    MISSION_TIMEOUT = 12  # recovery.mission_budget_s spent: brake, then end at rest
    STATION_PROXIMITY = 13  # closing on the seen station outside DOCK too fast to stop

    @property
    def text(self) -> str:
        return ABORT_TEXT[self]

    @property
    def recoverable(self) -> bool:
        """A retry may help (brake, retreat, try again); otherwise the episode ends."""
        return self in RECOVERABLE_REASONS


ABORT_TEXT = {reason: reason.name.lower() for reason in AbortReason}
ABORT_TEXT[AbortReason.NONE] = ""
RECOVERABLE_REASONS = frozenset(
    {
        AbortReason.FEATURES_LOST,
        AbortReason.POSE_LOST,
        AbortReason.SOLVER_FAILURES,
        AbortReason.FOV_SLACK,
        AbortReason.CAMERA_STALE,
        AbortReason.MISSED_MATING,
        AbortReason.DOCK_TIMEOUT,
        AbortReason.RETREAT_TIMEOUT,
        AbortReason.STATION_PROXIMITY,
    }
)
# Reasons that end in ABORT at once, with zero thrust (no braking possible or safe). A thruster
# failure is not one: zero thrust would leave a stuck-on thruster pushing; the controller brakes
# around it first.
IMMEDIATE_REASONS = frozenset({AbortReason.STALE_DATA})
# BRAKE's rest test: no odometry sample of its window faster than this times the rest limits.
REST_SAMPLE_FACTOR = 3.0


def aligned_pose_W(station_xy_yaw, standoff_m: float) -> np.ndarray:
    """(x, y, yaw) of the aligned pose: standoff_m beyond the docked pose along the station's +x."""
    d = docked_robot_pose_W(station_xy_yaw)
    c, s = np.cos(station_xy_yaw[2]), np.sin(station_xy_yaw[2])
    return np.array([d[0] + standoff_m * c, d[1] + standoff_m * s, d[2]])


def pose_in_station(x6, station_xy_yaw) -> np.ndarray:
    """Robot (x, y, yaw) expressed in the station frame S."""
    return state_in_station(x6, station_xy_yaw)[:3]


def cones_mated(x6, station_xy_yaw, tolerances: DockingTolerances) -> bool:
    """The docking tolerances on a pose relative to a station pose (the judge's geometry,
    :func:`drake_dock.station.docking.docking_errors`), with the gap in the contact window and
    the whole planar speed bounded (the supervisor judges from its estimate, while the robot
    rests)."""
    e = docking_errors(x6, station_xy_yaw)
    return bool(
        e.aligned(tolerances)
        and tolerances.min_gap_m <= e.gap_m <= tolerances.gap_m
        and np.hypot(x6[3], x6[4]) <= tolerances.closing_speed_m_s
    )


def cones_touching(x6, station_xy_yaw, tolerances: DockingTolerances) -> bool:
    """The estimate puts the probe at or past the top of the contact window."""
    return bool(docking_errors(x6, station_xy_yaw).gap_m <= tolerances.gap_m)


def facing_yaw(x6, station_xy_yaw) -> float:
    """The robot heading that points its camera (its -x) at the station [rad]."""
    dx, dy = station_xy_yaw[0] - x6[0], station_xy_yaw[1] - x6[1]
    return float(np.arctan2(dy, dx) + np.pi)


@dataclass
class SupervisorInputs:
    x6: np.ndarray
    station_xy_yaw: np.ndarray | None  # None = no valid estimate
    features_valid: np.ndarray  # (4,) bool
    solver_failures: int = 0
    fov_slack: float = 0.0
    data_age: np.ndarray = field(default_factory=lambda: np.zeros(2))
    # A thruster declared stuck on (the monitor's): the run ends (BRAKE, then ABORT).
    thruster_stuck_on: bool = False
    # Registrations GO-ICP has completed so far (the initializer's count; None: not known).
    registrations: int | None = None
    # Clearance [m] from what the depth camera last saw of the station and the unit direction
    # (2) toward its nearest point (the ProximityGuard's; None: not known).
    proximity: tuple[float, np.ndarray] | None = None


@dataclass
class Transition:
    """One phase change: when, into which phase, in which attempt, and why (abort reasons)."""

    time_s: float
    phase: Phase
    attempt: int
    reason: AbortReason = AbortReason.NONE


@dataclass
class SupervisorState:
    """Everything the supervisor remembers between steps (a DockingSupervisor's abstract state)."""

    phase: Phase = Phase.SEARCH
    # The latest failure (kept through BRAKE and RETREAT; the final one in ABORT).
    reason: AbortReason = AbortReason.NONE
    # Reference for the controller: planar pose + velocity (6).
    reference: np.ndarray = field(default_factory=lambda: np.zeros(6))
    # The try in progress, 1 .. recovery.max_attempts.
    attempt: int = 1
    # When the current phase was entered [s] (None before the first step), and the mission
    # (the first step with odometry).
    entered_s: float | None = None
    started_s: float = 0.0
    # Where BRAKE / SEARCH hold the robot (x, y, yaw), set on entry.
    hold: np.ndarray | None = None
    # After BRAKE: RETREAT (retry), SEARCH (retry without a station) or ABORT.
    after_brake: Phase = Phase.ABORT
    # DOCK aims at the intermediate pose (6.1.2) until reached or passed.
    use_intermediate: bool = True
    # Latest valid station estimate (x, y, yaw), kept while the estimate is briefly invalid.
    last_station: np.ndarray | None = None
    # Since when: fewer than features_min_valid fiducials / no valid pose / mated / touching
    # without being mated / at rest [s].
    features_lost_since: float | None = None
    pose_lost_since: float | None = None
    mated_since: float | None = None
    touching_since: float | None = None
    # BRAKE's odometry velocity samples (t, vx, vy, yaw rate) over the last rest_dwell_s.
    rest_window: list = field(default_factory=list)
    # SEARCH's stop-and-look: steps turned so far, when the current step began turning [s], and
    # since when / from which registration count it has been looking (None: turning).
    search_steps: int = 0
    step_start_s: float = 0.0
    looking_since: float | None = None
    looking_from: int | None = None
    # First time each phase was entered [s], and every phase change in order.
    phase_start_time: dict = field(default_factory=dict)
    transitions: list = field(default_factory=list)


class SupervisorLogic:
    """The phase machine; :meth:`step` once per supervisor period. Its memory is ``state``."""

    def __init__(
        self,
        cfg: SupervisorConfig,
        tolerances: DockingTolerances | None = None,
        recovery: RecoveryConfig | None = None,
    ):
        self.cfg = cfg
        self.tolerances = tolerances or DockingTolerances()
        # (recovery.mission_budget_s None here: no budget; a scenario's default is resolved by
        # config.scenario.resolved_recovery.)
        self.recovery = recovery or RecoveryConfig()
        self.reset()

    def reset(self):
        self.state = SupervisorState()

    # Read access to the state's main fields (tests, plots).
    @property
    def phase(self) -> Phase:
        return self.state.phase

    @property
    def reason(self) -> AbortReason:
        return self.state.reason

    @property
    def reference(self) -> np.ndarray:
        return self.state.reference

    @property
    def attempt(self) -> int:
        return self.state.attempt

    @property
    def phase_start_time(self) -> dict:
        return self.state.phase_start_time

    # --- transitions -------------------------------------------------------------------------
    def _enter(self, phase: Phase, t: float, x6=None, reason=AbortReason.NONE):
        mem = self.state
        mem.phase, mem.entered_s = phase, t
        mem.phase_start_time.setdefault(phase, t)
        mem.transitions.append(Transition(t, phase, mem.attempt, reason))
        mem.mated_since = mem.touching_since = None
        mem.rest_window = []
        mem.search_steps, mem.looking_since, mem.looking_from = 0, None, None
        mem.step_start_s = t + self.cfg.search_settle_s  # (SEARCH's first step)
        if x6 is not None:
            mem.hold = np.asarray(x6[:3], dtype=float).copy()
        if phase == Phase.DOCK:
            mem.use_intermediate = self.cfg.intermediate_fraction > 0
        if phase == Phase.ABORT:
            mem.reference = np.concatenate([mem.reference[:3], np.zeros(3)])

    def _fail(self, reason: AbortReason, t: float, x6) -> Phase:
        """A failure: ABORT at once (stale odometry, failed thruster), else BRAKE, and after it
        a retry when the reason allows one and attempts are left."""
        mem = self.state
        mem.reason = reason
        if reason in IMMEDIATE_REASONS:
            self._enter(Phase.ABORT, t, reason=reason)
            return mem.phase
        retry = reason.recoverable and mem.attempt < self.recovery.max_attempts
        if not retry:
            mem.after_brake = Phase.ABORT
        elif mem.last_station is not None:
            mem.after_brake = Phase.RETREAT
        else:
            mem.after_brake = Phase.SEARCH
        self._enter(Phase.BRAKE, t, x6, reason)
        mem.reference = np.concatenate([mem.hold, np.zeros(3)])
        return mem.phase

    def _end_after_brake(self, reason: AbortReason, t: float, x6) -> bool:
        """A reason that ends the run after braking (a stuck-on thruster, the mission budget
        spent): BRAKE now, or, already braking, ABORT after it instead of a retry. True when
        this step's phase changed (the step ends there)."""
        mem = self.state
        if mem.phase != Phase.BRAKE:
            self._fail(reason, t, x6)
            return True
        mem.reason, mem.after_brake = reason, Phase.ABORT
        return False

    # --- one step ----------------------------------------------------------------------------
    def step(self, t: float, inp: SupervisorInputs) -> Phase:
        cfg, mem = self.cfg, self.state
        if mem.phase in FINAL_PHASES:
            return mem.phase
        x6 = np.asarray(inp.x6, dtype=float)
        if inp.data_age[0] > cfg.max_data_age_s:
            if mem.entered_s is None:  # no odometry yet (a hardware start): wait for it
                return mem.phase
            return self._fail(AbortReason.STALE_DATA, t, x6)
        if mem.entered_s is None:  # the first step with odometry: the search starts here
            mem.started_s = t
            self._enter(mem.phase, t, x6)
        if inp.thruster_stuck_on and mem.reason != AbortReason.THRUSTER_FAILURE:
            if self._end_after_brake(AbortReason.THRUSTER_FAILURE, t, x6):
                return mem.phase
        budget = self.recovery.mission_budget_s
        final_reasons = (AbortReason.THRUSTER_FAILURE, AbortReason.MISSION_TIMEOUT)
        if budget is not None and t - mem.started_s > budget and mem.reason not in final_reasons:
            if self._end_after_brake(AbortReason.MISSION_TIMEOUT, t, x6):
                return mem.phase
        if inp.station_xy_yaw is None:
            mem.pose_lost_since = t if mem.pose_lost_since is None else mem.pose_lost_since
        else:
            mem.pose_lost_since = None
            mem.last_station = np.asarray(inp.station_xy_yaw, dtype=float)
        n_valid = int(np.count_nonzero(inp.features_valid))
        if n_valid < cfg.features_min_valid:
            mem.features_lost_since = (
                t if mem.features_lost_since is None else mem.features_lost_since
            )
        else:
            mem.features_lost_since = None
        failure = self._failure(t, inp, x6)
        if failure is not AbortReason.NONE:
            return self._fail(failure, t, x6)
        handler = {
            Phase.SEARCH: self._search,
            Phase.ALIGN: self._align,
            Phase.DOCK: self._dock,
            Phase.BRAKE: self._brake,
            Phase.RETREAT: self._retreat,
        }[mem.phase]
        handler(t, inp, x6, n_valid)
        return mem.phase

    def _failure(self, t: float, inp: SupervisorInputs, x6) -> AbortReason:
        """The failure of this step in the current phase, or NONE."""
        cfg, mem = self.cfg, self.state
        phase, since = mem.phase, t - mem.entered_s
        if phase == Phase.BRAKE:
            # Braking that keeps failing: stop trying (zero thrust at once).
            if inp.solver_failures >= cfg.max_solver_failures:
                return AbortReason.SOLVER_FAILURES
            return AbortReason.NONE
        if inp.solver_failures >= cfg.max_solver_failures:
            return AbortReason.SOLVER_FAILURES
        if phase != Phase.DOCK and self._closing_on_station(inp, x6):
            return AbortReason.STATION_PROXIMITY
        if phase == Phase.SEARCH:
            return (
                AbortReason.STATION_NOT_FOUND if since > cfg.search_budget_s else AbortReason.NONE
            )
        if phase == Phase.RETREAT:
            return (
                AbortReason.RETREAT_TIMEOUT if since > cfg.retreat_timeout_s else AbortReason.NONE
            )
        # ALIGN and DOCK.
        if inp.data_age[1] > cfg.max_data_age_s:
            return AbortReason.CAMERA_STALE
        # In DOCK the fiducials carry the last centimetres: near the seat the panel is too close
        # for the depth camera and the station's cloud thins out, while the station has not moved
        # in the map (the controller flies on its last estimate). Lost there, the pose is a
        # failure only with the fiducials lost too (features_lost).
        seen = int(np.count_nonzero(inp.features_valid)) >= cfg.features_min_valid
        pose_lost = mem.pose_lost_since is not None
        if pose_lost and t - mem.pose_lost_since > cfg.pose_lost_timeout_s:
            if not (phase == Phase.DOCK and seen):
                return AbortReason.POSE_LOST
        if inp.fov_slack > cfg.max_fov_slack:
            return AbortReason.FOV_SLACK
        if phase != Phase.DOCK:
            return AbortReason.NONE
        lost = mem.features_lost_since
        if lost is not None and t - lost > cfg.features_lost_timeout_s:
            return AbortReason.FEATURES_LOST
        if since > cfg.dock_timeout_s:
            return AbortReason.DOCK_TIMEOUT
        touching = mem.touching_since
        if touching is not None and t - touching > cfg.missed_mating_timeout_s:
            return AbortReason.MISSED_MATING
        if mem.last_station is not None and self._off_the_seat(x6, mem.last_station):
            return AbortReason.MISSED_MATING
        return AbortReason.NONE

    def _closing_on_station(self, inp: SupervisorInputs, x6) -> bool:
        """Moving toward what the camera saw of the station too fast to stop before it
        (control.proximity.closing_too_fast with the proximity_* settings)."""
        if inp.proximity is None:
            return False
        cfg = self.cfg
        distance, direction = inp.proximity
        return closing_too_fast(
            distance,
            direction,
            x6[3:5],
            cfg.proximity_brake_accel_m_s2,
            cfg.proximity_latency_s,
            cfg.proximity_margin_m,
            cfg.proximity_min_speed_m_s,
        )

    def _off_the_seat(self, x6, station_xy_yaw) -> bool:
        """Near the seat but too far off the docking axis or heading to mate from there."""
        cfg = self.cfg
        e = docking_errors(x6, station_xy_yaw)
        return bool(
            e.gap_m <= cfg.seat_approach_m
            and (
                abs(e.lateral_m) > cfg.seat_approach_max_lateral_m
                or abs(e.yaw_deg) > cfg.seat_approach_max_yaw_deg
            )
        )

    # --- phases ------------------------------------------------------------------------------
    def _search(self, t, inp, x6, n_valid):
        cfg, mem = self.cfg, self.state
        if inp.station_xy_yaw is not None:  # one transition per step: ALIGN's reference only
            self._enter(Phase.ALIGN, t)
            aligned = aligned_pose_W(mem.last_station, cfg.align_standoff_m)
            mem.reference = np.concatenate([aligned, np.zeros(3)])
            return
        rate = np.radians(cfg.search_rate_deg_s)
        if mem.last_station is not None:  # turn the short way towards where the station was
            rate *= np.sign(wrap_angle(facing_yaw(mem.hold, mem.last_station) - mem.hold[2])) or 1
        step = np.radians(cfg.search_step_deg)
        if t - mem.entered_s < cfg.search_settle_s:
            offset, omega = 0.0, 0.0
        elif step <= 0:  # a continuous turn
            offset = rate * (t - mem.entered_s - cfg.search_settle_s)
            omega = rate
        else:
            offset, omega = self._search_step(t, inp, rate, step)
        yaw = mem.hold[2] + offset
        yaw = x6[2] + wrap_angle(yaw - x6[2])
        mem.reference = np.array([mem.hold[0], mem.hold[1], yaw, 0.0, 0.0, omega])

    def _search_step(self, t, inp, rate: float, step: float) -> tuple[float, float]:
        """Stop and look: turn ``step`` at ``rate``, then hold the heading until GO-ICP has
        finished a registration of a cloud taken there (the count rises twice: the one running
        at the stop may be of a frame taken while turning), or for search_dwell_s when the
        count is not known, at most search_look_timeout_s; then the next step. A registration
        of a cloud taken while turning sees the station cut by the image border or smeared;
        and one that runs to its budget takes seconds, in which a continuous turn had passed
        the station by. Returns the yaw offset from the hold heading and the yaw rate."""
        cfg, mem = self.cfg, self.state
        done = mem.search_steps * step * np.sign(rate)
        if mem.looking_since is None:
            turned = abs(rate) * max(0.0, t - mem.step_start_s)
            if turned < step:
                return done + np.sign(rate) * turned, rate
            mem.search_steps += 1
            mem.looking_since, mem.looking_from = t, inp.registrations
            return mem.search_steps * step * np.sign(rate), 0.0
        looked = t - mem.looking_since
        if inp.registrations is None or mem.looking_from is None:
            finished = looked >= cfg.search_dwell_s
        else:
            finished = inp.registrations >= mem.looking_from + 2
        if finished or looked >= cfg.search_look_timeout_s:
            mem.looking_since = None
            mem.step_start_s = t
        return done, 0.0

    def _aim_at_aligned_pose(self) -> np.ndarray:
        """Set the reference to the aligned pose of the last known station (at rest there) and
        return that pose (x, y, yaw)."""
        aligned = aligned_pose_W(self.state.last_station, self.cfg.align_standoff_m)
        self.state.reference = np.concatenate([aligned, np.zeros(3)])
        return aligned

    def _align(self, t, inp, x6, n_valid):
        cfg = self.cfg
        aligned = self._aim_at_aligned_pose()
        if (
            _within(x6, aligned, cfg.align_position_tolerance_m, cfg.align_yaw_tolerance_deg)
            and np.hypot(x6[3], x6[4]) <= cfg.align_speed_tolerance_m_s
            and n_valid >= cfg.features_min_valid
        ):
            self._enter(Phase.DOCK, t)
            self._dock(t, inp, x6, n_valid)  # DOCK's first reference

    def _dock(self, t, inp, x6, n_valid):
        cfg, mem = self.cfg, self.state
        st = mem.last_station
        aligned = aligned_pose_W(st, cfg.align_standoff_m)
        docked = docked_robot_pose_W(st)
        inter = aligned + cfg.intermediate_fraction * (docked - aligned)
        inter[2] = docked[2]
        # Reached, or already passed along the docking axis (IBVS may fly past it).
        inter_S = pose_in_station(np.concatenate([inter, np.zeros(3)]), st)
        passed = pose_in_station(x6, st)[0] <= inter_S[0] + cfg.intermediate_tolerance_m
        near = np.hypot(*(x6[:2] - inter[:2])) <= cfg.intermediate_tolerance_m
        if mem.use_intermediate and (near or passed):
            mem.use_intermediate = False
        target = inter if mem.use_intermediate else docked
        mem.reference = np.concatenate([target, np.zeros(3)])
        if cones_mated(x6, st, self.tolerances):
            mem.touching_since = None
            mem.mated_since = t if mem.mated_since is None else mem.mated_since
            if t - mem.mated_since >= self.tolerances.dwell_s - 1e-9:
                self._enter(Phase.DOCKED, t)
            return
        mem.mated_since = None
        if cones_touching(x6, st, self.tolerances):
            mem.touching_since = t if mem.touching_since is None else mem.touching_since
        else:
            mem.touching_since = None

    def _rested(self, t, x6) -> bool:
        """At rest over the last rest_dwell_s of BRAKE: the mean planar velocity and yaw rate of
        the odometry samples in that window within rest_speed_m_s / rest_yaw_rate_deg_s, and no
        sample faster than REST_SAMPLE_FACTOR times them. The mean, because odometry's velocity
        noise alone (sim.yaml: 5 mm/s per axis) puts one sample in seven above 1 cm/s, so a
        per-sample test over 0.5 s almost never passed and BRAKE ran into its timeout."""
        cfg, mem = self.cfg, self.state
        window = [s for s in mem.rest_window if s[0] > t - cfg.rest_dwell_s - 1e-9]
        window.append((t, float(x6[3]), float(x6[4]), float(x6[5])))
        mem.rest_window = window
        if t - mem.entered_s < cfg.rest_dwell_s - 1e-9:
            return False
        v = np.asarray(window)[:, 1:]
        speed_limit, rate_limit = cfg.rest_speed_m_s, np.radians(cfg.rest_yaw_rate_deg_s)
        mean = v.mean(axis=0)
        return bool(
            np.hypot(mean[0], mean[1]) <= speed_limit
            and abs(mean[2]) <= rate_limit
            and np.hypot(v[:, 0], v[:, 1]).max() <= REST_SAMPLE_FACTOR * speed_limit
            and np.abs(v[:, 2]).max() <= REST_SAMPLE_FACTOR * rate_limit
        )

    def _brake(self, t, inp, x6, n_valid):
        cfg, mem = self.cfg, self.state
        mem.reference = np.concatenate([mem.hold, np.zeros(3)])
        rested = self._rested(t, x6)
        if not (rested or t - mem.entered_s > cfg.brake_timeout_s):
            return
        if mem.after_brake == Phase.ABORT:
            self._enter(Phase.ABORT, t, reason=mem.reason)
            return
        mem.attempt += 1
        self._enter(mem.after_brake, t, x6)
        if mem.phase == Phase.RETREAT:
            self._aim_at_aligned_pose()
        # (SEARCH keeps the hold reference until its first step.)

    def _retreat(self, t, inp, x6, n_valid):
        cfg = self.cfg
        aligned = self._aim_at_aligned_pose()
        if (
            _within(x6, aligned, cfg.retreat_position_tolerance_m, cfg.retreat_yaw_tolerance_deg)
            and np.hypot(x6[3], x6[4]) <= cfg.align_speed_tolerance_m_s
        ):
            self._enter(Phase.ALIGN if inp.station_xy_yaw is not None else Phase.SEARCH, t, x6)


def station_xy_yaw_from_estimate(
    estimate: StationPoseEstimate | None, *, finite_only: bool = True
) -> np.ndarray | None:
    """(x, y, yaw) of a station pose estimate, or None when there is no valid one. A valid
    estimate with a non-finite pose gives None, or with ``finite_only=False`` its non-finite
    (x, y, yaw), so that the caller can report it."""
    if estimate is None or not estimate.valid:
        return None
    xy_yaw = planar_from_pose(estimate.X_WS)
    return xy_yaw if np.all(np.isfinite(xy_yaw)) or not finite_only else None


def _within(x6, pose, position_tolerance_m: float, yaw_tolerance_deg: float) -> bool:
    """Is the state ``x6`` within these tolerances of the planar ``pose`` (x, y, yaw)?"""
    position_error = np.hypot(*(x6[:2] - pose[:2]))
    yaw_error = abs(np.degrees(wrap_angle(x6[2] - pose[2])))
    return bool(position_error <= position_tolerance_m and yaw_error <= yaw_tolerance_deg)
