"""The hardware run: diagram, preflight check, wall-clock pacing, status line, clean stop.

Used by ``drake-dock hardware``. The controller is the autonomy side
(:func:`drake_dock.diagram.autonomy.add_autonomy`) or, only when asked for, a stand-in
(:class:`~drake_dock.hardware.standin_controller.StandInController`: ``hold`` or ``zero``) behind
the same ports.

Sequence: build -> simulate disarmed (the gate sends zero, reason ``not_armed``) until the
preflight check passes (odometry fresh, camera fresh and of the scenario camera's size, and, with
the autonomy side, station acquired and solver warm) -> arm -> run paced to wall clock, one
status line per second, until the duration ends, the supervisor reaches DOCKED or ABORT, Ctrl-C,
or an error inside the diagram (``crash``) -> disarm, send zero commands, close the log.
"""

import logging
import math
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from drake_dock.config.options import HARDWARE_CONTROLLERS
from drake_dock.control.supervisor_logic import AbortReason, Phase
from drake_dock.diagram.builder import DockingDiagram, build_diagram
from drake_dock.diagram.mcap_recorder import McapRecorder
from drake_dock.hardware.event_log import resolve_log_path
from drake_dock.hardware.lcm_io import phase_text
from drake_dock.hardware.robot_io import HardwareIo, HardwareRobot, configure_hardware_simulator
from drake_dock.hardware.standin_controller import StandInController

_log = logging.getLogger(__name__)


@dataclass
class HardwareDiagram:
    """The docking diagram on the hardware robot side, and which controller flies it."""

    built: DockingDiagram
    controller: str

    @property
    def diagram(self):
        return self.built.diagram

    @property
    def io(self) -> HardwareIo:
        return self.built.robot.io

    def close(self) -> None:
        self.built.close()


def build_hardware_diagram(
    scenario, controller: str = "autonomy", drake_lcm=None
) -> HardwareDiagram:
    """The one builder's diagram with the hardware robot side, commanded by the autonomy side
    or, only when asked for, the ``hold`` / ``zero`` stand-in (a failure to build the autonomy is
    an error, never a silent pose hold)."""
    if controller not in HARDWARE_CONTROLLERS:
        raise ValueError(f"controller {controller!r} is not one of {HARDWARE_CONTROLLERS}")
    if scenario.io == "ros2":
        # rclpy is the optional [ros2] extra: only the ROS 2 robot side imports it.
        from drake_dock.hardware.ros2_io import Ros2Robot

        robot = Ros2Robot(scenario)
    else:
        robot = HardwareRobot(scenario, drake_lcm=drake_lcm)
    commander = None
    if controller != "autonomy":
        max_age = scenario.hardware.safety.max_odometry_age_s
        commander = StandInController(scenario.vehicle, controller, max_age_s=max_age)
    built = build_diagram(scenario, robot=robot, commander=commander)
    built.diagram.set_name(f"drake_dock_hardware_{scenario.io}")
    return HardwareDiagram(built, controller)


def _autonomy_value(hardware: HardwareDiagram, context, name: str):
    """The commander's output ``name`` in the root ``context``, or None when it has none."""
    commander = hardware.built.commander
    if hardware.controller != "autonomy" or not commander.HasOutputPort(name):
        return None
    return commander.GetOutputPort(name).Eval(commander.GetMyContextFromRoot(context))


def preflight(hardware: HardwareDiagram, context=None) -> dict[str, bool | None]:
    """The checks before any thrust; None = not applicable to this controller."""
    io = hardware.io
    safety = io.gate.safety
    odometry_age, camera_age = io.data_age()
    camera_stats = io.camera_stats()
    checks: dict[str, bool | None] = {
        "odometry_fresh": odometry_age <= safety.max_odometry_age_s,
        "camera_fresh": camera_age <= safety.max_camera_age_s or not safety.require_camera,
        # Frames of another size than the scenario's camera are refused (FrameSizeMismatch).
        "camera_size": camera_stats.last_size_mismatch_time < camera_stats.last_accept_time
        or not camera_stats.size_mismatch,
        "station_acquired": None,
        "solver_warm": None,
    }
    if io.mavlink is not None:
        checks["link_up"] = io.mavlink.bridge.link_ok()
    if hasattr(io, "preflight_checks"):  # the ROS 2 side's CameraInfo check
        checks.update(io.preflight_checks())
    if context is not None:
        phase = _autonomy_value(hardware, context, "phase")
        if phase is not None:  # past SEARCH, not in ABORT
            checks["station_acquired"] = round(phase[0]) not in (Phase.SEARCH, Phase.ABORT)
        solve_ms = _autonomy_value(hardware, context, "solve_time_ms")
        if solve_ms is not None:  # warm once the controller has solved at least once
            checks["solver_warm"] = bool(solve_ms[0] > 0)
    return checks


def status_line(hardware: HardwareDiagram, t: float, context=None) -> str:
    """One line: phase, data ages, features, solve time, counters."""
    io = hardware.io
    odometry_age, camera_age = io.data_age()
    gate = io.gate
    phase = "ARMED" if gate.armed else "STANDBY"
    features = solve = "n/a"
    if context is not None:
        code = _autonomy_value(hardware, context, "phase")
        if code is not None:
            phase = phase_text(code[0])
        valid = _autonomy_value(hardware, context, "features_valid")
        if valid is not None:
            features = f"{int(sum(v > 0.5 for v in valid))}/{len(valid)}"
        solve_ms = _autonomy_value(hardware, context, "solve_time_ms")
        if solve_ms is not None:
            solve = f"{solve_ms[0]:.1f}ms"
    if gate.current_reason and gate.armed:
        phase = f"{phase}+ZERO({gate.current_reason})"
    return (
        f"t={t:7.1f}s  phase={phase:<24} pose_age={_ms(odometry_age)}  "
        f"camera_age={_ms(camera_age)}  features_valid={features}  solve={solve}  "
        f"malformed={io.malformed_count()}  cmds={gate.sent_count} zeroed={gate.zeroed_count}"
    )


def preflight_problems(hardware: HardwareDiagram, checks: dict) -> list[str]:
    """One sentence per failed preflight check, saying what to do about it."""
    io = hardware.io
    safety = io.gate.safety
    odometry_age, camera_age = io.data_age()
    texts = {
        "odometry_fresh": f"no odometry newer than {safety.max_odometry_age_s} s "
        f"(newest: {_age_text(odometry_age)})",
        "camera_fresh": f"no camera frame newer than {safety.max_camera_age_s} s "
        f"(newest accepted: {_age_text(camera_age)})",
        "camera_size": io.camera_stats().size_mismatch
        + " (drake-dock emulate publishes the scenario's size by default; set camera.width, "
        "camera.height and the intrinsics of the scenario to the camera's)",
        "station_acquired": "the station was not found (supervisor still in SEARCH, or ABORT)",
        "solver_warm": "the controller has not solved yet",
        "link_up": "the MAVLink link is down (no heartbeat or odometry)",
    }
    if hasattr(io, "preflight_problem"):
        for name in checks:
            texts.setdefault(name, io.preflight_problem(name))
    return [f"{name}: {texts.get(name, 'failed')}" for name, ok in checks.items() if ok is False]


def _age_text(age: float) -> str:
    return "never" if not math.isfinite(age) else f"{age:.2f} s old"


def _ms(age: float) -> str:
    return "  never" if not math.isfinite(age) else f"{1e3 * age:5.0f}ms"


def run_hardware(
    scenario,
    *,
    duration_s: float,
    controller: str = "autonomy",
    preflight_timeout_s: float = 10.0,
    out=sys.stdout,
    drake_lcm=None,
    stop_at_end_phase: bool = True,
    mcap_path: str | None = None,
) -> dict:
    """Run a hardware session; returns a summary dict (also on Ctrl-C or a crash).

    ``stopped_by``: ``duration``, ``docked`` / ``abort`` (the supervisor's end phases, with
    ``stop_at_end_phase``), ``ctrl_c``, ``preflight_failed`` or ``crash`` (an exception inside
    the diagram; ``error`` and ``traceback`` say which). Zero thrust is sent in every case.
    """
    hardware = build_hardware_diagram(scenario, controller, drake_lcm)
    if hardware.controller == "autonomy":
        _log.warning("autonomy side: preflight waits for the station (phase past SEARCH)")
    io = hardware.io
    io.gate.disarm()
    simulator = Simulator(hardware.diagram)
    configure_hardware_simulator(simulator)
    recorder = _mcap_recorder(hardware, scenario, mcap_path, io.log.path)
    if recorder is not None:
        simulator.set_monitor(lambda root_context: _record(recorder, root_context))
    simulator.Initialize()
    simulator.ResetStatistics()
    summary = {
        "controller": hardware.controller,
        "preflight": None,
        "armed": False,
        "stopped_by": "duration",
        "log": str(io.log.path) if io.log.path else None,
        "mcap": str(recorder.path) if recorder is not None else None,
    }
    context = simulator.get_context()
    ctrl_c = _CtrlC()
    try:
        checks = _wait_for_preflight(hardware, simulator, preflight_timeout_s, ctrl_c)
        summary["preflight"] = checks
        print("preflight: " + ", ".join(f"{k}={_check(v)}" for k, v in checks.items()), file=out)
        if any(v is False for v in checks.values()):
            summary["stopped_by"] = "preflight_failed"
            summary["problems"] = preflight_problems(hardware, checks)
            for problem in summary["problems"]:
                print(f"  {problem}", file=out)
            return summary
        if not _wait_for_dock_call(hardware, simulator, ctrl_c, out):
            summary["stopped_by"] = "abort: service" if io.abort_requested() else "no_dock_call"
            return summary
        io.gate.arm()
        summary["armed"] = True
        simulator.ResetStatistics()  # pace from here: no catching up on the preflight's time
        summary["armed_at_s"] = context.get_time()
        summary["stopped_by"] = _run_armed(
            hardware, simulator, duration_s, ctrl_c, out, stop_at_end_phase
        )
    except KeyboardInterrupt:
        summary["stopped_by"] = "ctrl_c"
    except (Exception, SystemExit) as error:  # noqa: BLE001 - a crash inside the diagram
        # (pydrake turns a failed C++ assertion into SystemExit): stop safely and report it.
        summary["stopped_by"] = "crash"
        summary["error"] = f"{type(error).__name__}: {error}"
        summary["traceback"] = traceback.format_exc()
    finally:
        ctrl_c.restore()
        io.send_zero()
        summary["end_time_s"] = context.get_time()
        estimate = _autonomy_value(hardware, context, "station_pose_estimate")
        if estimate is not None:  # GO-ICP runs on the main thread: the loop stalls this long
            summary["goicp_runtime_s"] = estimate.goicp_runtime()
        summary.update(
            commands_sent=io.gate.sent_count,
            commands_zeroed=io.gate.zeroed_count,
            malformed=io.malformed_count(),
            # (the ROS 2 robot side keeps no such count)
            not_newer=getattr(io, "not_newer_count", lambda: 0)(),
            zero_events=[reason for _, reason in io.gate.events],
        )
        hardware.close()  # the links, the log and the pipelined stages' worker processes
        if recorder is not None:
            try:
                summary["mcap_messages"] = recorder.close()
            except RuntimeError as error:  # the log's writer failed: the run's summary stands
                summary["mcap_error"] = str(error)
                print(f"MCAP log incomplete: {error}", file=sys.stderr)
        stopped = summary["stopped_by"]
        if stopped == "crash":
            print(summary["traceback"], file=sys.stderr)
            stopped = f"crash: {summary['error']}"
        print(f"stopped ({stopped}): zero thrust sent", file=out)
    return summary


def _mcap_recorder(hardware, scenario, mcap_path, log_path) -> McapRecorder | None:
    """The run's MCAP recorder: at ``mcap_path`` ("none": no recorder), else beside the event
    log (same name, .mcap), else in ``hardware.log_path`` when that is a directory."""
    if mcap_path == "none":
        return None
    if not mcap_path:
        if log_path is not None:
            mcap_path = Path(log_path).with_suffix(".mcap")
        elif scenario.hardware.log_path:
            resolved = resolve_log_path(scenario.hardware.log_path)
            mcap_path = resolved.with_suffix(".mcap") if resolved is not None else None
    if not mcap_path:
        return None
    return McapRecorder(hardware.built, mcap_path, wall_clock=True, station_truth=False)


def _record(recorder: McapRecorder, root_context):
    recorder.record(root_context)
    return EventStatus.Succeeded()


def _wait_for_preflight(hardware, simulator, timeout_s: float, ctrl_c) -> dict:
    """Simulate disarmed in 0.1 s chunks until every preflight check passes or ``timeout_s``."""
    context = simulator.get_context()
    start = time.monotonic()
    checks = preflight(hardware)
    while time.monotonic() - start < timeout_s:
        simulator.AdvanceTo(context.get_time() + 0.1)
        ctrl_c.check()
        checks = preflight(hardware, context)
        if all(v is not False for v in checks.values()):
            break
    return checks


def _wait_for_dock_call(hardware, simulator, ctrl_c, out) -> bool:
    """ROS 2: simulate disarmed (zero thrust) until the dock service is called; False when it was
    not within ``ros2.dock_wait_s`` or abort was called instead. Other protocols: True."""
    io = hardware.io
    if not hasattr(io, "awaiting_dock") or not io.awaiting_dock():
        return True
    config = hardware.built.scenario.ros2
    print(
        f"preflight passed: waiting for the dock service ({config.dock_service}, "
        "std_srvs/srv/Trigger); zero thrust until then",
        file=out,
        flush=True,
    )
    context = simulator.get_context()
    start = time.monotonic()
    while io.awaiting_dock() and not io.abort_requested():
        if time.monotonic() - start > config.dock_wait_s:
            return False
        simulator.AdvanceTo(context.get_time() + 0.1)
        ctrl_c.check()
    return not io.abort_requested()


def _run_armed(hardware, simulator, duration_s: float, ctrl_c, out, stop_at_end_phase) -> str:
    """Advance paced to the wall clock for ``duration_s`` (bounded, 0.1 s chunks) with a status
    line per second; returns why it stopped (duration, docked, abort: REASON)."""
    context = simulator.get_context()
    t_end = context.get_time() + duration_s
    next_status = 0.0
    for _ in range(int(math.ceil(duration_s / 0.1)) + 1):
        if context.get_time() >= t_end:
            break
        simulator.AdvanceTo(min(context.get_time() + 0.1, t_end))
        ctrl_c.check()
        if getattr(hardware.io, "abort_requested", lambda: False)():
            return "abort: service"
        if context.get_time() >= next_status:
            next_status = context.get_time() + 1.0
            print(status_line(hardware, context.get_time(), context), file=out, flush=True)
        phase = _autonomy_value(hardware, context, "phase")
        if stop_at_end_phase and phase is not None:
            code = round(phase[0])
            if code == Phase.DOCKED:
                print(status_line(hardware, context.get_time(), context), file=out, flush=True)
                return "docked"
            if code == Phase.ABORT:
                reason = _autonomy_value(hardware, context, "abort_reason")
                text = AbortReason(round(reason[0])).text if reason is not None else ""
                return f"abort: {text}" if text else "abort"
    return "duration"


class _CtrlC:
    """SIGINT sets a flag that the run checks between 0.1 s chunks (``check`` raises
    KeyboardInterrupt there, at a known place). The default handler raises wherever the main
    thread is; once in the test suite a run went on to its preflight timeout after a Ctrl-C,
    most likely because the KeyboardInterrupt was raised inside a Python callback called from
    Drake's C++ (LCM handling) and lost there. Installed only in the main thread."""

    def __init__(self):
        self._pressed = False
        self._previous = None
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._on_sigint)

    def _on_sigint(self, signum, frame) -> None:
        self._pressed = True

    def check(self) -> None:
        if self._pressed:
            raise KeyboardInterrupt

    def restore(self) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


def _check(value) -> str:
    return "n/a" if value is None else ("ok" if value else "FAIL")
