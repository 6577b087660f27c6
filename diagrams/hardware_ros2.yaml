# Hardware variant over ROS 2 (rclpy of the ros-jazzy wheels, extra [ros2]): the ZED ROS 2
# wrapper's colour + registered depth images and CameraInfo, nav_msgs/Odometry (map ENU ->
# base_link FLU) in; the body wrench (WrenchStamped), the four thrust commands, the status
# (/diagnostics), the station pose estimate and the predicted path out; std_srvs/Trigger
# services /drake_dock/dock (zero thrust until called) and /drake_dock/abort.
# Run: drake-dock hardware --scenario diagrams/hardware_ros2.yaml
#      ros2 service call /drake_dock/dock std_srvs/srv/Trigger   (or the emulator's
#      --call-dock-after S)
# Loopback test against the emulator: drake-dock emulate --protocol ros2 --call-dock-after 1
io: ros2
ros2:
  # Loopback discovery for the emulator; set SUBNET (or "") to reach the robot's computers.
  discovery_range: LOCALHOST
  # Large shared-memory segments and socket buffers: 640x480 frames through best effort.
  fastdds_profile: diagrams/fastdds_large_data.xml
  color_topic: /zed/zed_node/rgb/image_rect_color
  depth_topic: /zed/zed_node/depth/depth_registered
  camera_info_topic: /zed/zed_node/rgb/camera_info
  odometry_topic: /zed/zed_node/odom
  wrench_topic: /drake_dock/wrench
  thrust_topic: /drake_dock/thrust
  status_topic: /diagnostics
  station_pose_topic: /drake_dock/station_pose
  path_topic: /drake_dock/predicted_path
  dock_service: /drake_dock/dock
  abort_service: /drake_dock/abort
hardware:
  command_rate_hz: 50.0
  status_rate_hz: 2.0
  log_path: hardware_logs/
  safety:
    max_odometry_age_s: 0.25
    max_camera_age_s: 0.5
    link_timeout_s: 0.5
    require_camera: true
# The camera the frames and CameraInfo must match (size and K; checked at preflight). The
# renderer is what `drake-dock emulate` draws this camera with.
camera: {renderer: gl}
# The ATMOS robot floats on a level granite table and the station stands on it: GO-ICP searches
# yaw (and tilts within 3 deg) instead of all of SO(3), as in diagrams/sim.yaml.
perception: {goicp: {planar_prior: true}}
