"""MavlinkRobotIo: the MAVLink half of the hardware robot side as one LeafSystem.

The socket is polled in a periodic discrete update (no thread, see
:mod:`drake_dock.hardware.mavlink_bridge`); its result (the newest odometry as x6) is state, so the
``robot_state`` output is cheap. Commands and heartbeats go out in periodic publish events.
"""

import math
import time

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_dock.hardware.mavlink_bridge import MavlinkBridge
from drake_dock.hardware.safety import CommandGate


class MavlinkRobotIo(LeafSystem):
    """Odometry in, normalised body wrench out over MAVLink 2.

    .. pydrake_system::

        name: MavlinkRobotIo
        input_ports:
        - thrust_command (4)
        - data_age (2)
        output_ports:
        - robot_state (6: x, y, yaw, vx, vy, omega; map ENU)
        - safe_command (4)

    Every ``1 / poll_rate_hz`` the socket is read (bounded); every ``1 / command_rate_hz`` the gated
    command is sent as SET_ACTUATOR_CONTROL_TARGET; a HEARTBEAT every ``1 / heartbeat_rate_hz``.
    Link loss (no heartbeat or odometry for ``link_timeout_s``) sends zero.
    """

    def __init__(self, bridge: MavlinkBridge, gate: CommandGate, command_rate_hz: float):
        super().__init__()
        self._bridge = bridge
        self._gate = gate
        self._last_malformed = 0
        config = bridge.config
        self._command = self.DeclareVectorInputPort("thrust_command", 4)
        self._age = self.DeclareVectorInputPort("data_age", 2)
        state = self.DeclareDiscreteState(6)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / config.poll_rate_hz, 0.0, self._poll)
        self.DeclareStateOutputPort("robot_state", state)
        self.DeclareVectorOutputPort("safe_command", 4, self._calc_safe_command)
        self.DeclarePeriodicPublishEvent(1.0 / command_rate_hz, 0.0, self._send_command)
        self.DeclarePeriodicPublishEvent(1.0 / config.heartbeat_rate_hz, 0.0, self._send_heartbeat)

    @property
    def bridge(self) -> MavlinkBridge:
        return self._bridge

    def odometry_stamp(self) -> float:
        """time.monotonic() of the newest usable odometry (-inf before the first)."""
        odometry = self._bridge.odometry
        return -math.inf if odometry is None else odometry.receive_time

    def _poll(self, context, discrete_state):
        if self._bridge.poll() and self._bridge.odometry is not None:
            discrete_state.get_mutable_vector().SetFromVector(self._bridge.odometry.x6)
        malformed = self._bridge.malformed_count()
        if malformed != self._last_malformed:
            self._gate.note_malformed()
            self._last_malformed = malformed

    def decision(self, context):
        age = self._age.Eval(context)
        return self._gate.decide(
            self._command.Eval(context), age[0], age[1], link_ok=self._bridge.link_ok()
        )

    def _calc_safe_command(self, context, output: BasicVector):
        output.SetFromVector(self.decision(context).u)

    def _send_command(self, context):
        decision = self.decision(context)
        if self._bridge.send_command(decision.u):  # False until the autopilot's first datagram
            self._gate.record(decision)

    def _send_heartbeat(self, context):
        self._bridge.send_heartbeat()

    def send_zero(self, repeats: int = 3) -> None:
        """Send zero commands now (clean stop), outside the simulator's events."""
        for _ in range(repeats):
            self._bridge.send_command(np.zeros(4))
            time.sleep(0.005)
