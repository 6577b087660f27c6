"""Record a docking diagram's signals to an MCAP file (:mod:`drake_dock.util.mcap_log`).

:class:`McapRecorder` samples the exported ports of the robot side and the commander of a built
:class:`~drake_dock.diagram.builder.DockingDiagram` from a simulator monitor (called after every
step), each signal at its own period, so the diagram itself stays as built: colour (JPEG) and
depth images of new frames, the robot and estimated station poses as transforms, the predicted
path, the fiducials with their desired positions s*, phase, weights, Lyapunov values and rates,
thrust and solve times. Ports a commander does not have (a stand-in) are left out.

In simulation a recorded image costs the camera a drawing (render and noise: ~20 ms for a
640x480 colour frame near the station) unless the autonomy reads that frame too. Given
``frames`` (:func:`drake_dock.diagram.autonomy.camera_frames_read`) the recorder takes, once an
image is due, the next frame the autonomy reads: it is drawn once for both (the monitor runs
before the reader's update at that instant, and the blob detector's window is then cut from
the whole frame).
"""

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drake_dock.control.supervisor_logic import AbortReason, Phase
from drake_dock.perception.features import desired_features
from drake_dock.util.mcap_log import FoxgloveMcapWriter
from drake_dock.vehicle.frames import X_BO, pose_from_planar


@dataclass
class McapPeriods:
    """Sampling periods [s] of the recorded signals."""

    signals_s: float = 0.05
    color_s: float = 0.2
    depth_s: float = 0.5
    path_s: float = 0.2


class McapRecorder:
    """Samples ``built``'s ports into an MCAP file at ``path``.

    ``wall_clock``: stamp with Unix time (hardware runs) instead of simulated time.
    ``station_truth``: also write the scenario's station pose (frame ``station``), the ground
    truth of a simulation. ``frames``: {"color" / "depth": which frames to take, a function of
    the capture time}; without an entry, the newest frame when due.
    """

    def __init__(
        self,
        built,
        path: str | Path,
        *,
        wall_clock: bool = False,
        station_truth: bool = True,
        periods: McapPeriods | None = None,
        frames: dict[str, Callable[[float], bool]] | None = None,
    ):
        self._built = built
        self.writer = FoxgloveMcapWriter(path)
        self.path = self.writer.path
        self._wall_clock = wall_clock
        self._station_truth = station_truth
        self._periods = periods or McapPeriods()
        self._frames = dict(frames or {})
        self._due = {"signals": 0.0, "color": 0.0, "depth": 0.0, "path": 0.0}
        self._last_frame_time = {"color": math.nan, "depth": math.nan}
        scenario = built.scenario
        self._K = scenario.camera.intrinsics()
        self._size = (scenario.camera.width, scenario.camera.height)
        self._s_star = desired_features(self._K)[0]
        self._X_WS = scenario.station_pose.pose_W().GetAsMatrix4()
        self._X_BO = X_BO().GetAsMatrix4()
        self._horizon = scenario.control.horizon_steps
        self._calibrated = False

    def _value(self, system, root_context, name: str):
        if not system.HasOutputPort(name):
            return None
        port = system.GetOutputPort(name)
        return port.Eval(system.GetMyContextFromRoot(root_context))

    def _stamp_ns(self, t: float) -> int:
        return time.time_ns() if self._wall_clock else int(round(1e9 * t))

    def record(self, root_context) -> None:
        """Write what is due at the context's time (cheap when nothing is)."""
        t = root_context.get_time()
        due = self._due
        if t < min(due.values()):
            return
        t_ns = self._stamp_ns(t)
        periods = self._periods
        if self._advance("signals", t, periods.signals_s):
            self._record_signals(root_context, t_ns)
        if self._advance("path", t, periods.path_s):
            self._record_path(root_context, t_ns)
        for kind in ("color", "depth"):
            if t >= due[kind] and self._record_image(root_context, t_ns, kind):
                self._advance(kind, t, getattr(periods, f"{kind}_s"))

    def _advance(self, name: str, t: float, period: float) -> bool:
        """True when ``name`` is due at ``t``; its next due time is then the next multiple of
        ``period`` (a sample per period, on the grid, whatever the simulator's steps)."""
        due = self._due[name]
        if t < due:
            return False
        self._due[name] = due + period * (math.floor((t - due) / period) + 1)
        return True

    def _record_signals(self, root_context, t_ns: int) -> None:
        robot, commander, writer = self._built.robot, self._built.commander, self.writer
        x6 = self._value(robot, root_context, "robot_state")
        transforms = [("map", "base_link", pose_from_planar(*x6[:3]).GetAsMatrix4())]
        transforms.append(("base_link", "camera_optical", self._X_BO))
        if self._station_truth:
            transforms.append(("map", "station", self._X_WS))
        estimate = self._value(commander, root_context, "pose_estimate")
        if estimate is not None and estimate[3] > 0.5:
            X_WS_hat = pose_from_planar(*estimate[:3]).GetAsMatrix4()
            transforms.append(("map", "station_estimate", X_WS_hat))
        writer.write_transforms(t_ns, transforms)
        thrust = self._value(commander, root_context, "thrust_command")
        writer.write_json("/control/thrust", t_ns, {"u": [float(v) for v in thrust]})
        phase = self._value(commander, root_context, "phase")
        if phase is not None:
            code = int(round(phase[0]))
            reason = self._value(commander, root_context, "abort_reason")
            reason_text = AbortReason(int(round(reason[0]))).text if reason is not None else ""
            name = Phase(code).name if code in set(Phase) else str(code)
            writer.write_json(
                "/autonomy/phase", t_ns, {"phase": code, "name": name, "abort_reason": reason_text}
            )
        weights = self._value(commander, root_context, "weights")
        if weights is not None:
            writer.write_json(
                "/autonomy/weights", t_ns, {"w_p": float(weights[0]), "w_s": float(weights[1])}
            )
        lyapunov = self._value(commander, root_context, "lyapunov")
        if lyapunov is not None:
            names = ("V_p", "V_s", "dV_p", "dV_s")
            writer.write_json(
                "/autonomy/lyapunov", t_ns, {k: float(v) for k, v in zip(names, lyapunov)}
            )
        solve = self._value(commander, root_context, "solve_time_ms")
        if solve is not None:
            writer.write_json("/control/solve_time", t_ns, {"ms": float(solve[0])})
        features = self._value(commander, root_context, "features_px")
        valid = self._value(commander, root_context, "features_valid")
        if features is not None and valid is not None:
            detected = np.asarray(features).reshape(-1, 2)
            writer.write_features(t_ns, detected, [v > 0.5 for v in valid], self._s_star)

    def _record_path(self, root_context, t_ns: int) -> None:
        trajectory = self._value(self._built.commander, root_context, "predicted_trajectory")
        if trajectory is None:
            return
        states = np.asarray(trajectory, dtype=float).reshape(self._horizon + 1, 6)
        poses = states[np.all(np.isfinite(states[:, :3]), axis=1), :3]
        if len(poses) and np.any(poses != 0):
            self.writer.write_path(t_ns, poses)

    def _record_image(self, root_context, t_ns: int, kind: str) -> bool:
        """Write the frame shown if it is a new one to take; whether it was written."""
        robot = self._built.robot
        frame_time = self._value(robot, root_context, "frame_time")
        if frame_time is None or frame_time[0] < 0:
            return False
        if frame_time[0] == self._last_frame_time[kind]:
            return False  # no new frame since the last one written
        take = self._frames.get(kind)
        if take is not None and not take(float(frame_time[0])):
            return False  # a frame nobody else reads: wait for the next one that is read
        self._last_frame_time[kind] = float(frame_time[0])
        if not self._calibrated:
            self.writer.write_calibration(t_ns, self._K, *self._size)
            self._calibrated = True
        image = self._value(robot, root_context, f"{kind}_image")
        if kind == "color":
            self.writer.write_color(t_ns, image.data)
        else:
            self.writer.write_depth(t_ns, image.data)
        return True

    def close(self) -> dict:
        """Finish the file; returns the message count per topic."""
        self.writer.close()
        return dict(self.writer.counts)
