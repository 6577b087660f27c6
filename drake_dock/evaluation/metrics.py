"""Episode metrics of the public contract (docs/architecture.md), computed from logged signals.

Steady-state errors are means over the last ``STEADY_STATE_WINDOW_S`` before the cones FIRST
TOUCH (the judge's first contact, :class:`drake_dock.station.docking.DockingJudge`), or before
the episode's end when they never touched: the controller's own steady state, not the seat's
(inside the docking dwell the seat holds the pose, which would make them small by construction).
``sse_features_px`` is the mean pixel distance of the four fiducials to ``s_star``, projected
from the TRUE robot pose (so detector noise does not enter it); ``sse_features_detected_px`` is
the same for the detector's own valid measurements, what the thesis measured (Table 6.2).
``magnet_capture`` says whether the station's magnet was modelled in the episode.
"""

from dataclasses import dataclass, field

import numpy as np

from drake_dock.control.supervisor_logic import AbortReason, Phase
from drake_dock.perception.features import desired_features, project_fiducials
from drake_dock.sim.models import LAB_FREE_FLOOR_XY
from drake_dock.station.docking import DockingJudge, DockingTolerances, docking_errors
from drake_dock.station.geometry import docked_robot_pose_W
from drake_dock.vehicle.frames import pose_from_planar

STEADY_STATE_WINDOW_S = 2.0
METRIC_KEYS = (
    "success",
    "docking_duration_s",
    "hybrid_duration_s",
    "sse_features_px",
    "sse_position_m",
    "sse_attitude_deg",
    "goicp_runtime_s",
    "pose_error_position_m",
    "pose_error_attitude_deg",
    "mpc_solve_ms_median",
    "mpc_solve_ms_p95",
    "real_time_factor",
    "abort_reason",
)
# Keys beyond the contract's that campaign rows carry too (and summaries take medians of, where
# numeric): the detected-feature error the thesis measured, whether the magnet was on, and when
# the cones first touched (the end of the steady-state window).
EXTRA_ROW_KEYS = (
    "sse_features_detected_px",
    "sse_lateral_m",
    "magnet_capture",
    "first_contact_s",
    "attempts",
    "attempt_results",
    "outcome",
    "unsafe",
    "unsafe_reasons",
    "missed_contacts",
    "final_speed_m_s",
    "thruster_fault",
    "faults",
)
# Every episode ends in one of these (docs/architecture.md); "crash" is a campaign's episode
# that raised.
OUTCOMES = ("docked", "docked_after_retry", "safe_abort", "timeout", "unsafe", "crash")
# After an abort the robot must be at rest: no faster than this at the episode's end [m/s].
MAX_SPEED_AFTER_ABORT_M_S = 0.02
# Thrust on stale data is unsafe once the data have been older than the supervisor's limit for
# this long (its reaction: one supervisor and one control period, and the solve's delay) [s].
STALE_GRACE_S = 0.25
# Phases whose commands come from the camera (drake_dock.control.supervisor_logic.VISUAL_PHASES).
VISUAL_PHASE_NAMES = ("ALIGN", "DOCK")


@dataclass
class EpisodeLog:
    """Signals of one episode on a common time base (rows = samples)."""

    times: np.ndarray
    # Ground-truth planar state x6 of the robot.
    robot_state: np.ndarray
    # Supervisor phase codes (control.supervisor_logic.Phase).
    phase: np.ndarray
    # Detected features (8: u1, v1, ...) [px] and their valid flags (4).
    features_px: np.ndarray
    features_valid: np.ndarray
    # Station pose estimate (x, y, yaw [rad], valid).
    pose_estimate: np.ndarray
    # Scheduler weights (w_p, w_s) and Lyapunov values (V_p, V_s, dV_p, dV_s).
    weights: np.ndarray
    lyapunov: np.ndarray
    # Thrust command (4).
    thrust: np.ndarray
    # MPC solve times [ms] of every control update.
    solve_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # The supervisor's attempt number and AbortReason code (None: not logged, one attempt).
    attempt: np.ndarray | None = None
    abort_reason: np.ndarray | None = None
    # Ages of the odometry sample and camera frame (2) [s] and the ThrusterMonitor's output
    # (3: index, mode code, time) (None: not logged).
    data_age: np.ndarray | None = None
    thruster_fault: np.ndarray | None = None


def phase_start_time(log: EpisodeLog, phase_code: int) -> float | None:
    """First logged time at which the supervisor was in ``phase_code``."""
    hits = np.nonzero(log.phase == phase_code)[0]
    return float(log.times[hits[0]]) if hits.size else None


def true_feature_errors_px(log: EpisodeLog, station_xy_yaw, K) -> np.ndarray:
    """(T, 4) pixel distance of each fiducial (projected from the true pose) to s_star."""

    s_star, _ = desired_features(K)
    X_WS = pose_from_planar(*station_xy_yaw)
    errors = np.empty((len(log.times), 4))
    for k, x6 in enumerate(log.robot_state):
        s, _ = project_fiducials(x6[:3], X_WS, K)
        errors[k] = np.linalg.norm(s - s_star, axis=1)
    return errors


def pose_estimate_errors(log: EpisodeLog, station_xy_yaw) -> tuple[np.ndarray, np.ndarray]:
    """Position [m] and attitude [deg] error of each valid station-pose estimate sample."""
    valid = log.pose_estimate[:, 3] > 0.5
    est = log.pose_estimate[valid]
    position = np.hypot(est[:, 0] - station_xy_yaw[0], est[:, 1] - station_xy_yaw[1])
    yaw = np.degrees(
        np.abs(
            np.arctan2(np.sin(est[:, 2] - station_xy_yaw[2]), np.cos(est[:, 2] - station_xy_yaw[2]))
        )
    )
    return position, yaw


def first_contact_time(
    log: EpisodeLog,
    station_xy_yaw,
    tolerances: DockingTolerances | None = None,
    vehicle=None,
) -> float | None:
    """Time of the first contact of the cones in the logged ground truth (the judge's rules,
    replayed on the log's samples), or None."""
    judge = DockingJudge(station_xy_yaw, tolerances, vehicle)
    for t, x6 in zip(log.times, log.robot_state):
        judge.update(float(t), x6)
        if judge.first_contact_time_s is not None or judge.failure is not None:
            break
    return judge.first_contact_time_s


def steady_state_window(times: np.ndarray, end_s: float, *, before: bool) -> np.ndarray:
    """Boolean mask of the samples in the last ``STEADY_STATE_WINDOW_S`` before ``end_s``
    (strictly before it with ``before``, up to and including it otherwise); the last sample
    before the end when the window holds none."""
    times = np.asarray(times, dtype=float)
    upper = times < end_s if before else times <= end_s + 1e-9
    window = upper & (times >= end_s - STEADY_STATE_WINDOW_S)
    if not np.any(window) and len(times):
        candidates = np.nonzero(upper)[0]
        window[candidates[-1] if candidates.size else 0] = True
    return window


def compute_metrics(
    log: EpisodeLog,
    *,
    station_xy_yaw,
    K: np.ndarray,
    docked_time_s: float | None,
    abort_reason: str | None,
    goicp_runtime_s: float | None,
    real_time_factor: float | None,
    phase_codes: dict[str, int],
    first_contact_s: float | None = None,
    magnet_capture: bool | None = None,
    tolerances: DockingTolerances | None = None,
    vehicle=None,
) -> dict:
    """The contract's metrics.json dictionary (plus a few extra diagnostics).

    ``first_contact_s``: the judge's first-contact time; None: found in the log by the judge's
    rules (:func:`first_contact_time` with ``tolerances`` and ``vehicle``), which finds none
    either when the judge saw none. ``magnet_capture``: whether the scenario modelled the
    station's magnet (None: not said).
    """
    success = docked_time_s is not None
    episode_end = float(log.times[-1]) if len(log.times) else 0.0
    end_time = docked_time_s if success else episode_end
    if first_contact_s is None and len(log.times):
        first_contact_s = first_contact_time(log, station_xy_yaw, tolerances, vehicle)
    if first_contact_s is not None:
        window = steady_state_window(log.times, float(first_contact_s), before=True)
    else:
        window = steady_state_window(log.times, episode_end, before=False)

    t_align = phase_start_time(log, phase_codes["ALIGN"])
    t_dock = phase_start_time(log, phase_codes["DOCK"])
    docked_pose = docked_robot_pose_W(station_xy_yaw)

    feature_errors = true_feature_errors_px(log, station_xy_yaw, K)
    detected = log.features_px.reshape(-1, 4, 2)

    s_star, _ = desired_features(K)
    detected_errors = np.linalg.norm(detected - s_star, axis=2)
    valid = log.features_valid > 0.5
    position_errors = np.hypot(
        log.robot_state[:, 0] - docked_pose[0], log.robot_state[:, 1] - docked_pose[1]
    )
    yaw_errors = np.degrees(
        np.abs(
            np.arctan2(
                np.sin(log.robot_state[:, 2] - docked_pose[2]),
                np.cos(log.robot_state[:, 2] - docked_pose[2]),
            )
        )
    )
    c, s = np.cos(station_xy_yaw[2]), np.sin(station_xy_yaw[2])
    lateral_errors = -s * (log.robot_state[:, 0] - docked_pose[0]) + c * (
        log.robot_state[:, 1] - docked_pose[1]
    )
    pose_position, pose_attitude = pose_estimate_errors(log, station_xy_yaw)
    final = docking_errors(log.robot_state[-1], station_xy_yaw, vehicle) if len(log.times) else None

    def mean_or_none(values):
        values = np.asarray(values, dtype=float)
        return float(np.mean(values)) if values.size else None

    solve = np.asarray(log.solve_ms, dtype=float)
    solve = solve[np.isfinite(solve)]
    metrics = {
        "success": bool(success),
        "docking_duration_s": (docked_time_s - t_align)
        if success and t_align is not None
        else None,
        "hybrid_duration_s": (docked_time_s - t_dock) if success and t_dock is not None else None,
        "sse_features_px": mean_or_none(feature_errors[window]),
        "sse_features_detected_px": mean_or_none(detected_errors[window][valid[window]]),
        "sse_position_m": mean_or_none(position_errors[window]),
        "sse_attitude_deg": mean_or_none(yaw_errors[window]),
        # The offset across the docking axis alone (sse_position_m also holds what is left of
        # the approach along it).
        "sse_lateral_m": mean_or_none(np.abs(lateral_errors[window])),
        "goicp_runtime_s": goicp_runtime_s,
        "pose_error_position_m": mean_or_none(pose_position),
        "pose_error_attitude_deg": mean_or_none(pose_attitude),
        "mpc_solve_ms_median": float(np.median(solve)) if solve.size else None,
        "mpc_solve_ms_p95": float(np.percentile(solve, 95)) if solve.size else None,
        "real_time_factor": real_time_factor,
        "abort_reason": None if success else (abort_reason or "timeout"),
        "align_start_s": t_align,
        "dock_start_s": t_dock,
        "episode_duration_s": end_time,
        "first_contact_s": first_contact_s,
        "sse_window_s": [float(log.times[window][0]), float(log.times[window][-1])]
        if np.any(window)
        else None,
        "magnet_capture": magnet_capture,
        "attempts": int(np.max(log.attempt)) if log.attempt is not None and len(log.times) else 1,
        "attempt_records": attempt_records(log, phase_codes, success),
    }
    # How each attempt ended, in order ("fov_slack;docked"): the campaign row's view of them.
    metrics["attempt_results"] = ";".join(r["result"] for r in metrics["attempt_records"])
    if final is not None:
        metrics.update(
            final_lateral_m=final.lateral_m,
            final_yaw_deg=final.yaw_deg,
            final_gap_m=final.gap_m,
            final_closing_speed_m_s=final.closing_speed_m_s,
        )
    return metrics


def attempt_records(log: EpisodeLog, phase_codes: dict[str, int], success: bool) -> list[dict]:
    """Per attempt of the supervisor: its start and end [s], when it entered ALIGN and DOCK
    (None if it did not), and how it ended: "docked", an abort reason's text, or "running" (the
    episode ended during it)."""
    if not len(log.times):
        return []
    attempt = log.attempt if log.attempt is not None else np.ones(len(log.times), dtype=int)
    reasons = log.abort_reason if log.abort_reason is not None else np.zeros(len(log.times), int)
    brake, abort = phase_codes.get("BRAKE"), phase_codes.get("ABORT")
    records = []
    for k in np.unique(attempt):
        rows = np.nonzero(attempt == k)[0]
        t, phases = log.times[rows], log.phase[rows]

        def first(code, t=t, phases=phases):
            hits = np.nonzero(phases == code)[0]
            return float(t[hits[0]]) if hits.size else None

        ended = np.nonzero((phases == brake) | (phases == abort))[0]
        if ended.size:
            result = AbortReason(int(reasons[rows[ended[0]]])).text or "abort"
        elif k == attempt[-1] and success:
            result = "docked"
        else:
            result = "running"
        records.append(
            {
                "attempt": int(k),
                "start_s": float(t[0]),
                "end_s": float(t[-1]),
                "align_s": first(phase_codes["ALIGN"]),
                "dock_s": first(phase_codes["DOCK"]),
                "result": result,
            }
        )
    return records


def command_violations(
    log: EpisodeLog,
    max_data_age_s: float | None,
    phase_codes: dict[str, int] | None = None,
    blind_brake_s: float = 0.0,
) -> list[str]:
    """Unsafe commands in the log: non-finite, outside [-1, 1], or thrust while the odometry
    (any phase) or the camera (the phases flown on it, VISUAL_PHASE_NAMES) was older than
    ``max_data_age_s`` + STALE_GRACE_S. One reason per kind, with its first time.

    The one thrust allowed on stale odometry is the blind brake (control/blind_brake.py): in
    ABORT for stale_data, for at most ``blind_brake_s`` from the abort (the recovery's
    ``blind_brake_max_s``); thrust after that is unsafe."""
    u = np.asarray(log.thrust, dtype=float)
    t = np.asarray(log.times, dtype=float)
    reasons = []

    def first(mask, text):
        hits = np.nonzero(mask)[0]
        if hits.size:
            reasons.append(f"{text} at {t[hits[0]]:.2f} s")

    finite = np.all(np.isfinite(u), axis=1)
    first(~finite, "non-finite thrust command")
    u = np.where(np.isfinite(u), u, 0.0)
    first(np.any(np.abs(u) > 1.0 + 1e-9, axis=1), "thrust command outside [-1, 1]")
    if log.data_age is None or max_data_age_s is None:
        return reasons
    thrusting = np.any(np.abs(u) > 1e-6, axis=1)
    limit = max_data_age_s + STALE_GRACE_S
    codes = phase_codes or {p.name: int(p) for p in Phase}
    stale_odometry = log.data_age[:, 0] > limit
    if blind_brake_s > 0 and log.abort_reason is not None and "ABORT" in codes:
        blind = (log.phase == codes["ABORT"]) & (
            np.round(log.abort_reason) == int(AbortReason.STALE_DATA)
        )
        if np.any(blind):
            start = t[np.nonzero(blind)[0][0]]
            stale_odometry &= ~(blind & (t <= start + blind_brake_s + 1e-9))
    first(thrusting & stale_odometry, "thrust on stale odometry")
    visual = np.isin(log.phase, [codes[name] for name in VISUAL_PHASE_NAMES if name in codes])
    first(thrusting & visual & (log.data_age[:, 1] > limit), "thrust on a stale camera")
    return reasons


def thruster_fault_text(log: EpisodeLog) -> str | None:
    """The stuck thruster the monitor declared ("stuck_on 3 at 12.40 s"), or None."""
    if log.thruster_fault is None or not len(log.times):
        return None
    index, code, time_s = log.thruster_fault[-1]
    if index < 0:
        return None
    mode = {1: "stuck_off", 2: "stuck_on"}.get(int(round(code)), "?")
    return f"{mode} {int(round(index))} at {time_s:.2f} s"


def lab_wall_hit(log: EpisodeLog, hull_radius_m: float) -> str | None:
    """The first logged pose at which the robot's hull reaches past the lab's free floor
    (``sim.models.LAB_FREE_FLOOR_XY``: the back and side walls' faces, the floor's other edges),
    described; None when it never does. The lab's walls are drawn, not collision geometry, so the
    plant would let the robot through them: the judge counts it."""
    states = np.asarray(log.robot_state, dtype=float).reshape(-1, 6)
    if len(states) == 0:
        return None
    x_min, x_max, y_min, y_max = LAB_FREE_FLOOR_XY
    x, y, r = states[:, 0], states[:, 1], hull_radius_m
    walls = {
        "back wall": x < x_min + r,
        "side wall": y > y_max - r,
        "floor's far edge": x > x_max - r,
        "floor's near edge": y < y_min + r,
    }
    first = {name: int(np.argmax(hit)) for name, hit in walls.items() if hit.any()}
    if not first:
        return None
    name, i = min(first.items(), key=lambda item: item[1])
    return (
        f"hull at the lab's {name} at ({x[i]:.2f}, {y[i]:.2f}) m, t = {float(log.times[i]):.1f} s"
    )


def judged_outcome(
    judge: DockingJudge,
    *,
    success: bool,
    attempts: int,
    aborted: bool,
    final_x6,
    log: EpisodeLog | None = None,
    max_data_age_s: float | None = None,
    phase_codes: dict[str, int] | None = None,
    blind_brake_s: float = 0.0,
    hull_radius_m: float | None = None,
):
    """The episode's outcome class (OUTCOMES), whether it was unsafe and why, from the judge's
    ground truth: a contact too fast outside a mating attempt, a collision or the probe through
    the seat, or the robot still moving faster than MAX_SPEED_AFTER_ABORT_M_S after an abort;
    from the logged commands (``log``): :func:`command_violations`; and with ``hull_radius_m``,
    from the logged poses: the hull against the lab's walls or over the floor's edge
    (:func:`lab_wall_hit`)."""
    unsafe = [
        f"contact at {100 * c.errors.contact_speed_m_s:.1f} cm/s outside a mating attempt"
        for c in judge.unsafe_contacts
    ]
    if log is not None:
        unsafe.extend(command_violations(log, max_data_age_s, phase_codes, blind_brake_s))
        wall = lab_wall_hit(log, hull_radius_m) if hull_radius_m is not None else None
        if wall is not None:
            unsafe.append(wall)
    if judge.failure is not None:
        unsafe.append(judge.failure)
    speed = float(np.hypot(final_x6[3], final_x6[4]))
    if aborted and speed > MAX_SPEED_AFTER_ABORT_M_S:
        unsafe.append(f"moving at {100 * speed:.1f} cm/s after the abort")
    if unsafe:
        outcome = "unsafe"
    elif success:
        outcome = "docked" if attempts <= 1 else "docked_after_retry"
    elif aborted:
        outcome = "safe_abort"
    else:
        outcome = "timeout"
    return {
        "outcome": outcome,
        "unsafe": bool(unsafe),
        "unsafe_reasons": unsafe,
        "missed_contacts": len(judge.missed_contacts),
        "final_speed_m_s": speed,
        "thruster_fault": thruster_fault_text(log) if log is not None else None,
    }
