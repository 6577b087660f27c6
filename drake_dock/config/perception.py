"""Configuration of point-cloud preprocessing, GO-ICP and GICP tracking (thesis 5.1-5.2)."""

from dataclasses import dataclass


@dataclass
class PerceptionConfig:
    """Point-cloud pipeline parameters. Every field: meaning and units."""

    # Voxel leaf size of the down-sampling [m] (thesis 5.1: 0.012).
    voxel_size_m: float = 0.012
    # Period of the pose-tracking update (GICP) [s]; >= 10 Hz.
    tracking_period_s: float = 0.1
