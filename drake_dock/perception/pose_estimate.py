"""The typed station-pose result carried on the ``station_pose_estimate`` port."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pydrake.math import RigidTransform


@dataclass
class StationPoseEstimate:
    """Pose of the station S in the map W, with the facts the supervisor decides on.

    ``valid`` is False until a verified GO-ICP initialisation exists, and again once tracking is
    lost; consumers must not use ``X_WS`` then.
    """

    # Pose of the station frame S in the map frame W.
    X_WS: RigidTransform = field(default_factory=RigidTransform)
    # Fraction of data points within the inlier distance of the model after alignment [0, 1].
    fitness: float = 0.0
    # RMS distance of those inliers to the model [m].
    inlier_rmse_m: float = math.inf
    # The registration that produced this estimate converged.
    converged: bool = False
    # Usable: verified and tracked (see the class docstring).
    valid: bool = False
    # Time of the depth image the estimate was computed from [s].
    timestamp_s: float = -math.inf
    # Which stage produced it: "none", "goicp" or "gicp".
    source: str = "none"
    # Increases with every new GO-ICP initialisation (the tracker adopts a new one once).
    initialization_id: int = 0
    # GO-ICP wall-clock time of the initialisation behind this estimate [s].
    goicp_runtime_s: float = math.nan
    # GO-ICP attempts, flipped/implausible solutions rejected by verification, and verified
    # solutions rejected because the model does not fit the cloud, so far.
    goicp_attempts: int = 0
    # Registrations (calls of the initializer, each of one or more attempts) completed so far.
    registrations: int = 0
    rejected_flips: int = 0
    rejected_fits: int = 0
    # Tracking lost (fitness too low or an impossible jump): a re-initialisation is requested.
    lost: bool = False
    # Why the estimate is not valid, or what happened last ("" when all is well).
    note: str = ""

    def goicp_runtime(self) -> float | None:
        """GO-ICP runtime of the initialisation behind this estimate [s]; None when none ran."""
        value = self.goicp_runtime_s
        return None if value is None or not math.isfinite(value) else float(value)

    def age_s(self, now_s: float) -> float:
        """Age of the estimate at time ``now_s`` [s]."""
        return now_s - self.timestamp_s
