"""Configuration of the MPVS controller, weight scheduler and supervisor (thesis 5.3, Table 5.1).

Table 5.1 gives 10-entry diagonals for the thesis's 3-D state ordered p(3), v(3), attitude(1),
omega(3). The planar controller keeps the entries that act on its state
x6 = [x, y, yaw, vx, vy, omega]: diag(Q)[0, 1] (p_x, p_y), [6] (attitude, applied to the yaw
error in rad), [3, 4] (v_x, v_y) and [9] (omega_z); see
:func:`drake_dock.control.ocp.planar_diagonal`.
"""

from dataclasses import dataclass, field


@dataclass
class WeightingConfig:
    """Hybrid PBVS/IBVS weight scheduling, (5.12)-(5.17)."""

    # discrete (threshold switching, 2.1.3.1), ratio (5.16) or softmax (5.15).
    mode: str = "softmax"
    # Softmax temperature k > 0 of (5.15) [1 / (unit of V-dot)].
    softmax_temperature: float = 40.0
    # epsilon of (5.15)/(5.16), 0 < epsilon << 1, avoids division by zero [unit of V-dot].
    epsilon: float = 1e-6
    # P of (5.12) on the position error: V_p = 0.5 * scale * |e_p|^2 [1/m^2]. Together with the
    # next two fields this is the explicit metre <-> pixel unit scaling of the two candidates.
    position_scale_per_m2: float = 1.0
    # P on the yaw error (same V_p) [1/rad^2].
    yaw_scale_per_rad2: float = 0.1
    # S of (5.14): V_s = 0.5 * scale * |e_s|^2 [1/px^2]; with position_scale 1 /m^2, 1 m of
    # position error weighs like ~316 px of stacked feature error.
    feature_scale_per_px2: float = 1e-5
    # Discrete mode thresholds (2.1.3.1, Gans & Hutchinson): from PBVS switch to IBVS when
    # V_s > gamma_I; from IBVS switch back to PBVS when V_p > gamma_P [unit of V].
    gamma_image: float = 1e-3
    gamma_pose: float = 0.08
    # Mode the discrete scheduler starts DOCK in: pbvs or ibvs.
    discrete_initial: str = "pbvs"
    # Outside DOCK the weights are pure PBVS (w_p = 1) and the Lyapunov outputs are still computed.


@dataclass
class SupervisorConfig:
    """Docking supervisor: SEARCH -> ALIGN -> DOCK -> DOCKED, with BRAKE, RETREAT and retries,
    ABORT (thesis 5.3, 6.1.2; control/supervisor_logic.py)."""

    # Period of the supervisor update [s].
    period_s: float = 1.0 / 15.0
    # SEARCH: hold this long first (GO-ICP may be working on the view) [s], then turn in place
    # at this rate [deg/s]; give up (station_not_found) after this long in SEARCH [s].
    search_settle_s: float = 3.0
    search_rate_deg_s: float = 10.0
    search_budget_s: float = 120.0
    # Stop and look: turn this far [deg] (less than the camera's 65 deg field of view), then hold
    # the heading until GO-ICP has registered a cloud taken there, or for search_dwell_s [s] when
    # its count is not known, at most search_look_timeout_s [s]. 0: a continuous turn (which,
    # while a registration ran into its budget for several seconds, turned past the station).
    search_step_deg: float = 40.0
    search_dwell_s: float = 4.0
    search_look_timeout_s: float = 10.0
    # Aligned pose: robot centre this far in front of the docked pose along the station's +x [m].
    align_standoff_m: float = 0.9
    # ALIGN -> DOCK when within these tolerances of the aligned pose [m], [deg], [m/s].
    align_position_tolerance_m: float = 0.05
    align_yaw_tolerance_deg: float = 3.0
    align_speed_tolerance_m_s: float = 0.03
    # Fraction of the way from the aligned pose to the docked pose of the intermediate hybrid
    # reference (6.1.2: "the intermediate distance"); 0.5 = half way.
    intermediate_fraction: float = 0.5
    # Switch from the intermediate to the docked reference within this distance of it [m].
    intermediate_tolerance_m: float = 0.08
    # (DOCKED: the scenario's docking tolerances, station.docking.DockingTolerances.)
    # DOCK needs this many valid fiducials; fewer for longer than the timeout is a failure [s].
    features_min_valid: int = 3
    features_lost_timeout_s: float = 1.0
    # Failure: pose estimate invalid longer than this in ALIGN/DOCK [s].
    pose_lost_timeout_s: float = 1.0
    # Failure after this many consecutive solver failures.
    max_solver_failures: int = 5
    # Failure when the FOV slack (5.6) of the current state exceeds this [m].
    max_fov_slack: float = 0.3
    # Failure when a data age (odometry: ABORT at once; camera: in ALIGN/DOCK) exceeds this [s].
    max_data_age_s: float = 0.5
    # Missed mating: the estimate puts the probe in contact, not mated, for longer than this [s].
    missed_mating_timeout_s: float = 1.5
    # Missed mating too: within seat_approach_m of the seat (the estimate's gap [m]) the robot is
    # more than these off the docking axis [m] or its heading [deg]. Docking comes in at ~2 mm and
    # ~0.2 deg; a robot pushed off there (a stuck valve pivoting it about the probe in the
    # funnel) cannot mate, and only backing off lets the thruster monitor see why.
    seat_approach_m: float = 0.06
    seat_approach_max_lateral_m: float = 0.03
    seat_approach_max_yaw_deg: float = 6.0
    # Outside DOCK, closing on what the depth camera last saw of the station (ProximityGuard)
    # faster than proximity_min_speed_m_s [m/s] and nearer than it could stop is a failure
    # (station_proximity: BRAKE): nearer than v^2 / (2 proximity_brake_accel_m_s2) +
    # v proximity_latency_s + proximity_margin_m [m/s^2, s, m] for the speed v toward the
    # nearest point (control/proximity.py). A guard against flying into the station on a wrong
    # estimate; half the thrusters' deceleration (0.18 m/s^2), the cloud's age plus a control
    # period. brake_accel 0 = off.
    proximity_brake_accel_m_s2: float = 0.09
    proximity_latency_s: float = 0.3
    proximity_margin_m: float = 0.05
    proximity_min_speed_m_s: float = 0.02
    # A DOCK attempt longer than this fails [s].
    dock_timeout_s: float = 40.0
    # BRAKE ends when the robot has rested this long [s] (planar speed [m/s] and yaw rate
    # [deg/s] below these), or after brake_timeout_s [s].
    rest_speed_m_s: float = 0.01
    rest_yaw_rate_deg_s: float = 2.0
    rest_dwell_s: float = 0.5
    brake_timeout_s: float = 10.0
    # RETREAT ends within these tolerances of the aligned pose [m], [deg]; it fails after
    # retreat_timeout_s [s].
    retreat_position_tolerance_m: float = 0.10
    retreat_yaw_tolerance_deg: float = 5.0
    retreat_timeout_s: float = 40.0


@dataclass
class ThrusterMonitorConfig:
    """Stuck-thruster detection from the odometry's residual against the commanded wrench
    (control/thruster_monitor.py) and what the controller then does."""

    # Off: no detection (the thrusters are trusted).
    enabled: bool = True
    # Update period [s] and the window over which the residual is measured [s].
    period_s: float = 0.1
    window_s: float = 0.8
    # Velocity samples averaged at each end of the window (odometry noise).
    end_samples: int = 3
    # A hypothesis (thruster j stuck on or off) counts when its predicted residual is at least
    # this large [thruster forces] and explains at least this share of the residual [-] ...
    min_amplitude: float = 0.35
    min_explained: float = 0.7
    # ... for this long in a row [s]: the thruster is then declared failed (latched).
    persist_s: float = 0.3
    # No hypothesis counts while one of the other mode explains within this share as much: with
    # a thruster commanded fully open, "dead" and "its opposite stuck open" predict the same
    # residual (control/thruster_monitor.best_hypothesis).
    ambiguity: float = 0.05
    # No evidence is gathered while the estimate puts the probe tip within this distance of the
    # station funnel's volume [m] (throat to mouth, within the bore: 4 cm in front of the seat
    # on the axis): the contact and the magnet push the robot there as a thruster would.
    # Outside it there is evidence even at a small gap: a stuck valve near the seat drags the
    # robot sideways out of the funnel (a gap-only exclusion of 6 cm never saw it).
    contact_exclusion_m: float = 0.01


@dataclass
class ControlConfig:
    """MPVS controller parameters. Every field: meaning and units."""

    # Control update period [s] (15 Hz default, >= 10 Hz).
    period_s: float = 1.0 / 15.0
    # Prediction horizon length N (Table 5.1: 25) and step [s] (5 s look-ahead).
    horizon_steps: int = 25
    horizon_step_s: float = 0.2
    # Solver of the real-time QP (daqp, osqp: persistent workspaces; clarabel, snopt, ipopt:
    # through Drake) or of the full NLP (snopt, ipopt).
    solver: str = "daqp"
    # rti: one SQP step per tick on the QP built once (real-time path); nlp: full NLP to
    # convergence (reference; use solver snopt or ipopt).
    formulation: str = "rti"
    # Which controller drives the robot: mpvs (this OCP), ibvs (2.12)/(2.13) or pbvs (2.16).
    controller: str = "mpvs"
    # Solves slower than this count as over-time: the shifted previous plan is used [s].
    max_solve_time_s: float = 0.2
    # Table 5.1 weights, 10-entry diagonals p(3), v(3), attitude(1), omega(3). Changes from
    # Table 5.1 are explained beside each field; the thesis's values are in the comments.
    # R of the command cost, 4 entries (Table 5.1: 40).
    r_diag: list[float] = field(default_factory=lambda: [40.0, 40.0, 40.0, 40.0])
    # PBVS stage weight Q_p (Table 5.1: 10, 10, 10, 1e2 x3, 1e4, 2e2 x3). Position 100: a stronger
    # pull to the aligned and the docked pose (faster alignment, no lingering short of the seat);
    # velocity 3e2 damps that pull; attitude and omega as in Table 5.1.
    q_pbvs: list[float] = field(
        default_factory=lambda: [100.0, 100.0, 100.0, 300.0, 300.0, 300.0, 1e4, 2e2, 2e2, 2e2]
    )
    # IBVS stage weight Q_s (Table 5.1: 0 x3, 3e3 x3, 0, 16e3 x3). Velocity 2e3 and omega 1e4:
    # less damping along the near-ambiguous lateral/yaw image direction at close range, so the
    # end error converges; much less omega damping lets pure IBVS (discrete mode) fall into a
    # local minimum from rotated starts.
    q_ibvs: list[float] = field(
        default_factory=lambda: [0.0, 0.0, 0.0, 2e3, 2e3, 2e3, 0.0, 1e4, 1e4, 1e4]
    )
    # Terminal factors: P = factor * Q (Table 5.1: 30 for both).
    terminal_factor_pbvs: float = 30.0
    terminal_factor_ibvs: float = 30.0
    # IBVS feature weight S_s [1/px^2] (Table 5.1: 60e-4; 2e-2 here: the feature error then
    # dominates the end of DOCK, for a lower steady-state feature and pose error) and terminal
    # W_s = factor * S_s (Table 5.1: 60).
    s_ibvs_per_px2: float = 2e-2
    terminal_factor_features: float = 60.0
    # Velocity limits of the prediction: linear [m/s], yaw rate [rad/s].
    max_speed_m_s: float = 0.15
    max_yaw_rate_rad_s: float = 0.3
    # In DOCK the linear speed limit shrinks near the docked pose: |v| <= gain * distance [1/s],
    # never below approach_min_speed_m_s [m/s] (keeps the closing speed at contact low). 0 = off.
    # 4 mm/s (was 15 mm/s, a flat 1.5 cm/s below 6 cm): the last centimetres slow down (5 mm/s
    # at 2 cm) so the image converges before the cones touch; sim.yaml seed 0: features in the
    # 2 s before contact 8.5 px instead of 14.9, position 11 mm instead of 20, docking 29.4 s
    # instead of 24.6. A gain of 0.5 /s docked faster on sim.yaml's starts (20-21 s) but flew the
    # last 30 cm at 15 cm/s and lost the fiducials at 14 cm three times in a row from an envelope
    # start (seed 1) that 0.25 /s docks at the first attempt.
    approach_speed_gain_per_s: float = 0.25
    approach_min_speed_m_s: float = 0.004
    # FOV cone (5.5): half-angle theta_max [deg] about the camera axis, aimed at the station's
    # fiducial centroid; slack cost sigma = 0.5 Z zeta^2 + z zeta (2.65), Z and z per step.
    fov_half_angle_deg: float = 25.0
    fov_slack_quadratic: float = 1e4
    fov_slack_linear: float = 1e2
    # Feature depths over the horizon: propagate (Z' of (2.7)) or hold the measured depths.
    propagate_depths: bool = True
    # OSQP tolerances (absolute, relative) and iteration limit of the RTI QP. 1e-3 docks exactly as
    # 1e-4 in the synthetic loop (same duration and errors) at ~25 % less solver time.
    qp_tolerance: float = 1e-3
    qp_max_iterations: int = 4000
    # Gains of the IBVS/PBVS baselines: visual-servo gain lambda [1/s], velocity-tracking gain
    # [1/s] of the saturated inner loop.
    baseline_gain: float = 0.3
    baseline_velocity_gain: float = 2.0
    # Supervisor (nested here so Scenario needs no new top-level key).
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)
    # Stuck-thruster detection and reallocation.
    thruster_monitor: ThrusterMonitorConfig = field(default_factory=ThrusterMonitorConfig)
