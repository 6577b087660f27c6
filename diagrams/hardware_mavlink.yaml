# Hardware variant over MAVLink 2 (PX4-style autopilot): ODOMETRY (#331, NED/FRD) in, the
# normalised body wrench out in SET_ACTUATOR_CONTROL_TARGET (#139, group 0), heartbeats both ways
# at 1 Hz. RGB-D frames and the status still go over LCM.
# Run: drake-dock hardware --scenario diagrams/hardware_mavlink.yaml
# Loopback test: drake-dock emulate --protocol mavlink --mavlink-url udpout:127.0.0.1:14550
io: mavlink
lcm:
  # recv_buf_size: a 640x480 RGB-D frame is 2.2 MB; the default 208 kB socket buffer drops
  # frames (measured 26 of 30 Hz; 29 of 30 Hz with 4 MB = this machine's rmem_max).
  url: "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=4194304"
  rgbd_channel: DOCK_RGBD
  status_channel: DOCK_STATUS
hardware:
  command_rate_hz: 50.0
  log_path: hardware_logs/
  mavlink:
    url: "udpin:127.0.0.1:14550"
    system_id: 1
    component_id: 191
    target_system: 0
    target_component: 1
    poll_rate_hz: 200.0
    heartbeat_rate_hz: 1.0
  safety:
    max_odometry_age_s: 0.25
    max_camera_age_s: 0.5
    link_timeout_s: 0.5
# The camera the frames must match (size and intrinsics; checked at preflight). The renderer is
# what `drake-dock emulate` draws this camera with: GL keeps up with ~20 of the 30 frames per
# second at 640x480 on a 2-core machine (VTK ~15), the rest are skipped and counted.
camera: {renderer: gl}
# The ATMOS robot floats on a level granite table and the station stands on it: GO-ICP searches
# yaw (and tilts within 3 deg) instead of all of SO(3), as in diagrams/sim.yaml.
perception: {goicp: {planar_prior: true}}
