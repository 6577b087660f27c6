"""VsBaselineController: the classical IBVS (2.12)/(2.13) or PBVS (2.16) law as a LeafSystem with
exactly the ports of :class:`MpvsController`, so the builder can swap them
(``ControlConfig.controller: mpvs | ibvs | pbvs``)."""

from __future__ import annotations

import numpy as np

from drake_dock.config.control import ControlConfig
from drake_dock.control.baselines import BaselinePolicy, make_policy
from drake_dock.free_flyer import VehicleParams
from drake_dock.systems.mpvs_controller import MpvsController


class VsBaselineController(MpvsController):
    """IBVS or PBVS (``law``), saturated through a velocity-tracking loop; ports as MpvsController
    (predicted_trajectory holds the current state; solve_time_ms is 0)."""

    def __init__(
        self, control: ControlConfig, vehicle: VehicleParams, K: np.ndarray, law: str = "ibvs"
    ):
        super().__init__(control, vehicle, K, policy=BaselinePolicy(control, vehicle, K, law))


def make_controller_system(control: ControlConfig, vehicle: VehicleParams, K: np.ndarray):
    """MpvsController or VsBaselineController as chosen by ``control.controller``."""
    if control.controller == "mpvs":
        return MpvsController(control, vehicle, K)
    return MpvsController(control, vehicle, K, policy=make_policy(control, vehicle, K))
