# Hardware variant over LCM: odometry (drake_dock_lcm.odometry_t) and RGB-D frames
# (lcmt_image_array) in, thrust commands (thrust_command_t) and status (status_t) out.
# Run: drake-dock hardware --scenario diagrams/hardware_lcm.yaml
# Loopback test against the emulator: drake-dock emulate --protocol lcm (second terminal).
io: lcm
lcm:
  # recv_buf_size: a 640x480 RGB-D frame is 2.2 MB; the default 208 kB socket buffer drops
  # frames (measured 26 of 30 Hz; 29 of 30 Hz with 4 MB = this machine's rmem_max).
  url: "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=4194304"
  odometry_channel: DOCK_ODOMETRY
  rgbd_channel: DOCK_RGBD
  thrust_channel: DOCK_THRUST
  status_channel: DOCK_STATUS
hardware:
  command_rate_hz: 50.0
  status_rate_hz: 2.0
  log_path: hardware_logs/
  log_images: true
  safety:
    max_odometry_age_s: 0.25
    max_camera_age_s: 0.5
    link_timeout_s: 0.5
    require_camera: true
# The camera the frames must match (size and intrinsics; checked at preflight). The renderer is
# what `drake-dock emulate` draws this camera with: GL keeps up with ~20 of the 30 frames per
# second at 640x480 on a 2-core machine (VTK ~15), the rest are skipped and counted.
camera: {renderer: gl}
# The ATMOS robot floats on a level granite table and the station stands on it: GO-ICP searches
# yaw (and tilts within 3 deg) instead of all of SO(3), as in diagrams/sim.yaml.
perception: {goicp: {planar_prior: true}}
