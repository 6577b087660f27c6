"""One docking episode: build, simulate with a ground-truth judge, log, measure, plot."""

import copy
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import EventStatus
from tqdm import tqdm

from drake_dock.config.scenario import PlanarPose, Scenario, SimulationConfig, draw_initial_pose
from drake_dock.control.supervisor_logic import AbortReason, Phase
from drake_dock.diagram.autonomy import camera_frames_read
from drake_dock.diagram.builder import build_diagram
from drake_dock.diagram.mcap_recorder import McapRecorder
from drake_dock.evaluation.metrics import EpisodeLog, compute_metrics, judged_outcome
from drake_dock.evaluation.outputs import write_json, write_replay_html
from drake_dock.evaluation.plots import plot_episode
from drake_dock.perception.features import X_WO_from_robot_pose, project_points
from drake_dock.sim.faults import of_kind, station_at
from drake_dock.sim.models import on_lab_floor
from drake_dock.sim.world import episode_world
from drake_dock.station.docking import DockingJudge
from drake_dock.station.geometry import VIEW_CHECK_POINT_S, docked_robot_pose_W

# The station centre (on the fiducial panel) must project this far inside the image at the start.
FOV_MARGIN_PX = 20
MAX_START_DRAWS = 1000
# A start keeps this far from the lab's walls and floor edges: the hull's radius and a margin [m].
START_CLEARANCE_M = 0.4
# After a stale-odometry abort the episode runs on for the blind brake's bound and this long, so
# the judge sees where the brake left the robot [s].
BLIND_BRAKE_SETTLE_S = 0.5


@dataclass
class EpisodeResult:
    """What one episode produced."""

    metrics: dict
    log: EpisodeLog
    initial_pose: PlanarPose


def station_in_view(scenario: Scenario, pose: PlanarPose) -> bool:
    """Does the station's view-check point (station.geometry.VIEW_CHECK_POINT_S) project inside
    the image (with a margin) from ``pose``?"""
    centre_W = scenario.station_pose.pose_W().multiply(np.array(VIEW_CHECK_POINT_S))
    uv, Z = project_points(
        centre_W[None, :],
        X_WO_from_robot_pose(pose.xy_yaw()),
        scenario.camera.intrinsics(),
    )
    cam = scenario.camera
    u, v = uv[0]
    return bool(
        Z[0] > 0.3
        and FOV_MARGIN_PX <= u <= cam.width - FOV_MARGIN_PX
        and FOV_MARGIN_PX <= v <= cam.height - FOV_MARGIN_PX
    )


def choose_initial_pose(scenario: Scenario, rng: np.random.Generator) -> tuple[PlanarPose, int]:
    """The start pose: fixed, or drawn from ``randomize``, redrawn (and counted) off the lab's
    free floor (START_CLEARANCE_M from its walls) and while the station is out of view (unless
    ``randomize.redraw_out_of_view`` is off)."""
    r = scenario.randomize
    if not (r.x or r.y or r.yaw_deg or r.station_x_m):
        return copy.deepcopy(scenario.robot_initial_pose), 0
    for redraws in range(MAX_START_DRAWS):
        pose = draw_initial_pose(scenario, rng)
        if not on_lab_floor(pose.x, pose.y, START_CLEARANCE_M):
            continue
        if not r.redraw_out_of_view or station_in_view(scenario, pose):
            return pose, redraws
    raise ValueError(
        f"no start on the lab floor{' with the station in view' if r.redraw_out_of_view else ''}"
        f" after {MAX_START_DRAWS} draws from randomize ranges"
    )


def prepare_scenario(scenario: Scenario, *, mode: str | None = None, seed: int | None = None):
    """A copy with mode/seed overrides and the start pose chosen; returns (scenario, redraws)."""
    s = copy.deepcopy(scenario)
    if mode is not None:
        s.weighting.mode = mode
    if seed is not None:
        s.seed = int(seed)
    rng = np.random.default_rng([s.seed, 7919])
    s.robot_initial_pose, redraws = choose_initial_pose(s, rng)
    return s, redraws


def run_episode(
    scenario: Scenario,
    *,
    out: Path | None = None,
    meshcat=None,
    progress: bool = False,
    plots: bool = True,
    oracle_station_pose: bool = False,
    mcap_path: Path | None = None,
) -> EpisodeResult:
    """Simulate until docked (ground truth), aborted, or ``max_duration_s``; write outputs to out.

    ``scenario`` should come from :func:`prepare_scenario` (start pose already chosen).
    ``mcap_path``: also record the episode there (:mod:`drake_dock.diagram.mcap_recorder`).
    """
    built = build_diagram(scenario, meshcat=meshcat, oracle_station_pose=oracle_station_pose)
    recorder = None
    if mcap_path is not None:
        frames = camera_frames_read(scenario, oracle_station_pose)
        recorder = McapRecorder(built, mcap_path, frames=frames)
    try:
        log, metrics, station = _simulate(built, scenario, meshcat, progress, recorder)
    finally:
        built.close()  # the pipelined stages' worker processes
        if recorder is not None:
            recorder.close()
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "metrics.json", metrics)
        if plots:
            plot_episode(
                log,
                out,
                station_xy_yaw=station,
                K=scenario.camera.intrinsics(),
                phase_names={int(p): p.name for p in Phase},
                title=f"({scenario.weighting.mode})",
            )
        if meshcat is not None:
            write_replay_html(meshcat, out / "replay.html")
    return EpisodeResult(metrics, log, scenario.robot_initial_pose)


def _simulate(built, scenario: Scenario, meshcat, progress: bool, recorder=None):
    """Run the built diagram until docked, aborted or max_duration_s; (log, metrics, station)."""
    simulator = Simulator(built.diagram)
    configure_integrator(simulator, scenario.simulation)
    context = simulator.get_mutable_context()
    # Ground truth from the robot side (the plant's state), the phase from the autonomy side.
    robot, autonomy = built.robot, built.commander
    robot_context = robot.GetMyContextFromRoot(context)
    autonomy_context = autonomy.GetMyContextFromRoot(context)
    state_port = robot.GetOutputPort("true_state")  # the judge's ground truth
    phase_port = autonomy.GetOutputPort("phase")
    reason_port = autonomy.GetOutputPort("abort_reason")
    station = scenario.station_pose.xy_yaw()
    judge = DockingJudge(station, scenario.docking, scenario.vehicle)
    # A station_bump moves the station the judge measures against (the plant's contact and the
    # camera's scene move it too).
    bumps = of_kind(episode_world(scenario).faults, "station_bump")
    outcome = {"abort": None, "final_phase": None}
    # A supervisor that declares DOCKED where the judge sees no dock gets this long [s] before
    # the episode ends (the judge's dwell may still be running).
    grace_s = scenario.docking.dwell_s + 2.0
    blind_brake_s = scenario.recovery.blind_brake_max_s
    blind_brake_wait_s = blind_brake_s + BLIND_BRAKE_SETTLE_S if blind_brake_s > 0 else 0.0

    def monitor(root_context):
        if recorder is not None:
            recorder.record(root_context)
        t = root_context.get_time()
        phase = int(phase_port.Eval(autonomy_context)[0])
        if bumps:
            judge.move_station(station_at(bumps, station, t))
        judge.update(t, state_port.Eval(robot_context), mating_attempt=phase == Phase.DOCK)
        if judge.finished:
            return EventStatus.ReachedTermination(built.diagram, "docking judged")
        if phase == Phase.ABORT:
            reason = AbortReason(int(reason_port.Eval(autonomy_context)[0]))
            outcome.update(abort=reason.text or "abort", final_phase=Phase.ABORT)
            aborted_s = outcome.setdefault("aborted_s", t)
            # After a stale-odometry abort the blind brake is still at work: the episode (and
            # the judge's "at rest after the abort") waits for it.
            if reason == AbortReason.STALE_DATA and t < aborted_s + blind_brake_wait_s:
                return EventStatus.Succeeded()
            return EventStatus.ReachedTermination(built.diagram, "abort")
        if phase == Phase.DOCKED:
            declared = outcome.setdefault("docked_declared_s", t)
            if t - declared > grace_s:
                outcome.update(abort="not_mated", final_phase=Phase.DOCKED)
                return EventStatus.ReachedTermination(built.diagram, "docked without mating")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    if meshcat is not None:
        meshcat.StartRecording(set_visualizations_while_recording=False)
    simulator.Initialize()  # includes waiting for the pipelined stages' worker processes
    wall_start = time.perf_counter()
    docked_pose = docked_robot_pose_W(station)

    def status_text() -> str:
        phase = Phase(int(phase_port.Eval(autonomy_context)[0])).name
        x6 = state_port.Eval(robot_context)
        distance = float(np.hypot(*(x6[:2] - docked_pose[:2])))
        return f"dock {phase:<7} {distance:5.2f} m to the docked pose"

    _advance(simulator, scenario.max_duration_s, progress, status_text)
    wall = time.perf_counter() - wall_start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    log = collect_log(built, context)
    station = judge.station_xy_yaw  # where the station ended (a station_bump moves it)
    abort_reason = judge.failure or outcome["abort"]
    if abort_reason is None and judge.docked_time_s is None and judge.missed_contacts:
        abort_reason = f"timeout after {judge.missed_contacts[-1].why}"
    metrics = compute_metrics(
        log,
        station_xy_yaw=station,
        K=scenario.camera.intrinsics(),
        docked_time_s=judge.docked_time_s,
        abort_reason=abort_reason,
        goicp_runtime_s=autonomy.GetOutputPort("station_pose_estimate")
        .Eval(autonomy_context)
        .goicp_runtime(),
        real_time_factor=context.get_time() / wall if wall > 0 else None,
        phase_codes={p.name: int(p) for p in Phase},
        first_contact_s=judge.first_contact_time_s,
        magnet_capture=scenario.simulation.magnet_capture,
        tolerances=scenario.docking,
        vehicle=scenario.vehicle,
    )
    metrics.update(
        judged_outcome(
            judge,
            success=judge.docked_time_s is not None,
            attempts=metrics["attempts"],
            aborted=outcome["final_phase"] is not None,
            final_x6=state_port.Eval(robot_context),
            log=log,
            max_data_age_s=scenario.control.supervisor.max_data_age_s,
            blind_brake_s=scenario.recovery.blind_brake_max_s,
            hull_radius_m=scenario.vehicle.hull_radius_m,
        )
    )
    if judge.first_contact is not None:
        metrics["contact_closing_speed_m_s"] = judge.first_contact.closing_speed_m_s
        metrics["contact_speed_m_s"] = judge.first_contact.contact_speed_m_s
    metrics["mode"] = scenario.weighting.mode
    metrics["seed"] = scenario.seed
    metrics["faults"] = fault_windows(episode_world(scenario).faults, context.get_time())
    metrics["initial_pose"] = {
        "x": scenario.robot_initial_pose.x,
        "y": scenario.robot_initial_pose.y,
        "yaw_deg": scenario.robot_initial_pose.yaw_deg,
    }
    return log, metrics, station


def configure_integrator(simulator, config: SimulationConfig) -> None:
    """The plant's integrator as simulation.integrator says: fixed-step RK2, or the simulator's
    default error-controlled RK3 at integrator_accuracy."""
    if config.integrator == "runge_kutta2":
        ResetIntegratorFromFlags(simulator, "runge_kutta2", config.integrator_step_s)
        return
    simulator.get_mutable_integrator().set_target_accuracy(config.integrator_accuracy)


def fault_windows(faults, end_s: float) -> str:
    """The episode's faults that began before its end, as "kind start-end s" joined by "; "
    (a fault drawn to start after the robot docked never struck)."""
    struck = [f for f in faults if f.start_s < end_s]
    return "; ".join(f"{f.kind} {f.start_s:.1f}-{min(f.end_s, end_s):.1f} s" for f in struck)


def _advance(simulator, t_end: float, progress: bool, status_text=None) -> None:
    """AdvanceTo in 0.5 s chunks until ``t_end`` or the monitor's termination. With
    ``progress``, one line shows simulated and wall time and ``status_text()`` (the phase and
    the distance to the docked pose): no ETA, since an episode ends when it docks, not at the
    time limit."""
    context = simulator.get_context()
    with tqdm(
        total=round(t_end, 1),
        unit="sim s",
        desc="dock",
        disable=not progress,
        bar_format="{desc}: {n:.1f} sim s of at most {total:.0f} [{elapsed} wall]",
    ) as bar:
        while context.get_time() < t_end - 1e-9:
            t_before = context.get_time()
            status = simulator.AdvanceTo(min(t_end, t_before + 0.5))
            if status_text is not None:
                bar.set_description_str(status_text(), refresh=False)
            bar.update(context.get_time() - t_before)
            if status.reason() == status.ReturnReason.kReachedTerminationCondition:
                break


def collect_log(built, context) -> EpisodeLog:
    """Resample every logger onto the robot-state logger's time base."""
    base = built.logger("robot_state").FindLog(context)
    times = base.sample_times()

    def resampled(name: str, size: int) -> np.ndarray:
        logger = built.logger(name)
        if logger is None:
            return np.zeros((len(times), size))
        log = logger.FindLog(context)
        t, data = log.sample_times(), log.data().T
        if len(t) == 0:
            return np.zeros((len(times), size))
        index = np.clip(np.searchsorted(t, times + 1e-9, side="right") - 1, 0, len(t) - 1)
        return data[index]

    solve_logger = built.logger("solve_ms")
    solve = solve_logger.FindLog(context).data()[0] if solve_logger is not None else np.zeros(0)
    return EpisodeLog(
        times=times,
        robot_state=base.data().T,
        phase=resampled("phase", 1)[:, 0].astype(int),
        attempt=_logged_codes(built, "attempt", resampled),
        abort_reason=_logged_codes(built, "abort_reason", resampled),
        features_px=resampled("features_px", 8),
        features_valid=resampled("features_valid", 4),
        pose_estimate=resampled("pose_estimate", 4),
        weights=resampled("weights", 2),
        lyapunov=resampled("lyapunov", 4),
        thrust=resampled("thrust", 4),
        solve_ms=solve,
        data_age=resampled("data_age", 2) if built.logger("data_age") else None,
        thruster_fault=resampled("thruster_fault", 3) if built.logger("thruster_fault") else None,
    )


def _logged_codes(built, name: str, resampled) -> np.ndarray | None:
    """An integer code signal (attempt, abort reason) on the log's time base, None if unlogged."""
    if built.logger(name) is None:
        return None
    return np.rint(resampled(name, 1)[:, 0]).astype(int)


def measure_real_time_factor(scenario: Scenario, duration_s: float = 10.0) -> float:
    """Simulated seconds per wall-clock second of the full closed loop over ``duration_s``."""
    s, _ = prepare_scenario(scenario)
    s.max_duration_s = duration_s
    result = run_episode(s, plots=False)
    return float(result.metrics["real_time_factor"])


def dock(scenario, out: Path, *, mode=None, seed=None, live_meshcat=False, mcap_path=None) -> dict:
    """Run one episode with Meshcat recording (and an MCAP log at ``mcap_path``); print a
    one-screen summary; return the metrics."""
    prepared, redraws = prepare_scenario(scenario, mode=mode, seed=seed)
    meshcat = Meshcat()
    if live_meshcat:
        print(f"Meshcat: {meshcat.web_url()}")
    result = run_episode(prepared, out=out, meshcat=meshcat, progress=True, mcap_path=mcap_path)
    print_summary(result.metrics, out)
    return result.metrics


def print_summary(metrics: dict, out: Path) -> None:
    """One screen of the episode: outcome, durations, steady state, estimate, solver, files."""

    def fmt(key, unit="", scale=1.0, digits=2):
        value = metrics.get(key)
        return "-" if value is None else f"{scale * value:.{digits}f}{unit}"

    start = metrics.get("initial_pose", {})
    lines = [
        f"docking {'SUCCEEDED' if metrics['success'] else 'FAILED'}"
        + ("" if metrics["success"] else f" ({metrics.get('abort_reason')})"),
        f"  mode {metrics.get('mode')}, seed {metrics.get('seed')}, start "
        f"({start.get('x', 0):.2f} m, {start.get('y', 0):.2f} m, "
        f"{start.get('yaw_deg', 0):.1f} deg)",
        f"  docking duration   {fmt('docking_duration_s', ' s', digits=1)}"
        f"   (hybrid phase {fmt('hybrid_duration_s', ' s', digits=1)})",
        f"  steady state       features {fmt('sse_features_px', ' px')}, position "
        f"{fmt('sse_position_m', ' mm', 1000, 1)}, attitude {fmt('sse_attitude_deg', ' deg')}",
        f"  pose estimate      {fmt('pose_error_position_m', ' mm', 1000, 1)}, "
        f"{fmt('pose_error_attitude_deg', ' deg')} (GO-ICP {fmt('goicp_runtime_s', ' s')})",
        f"  MPC solve          median {fmt('mpc_solve_ms_median', ' ms', digits=1)}, p95 "
        f"{fmt('mpc_solve_ms_p95', ' ms', digits=1)}; real-time factor "
        f"{fmt('real_time_factor')}",
        f"  outputs            {out}/metrics.json, {out}/replay.html, {out}/*.png",
    ]
    print("\n".join(lines))
