"""Configuration of the hardware I/O (LCM, MAVLink), DESIGN.md 'Hardware variant'."""

from dataclasses import dataclass


@dataclass
class LcmConfig:
    """LCM channels and URL."""

    # LCM URL; loopback multicast with ttl=0 keeps traffic on this machine.
    url: str = "udpm://239.255.76.67:7667?ttl=0"
    odometry_channel: str = "DOCK_ODOMETRY"
    rgbd_channel: str = "DOCK_RGBD"
    thrust_channel: str = "DOCK_THRUST"
    status_channel: str = "DOCK_STATUS"
