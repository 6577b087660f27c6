"""Hardware I/O: LCM and MAVLink systems that replace the simulated plant and renderer.

* :mod:`~drake_dock.hardware.hardware_io` -- ``add_hardware_io(builder, scenario)``: the robot
  side with the same ports as the simulated one (RobotIoPorts), for ``scenario.io`` lcm/mavlink.
* :mod:`~drake_dock.hardware.lcm_io` -- safe LCM decoders, message builders, LeafSystems.
* :mod:`~drake_dock.hardware.mavlink_bridge`, :mod:`~drake_dock.hardware.mavlink_io` -- MAVLink 2.
* :mod:`~drake_dock.hardware.frames` -- NED/FRD <-> ENU/FLU.
* :mod:`~drake_dock.hardware.safety` -- the zero-thrust gate.
* :mod:`~drake_dock.hardware.event_log`, :mod:`~drake_dock.hardware.replay` -- logs and replay.
* :mod:`~drake_dock.hardware.emulator` -- the vehicle emulator (``drake-dock emulate``).
* :mod:`~drake_dock.hardware.runner` -- the hardware run (``drake-dock hardware``).
* ``lcmtypes/*.lcm`` -- message definitions; ``lcmtypes/drake_dock_lcm`` is generated from them
  with ``lcm-gen -p --ppath drake_dock/hardware/lcmtypes drake_dock/hardware/lcmtypes/*.lcm``.
"""
