"""The scenario's faults (drake_dock.config.faults) applied by the vehicle emulator, to what it
sends and how it executes commands, so that the hardware side's failsafes meet the same kinds as
the simulation's autonomy (times from the emulator's start):

* odometry: ``odometry_dropout`` (nothing sent), ``odometry_jump`` (the pose sent moved);
* frames: the camera kinds of :mod:`drake_dock.sim.camera_faults` (occlusion, distractors,
  lighting, depth dropout, blackout) on each frame by its capture time, and ``camera_freeze``
  (the last frame sent again, with its old capture stamp);
* commands: ``thruster_failure`` (the stuck valve, as the simulated thrusters);
* the plant: ``station_bump`` (the contact and the judge's station move; the rendered frames keep
  the station where it was: the emulator's renderer is the nominal scene).

``solver_stall``, ``goicp_flip`` and ``estimate_offset`` belong to the autonomy, which applies
them itself. The link faults of the hardware tests (malformed, out-of-order and flooded messages,
a clock jump) are the emulator's options, not scenario faults.
"""

from __future__ import annotations

import numpy as np

from drake_dock.sim.camera_faults import CAMERA_KINDS, CameraFaults
from drake_dock.sim.faults import active, of_kind, station_at
from drake_dock.sim.valves import pair_forces, thruster_openings
from drake_dock.sim.world import episode_world
from drake_dock.station.geometry import fiducial_centres_S
from drake_dock.vehicle.frames import X_BO


class EmulatorFaults:
    """The faults of ``scenario`` (its ranges drawn as ``scenario.world_draw`` says) for an
    emulator whose frames are taken with ``camera`` (the nominal camera at its image scale)."""

    def __init__(self, scenario, camera):
        self.faults = episode_world(scenario).faults
        self._station = scenario.station_pose.xy_yaw()
        self._camera = None
        if of_kind(self.faults, *CAMERA_KINDS):
            self._camera = CameraFaults(
                self.faults, camera.intrinsics(), X_BO(), self._station, fiducial_centres_S()
            )

    def __bool__(self) -> bool:
        return bool(self.faults)

    def odometry(self, t: float, x6: np.ndarray) -> np.ndarray | None:
        """The state to send at ``t``; None while an odometry_dropout lasts."""
        if active(self.faults, "odometry_dropout", t):
            return None
        sent = np.array(x6, dtype=float)
        for fault in active(self.faults, "odometry_jump", t):
            sent[:3] += fault.offset
        return sent

    def command(self, t: float, u: np.ndarray) -> np.ndarray:
        """The pair forces (4, in F_max) the thrusters give for the command ``u`` at ``t``."""
        failed = active(self.faults, "thruster_failure", t)
        if not failed:
            return u
        off = [f.index for f in failed if f.mode == "stuck_off"]
        stuck = [f.index for f in failed if f.mode == "stuck_on"]
        return pair_forces(thruster_openings(np.clip(u, -1.0, 1.0), off, stuck), np.ones(8))

    def station(self, t: float) -> tuple[float, float, float]:
        """Where the station is at ``t`` (station_bump)."""
        return station_at(self.faults, self._station, t)

    def frozen(self, t: float) -> bool:
        """Whether a camera_freeze lasts at ``t``."""
        return self._camera is not None and self._camera.frozen(t)

    def frame(self, t: float, color: np.ndarray, depth: np.ndarray, pose, seed: int, k: int):
        """The frame captured at ``t`` from robot ``pose`` (colour RGB (H, W, 3), depth (H, W))
        with the camera faults on then."""
        if self._camera is None:
            return color, depth
        color = self._camera.color(color, t, pose)
        rng = np.random.default_rng([seed, k, 3])
        depth = self._camera.depth(depth[..., None], t, pose, rng)[..., 0]
        return color, depth
