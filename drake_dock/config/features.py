"""Configuration of the blob fiducial detector (thesis 6.2.2)."""

from dataclasses import dataclass


@dataclass
class BlobDetectorConfig:
    """Blob detector parameters. Every field: meaning and units."""

    # Period of the detector update [s] (the thesis ran it at 30 Hz).
    period_s: float = 1.0 / 30.0
