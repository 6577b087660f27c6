"""A vehicle emulator: the free-flyer and its camera behind the same LCM / MAVLink protocols.

It stands in for the robot (and, for MAVLink, its PX4-style autopilot) in a separate process, so
the hardware diagram's loop really closes over the wire. Every ``1 / physics_rate_hz`` it
integrates the planar model (3.13) with ``free_flyer.rk4_step`` under the newest thrust command
(zero when none arrived for ``command_timeout_s``, like an autopilot's offboard timeout), publishes
odometry, RGB-D frames (LCM ``lcmt_image_array``; rendered with
:func:`drake_dock.rendering.render_frame` or synthetic) and, for MAVLink, heartbeats.

Fault injection for tests: ``silence_after_s`` stops every outgoing message (link loss);
``camera_silence_after_s`` stops only the frames; ``malformed_every_s`` sends garbage and
truncated messages on the odometry and camera streams.

Latency: each command echoes the newest odometry it had (LCM: ``odometry_timestamp_us``, MAVLink:
``time_usec``); the emulator matches it with its own send time. That round trip (odometry sent ->
first command echoing it received) bounds the robot side's odometry-received -> command-sent
latency from above; ``drake-dock replay`` measures the latter from the robot side's log.

The loop is single-threaded: a rendered frame holds it for the render time (measured on this
2-core machine: 24 ms at 160x120, 78 ms at 640x480), which delays the odometry behind it by as
much; synthetic frames cost nothing. The tests use synthetic frames at 10 Hz.
"""

import dataclasses
import json
import logging
import math
import select
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from drake_dock.free_flyer import planar_to_full_state, rk4_step
from drake_dock.hardware.event_log import wall_time_us
from drake_dock.hardware.lcm_io import make_image_array, make_odometry_message
from drake_dock.hardware.lcmtypes.drake_dock_lcm import thrust_command_t

_log = logging.getLogger(__name__)

# Most commands kept in the report's trace.
_TRACE_LIMIT = 20000


@dataclass
class EmulatorOptions:
    """How the emulator runs (rates [Hz], times [s] from its start)."""

    protocol: str = "lcm"
    # MAVLink URL of the robot side's socket (the emulator sends to it: udpout).
    mavlink_url: str = "udpout:127.0.0.1:14550"
    physics_rate_hz: float = 200.0
    odometry_rate_hz: float = 50.0
    camera_rate_hz: float = 10.0
    # Resolution of the published frames relative to the scenario's camera.
    image_scale: float = 0.25
    # "render" (drake_dock.rendering.render_frame) or "synthetic" (flat grey wall at 2 m).
    renderer: str = "synthetic"
    # Initial planar velocity [vx, vy (map, m/s), omega (rad/s)] added to the scenario's start.
    initial_velocity: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Stop all outgoing messages after this time (inf = never).
    silence_after_s: float = math.inf
    # Stop only the camera frames after this time.
    camera_silence_after_s: float = math.inf
    # Period of injected malformed messages (0 = none).
    malformed_every_s: float = 0.0
    # Zero thrust when no command arrived for this long.
    command_timeout_s: float = 0.5
    # MAVLink identity of the emulated autopilot.
    system_id: int = 1
    component_id: int = 1


@dataclass
class EmulatorReport:
    """What one emulator run saw; JSON-serialisable."""

    duration_s: float = 0.0
    odometry_sent: int = 0
    frames_sent: int = 0
    heartbeats_sent: int = 0
    malformed_sent: int = 0
    commands_received: int = 0
    malformed_commands: int = 0
    heartbeats_received: int = 0
    # Round trip odometry sent -> first command echoing it received [ms].
    latency_ms: list = field(default_factory=list)
    # (t [s] since start, max |u|, zeroed flag or -1 unknown) of each command received.
    command_trace: list = field(default_factory=list)
    final_state: list = field(default_factory=list)
    initial_state: list = field(default_factory=list)

    def latency_summary(self) -> dict:
        if not self.latency_ms:
            return {"n": 0, "median_ms": math.nan, "p95_ms": math.nan}
        values = np.asarray(self.latency_ms)
        return {
            "n": int(values.size),
            "median_ms": float(np.median(values)),
            "p95_ms": float(np.percentile(values, 95)),
        }

    def to_json(self) -> str:
        data = dataclasses.asdict(self)
        data["latency"] = self.latency_summary()
        return json.dumps(data, default=float)


def synthetic_frame(width: int, height: int, t: float) -> tuple[np.ndarray, np.ndarray]:
    """A grey wall 2 m away with a slowly moving bright square (so frames differ)."""
    color = np.full((height, width, 3), 120, np.uint8)
    size = max(2, width // 8)
    u0 = int((0.5 + 0.3 * math.sin(t)) * (width - size))
    v0 = (height - size) // 2
    color[v0 : v0 + size, u0 : u0 + size] = 230
    depth = np.full((height, width), 2.0, np.float32)
    return color, depth


class VehicleEmulator:
    """The emulated vehicle; :meth:`run` blocks for a bounded time."""

    def __init__(self, scenario, options: EmulatorOptions):
        self.scenario = scenario
        self.options = options
        pose = scenario.robot_initial_pose
        v = list(options.initial_velocity) + [0.0] * (3 - len(options.initial_velocity))
        self.x6 = np.array([pose.x, pose.y, pose.yaw_rad, v[0], v[1], v[2]], dtype=float)
        self.report = EmulatorReport(initial_state=self.x6.tolist())
        self._u = np.zeros(4)
        self._u_time = -math.inf
        self._lock = threading.Lock()
        self._sent_odometry: dict[int, float] = {}
        self._start = time.monotonic()
        self._sequence = 0
        self._camera = scenario.camera.scaled(options.image_scale)
        self._rng = np.random.default_rng(scenario.seed)

    # ------------------------------------------------------------------ commands in
    def _accept_command(self, u, echo_key: int, zeroed: int) -> None:
        now = time.monotonic()
        u = np.asarray(u, dtype=float)
        if u.shape != (4,) or not np.all(np.isfinite(u)):
            self.report.malformed_commands += 1
            return
        with self._lock:
            self._u = np.clip(u, -1.0, 1.0)
            self._u_time = now
        self.report.commands_received += 1
        if len(self.report.command_trace) < _TRACE_LIMIT:
            self.report.command_trace.append(
                [now - self._start, float(np.max(np.abs(u))), int(zeroed)]
            )
        sent = self._sent_odometry.pop(echo_key, None)
        if sent is not None:
            self.report.latency_ms.append(1e3 * (now - sent))

    def _current_command(self, now: float) -> np.ndarray:
        with self._lock:
            if now - self._u_time > self.options.command_timeout_s:
                return np.zeros(4)
            return self._u.copy()

    def _remember_sent(self, key: int, now: float) -> None:
        self._sent_odometry[key] = now
        if len(self._sent_odometry) > 1000:
            for old in sorted(self._sent_odometry)[:500]:
                del self._sent_odometry[old]

    # ------------------------------------------------------------------ frames
    def _frame(self, t: float):
        cam = self._camera
        if self.options.renderer == "render":
            from drake_dock.rendering import render_frame

            frame = render_frame(self.scenario, self.x6[:3], camera=cam)
            return frame.color, frame.depth
        return synthetic_frame(cam.width, cam.height, t)

    # ------------------------------------------------------------------ main loop
    def run(self, duration_s: float, stop_event: threading.Event | None = None) -> EmulatorReport:
        """Emulate for ``duration_s`` seconds of wall-clock time (or until ``stop_event``)."""
        import lcm

        options = self.options
        channels = self.scenario.lcm
        lc = lcm.LCM(channels.url)
        mav_link = None
        if options.protocol == "lcm":
            lc.subscribe(channels.thrust_channel, self._on_lcm_command)
        elif options.protocol == "mavlink":
            from drake_dock.hardware.mavlink_bridge import MavlinkUdpLink

            mav_link = MavlinkUdpLink(options.mavlink_url, options.system_id, options.component_id)
        else:
            raise ValueError(f"protocol {options.protocol!r} is not lcm or mavlink")

        dt = 1.0 / options.physics_rate_hz
        periods = {
            "odometry": 1.0 / options.odometry_rate_hz,
            "camera": 1.0 / options.camera_rate_hz,
            "heartbeat": 1.0,
            "malformed": options.malformed_every_s or math.inf,
        }
        next_time = {name: 0.0 for name in periods}
        next_time["malformed"] = periods["malformed"]
        physics_time = 0.0
        if options.renderer == "render":
            self._frame(0.0)  # builds the renderer's scene (~1 s) before the clock starts
        self._start = start = time.monotonic()
        end = start + duration_s
        try:
            while True:
                now = time.monotonic()
                if now >= end or (stop_event is not None and stop_event.is_set()):
                    break
                t = now - start
                # Physics: fixed steps up to the wall clock.
                u = self._current_command(now)
                steps = 0
                while physics_time + dt <= t and steps < 1000:
                    self.x6 = rk4_step(self.x6, u, dt, self.scenario.vehicle)
                    physics_time += dt
                    steps += 1
                talking = t < options.silence_after_s
                if t >= next_time["odometry"]:
                    next_time["odometry"] += periods["odometry"] * max(
                        1, math.floor((t - next_time["odometry"]) / periods["odometry"]) + 1
                    )
                    if talking:
                        self._send_odometry(lc, mav_link, now)
                if t >= next_time["camera"]:
                    next_time["camera"] = t + periods["camera"]
                    if talking and t < options.camera_silence_after_s:
                        color, depth = self._frame(t)
                        lc.publish(channels.rgbd_channel, make_image_array(color, depth).encode())
                        self.report.frames_sent += 1
                if mav_link is not None and t >= next_time["heartbeat"]:
                    next_time["heartbeat"] += periods["heartbeat"]
                    if talking:
                        self._send_heartbeat(mav_link)
                if t >= next_time["malformed"]:
                    next_time["malformed"] += periods["malformed"]
                    if talking:
                        self._send_malformed(lc, mav_link)
                # Wait for commands until the next due event (bounded).
                wake = min(min(next_time.values()), physics_time + dt)
                timeout = min(max(wake - (time.monotonic() - start), 0.0), 0.02)
                self._wait_for_commands(lc, mav_link, timeout)
        finally:
            if mav_link is not None:
                mav_link.close()
        self.report.duration_s = time.monotonic() - start
        self.report.final_state = self.x6.tolist()
        return self.report

    def _wait_for_commands(self, lc, mav_link, timeout: float) -> None:
        """Sleep in select() until a command arrives or ``timeout`` [s] passes (no busy wait)."""
        sockets = [lc.fileno()] if mav_link is None else [mav_link._socket, lc.fileno()]
        readable, _, _ = select.select(sockets, [], [], timeout)
        if mav_link is not None and mav_link._socket in readable:
            for message in mav_link.receive(64):
                self._on_mavlink(message)
        if lc.fileno() in readable:
            lc.handle_timeout(0)

    # ------------------------------------------------------------------ LCM
    def _on_lcm_command(self, channel, data) -> None:
        try:
            message = thrust_command_t.decode(data)
        except Exception:  # noqa: BLE001 - malformed command: count, keep going
            self.report.malformed_commands += 1
            return
        self._accept_command(message.u, int(message.odometry_timestamp_us), int(message.zeroed))

    def _send_odometry(self, lc, mav_link, now: float) -> None:
        stamp = wall_time_us()
        self._sequence += 1
        if mav_link is None:
            message = make_odometry_message(self.x6, self._sequence, stamp)
            lc.publish(self.scenario.lcm.odometry_channel, message.encode())
        else:
            self._send_mavlink_odometry(mav_link, stamp)
        self._remember_sent(stamp, now)
        self.report.odometry_sent += 1

    # ------------------------------------------------------------------ MAVLink
    def _on_mavlink(self, message) -> None:
        kind = message.get_type()
        if kind == "HEARTBEAT":
            self.report.heartbeats_received += 1
        elif kind == "SET_ACTUATOR_CONTROL_TARGET":
            from drake_dock.hardware.mavlink_bridge import command_from_normalized_wrench

            if message.group_mlx != 0 or not all(math.isfinite(c) for c in message.controls):
                self.report.malformed_commands += 1
                return
            u = command_from_normalized_wrench(message.controls, self.scenario.vehicle)
            self._accept_command(u, int(message.time_usec), -1)

    def _send_mavlink_odometry(self, mav_link, stamp: int) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        from drake_dock.hardware.frames import odometry_enu_flu_to_ned_frd

        x13 = planar_to_full_state(self.x6)
        p_N, q_ND, v_D, w_D = odometry_enu_flu_to_ned_frd(
            x13[0:3], x13[6:10], x13[3:6], x13[10:13], velocity_in_body=True
        )
        covariance = [math.nan] + [0.0] * 20
        mav_link.send(
            mav_link.mav.odometry_encode(
                stamp,
                mavlink2.MAV_FRAME_LOCAL_NED,
                mavlink2.MAV_FRAME_BODY_FRD,
                *p_N,
                list(q_ND),
                *v_D,
                *w_D,
                covariance,
                covariance,
            )
        )

    def _send_heartbeat(self, mav_link) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        mav_link.send(
            mav_link.mav.heartbeat_encode(
                mavlink2.MAV_TYPE_GENERIC,
                mavlink2.MAV_AUTOPILOT_PX4,
                0,
                0,
                mavlink2.MAV_STATE_ACTIVE,
            )
        )
        self.report.heartbeats_sent += 1

    def _send_malformed(self, lc, mav_link) -> None:
        """Garbage, a truncated odometry and a truncated frame on the inbound streams."""
        channels = self.scenario.lcm
        good = make_odometry_message(self.x6, -1).encode()
        garbage = self._rng.integers(0, 256, 40, dtype=np.uint8).tobytes()
        if mav_link is None:
            lc.publish(channels.odometry_channel, garbage)
            lc.publish(channels.odometry_channel, good[: len(good) // 2])
        else:
            mav_link._socket.sendto(garbage, mav_link.peer)
        frame = make_image_array(*synthetic_frame(16, 12, 0.0)).encode()
        lc.publish(channels.rgbd_channel, frame[:-7])
        self.report.malformed_sent += 1
