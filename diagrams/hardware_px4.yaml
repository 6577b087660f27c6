# Hardware variant over ROS 2 with PX4 v1.14+ over uXRCE-DDS (the thesis's own path): the camera
# as in hardware_ros2.yaml; odometry from px4_msgs/VehicleOdometry (/fmu/out/vehicle_odometry,
# NED/FRD converted to ENU/FLU); out, every command period, OffboardControlMode
# (thrust_and_torque), VehicleThrustSetpoint and VehicleTorqueSetpoint (/fmu/in/..., normalised
# to [-1, 1] per axis, FRD), besides the ROS 2 topics of hardware_ros2.yaml. px4_msgs is built
# into the venv by make setup (scripts/build_px4_msgs.py).
# Run: MicroXRCEAgent udp4 -p 8888 (on the companion computer), then
#      drake-dock hardware --scenario diagrams/hardware_px4.yaml
# Loopback test: drake-dock emulate --protocol ros2 --scenario diagrams/hardware_px4.yaml
io: ros2
ros2:
  discovery_range: LOCALHOST
  fastdds_profile: diagrams/fastdds_large_data.xml
  px4:
    enabled: true
    odometry_topic: /fmu/out/vehicle_odometry
    offboard_control_mode_topic: /fmu/in/offboard_control_mode
    thrust_setpoint_topic: /fmu/in/vehicle_thrust_setpoint
    torque_setpoint_topic: /fmu/in/vehicle_torque_setpoint
hardware:
  command_rate_hz: 50.0
  status_rate_hz: 2.0
  log_path: hardware_logs/
  safety:
    max_odometry_age_s: 0.25
    max_camera_age_s: 0.5
    link_timeout_s: 0.5
camera: {renderer: gl}
# The ATMOS robot floats on a level granite table and the station stands on it: GO-ICP searches
# yaw (and tilts within 3 deg) instead of all of SO(3), as in diagrams/sim.yaml.
perception: {goicp: {planar_prior: true}}
