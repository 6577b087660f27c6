# The default simulated docking: the thesis's real robot (ATMOS, thesis 6.2) in its lab. Every
# effect of the real world is on; diagrams/ideal.yaml is the perfect world, for ablations only.
# Sources of the values: README, "The real robot's world". Ranges [lo, hi] are drawn per episode
# in campaigns; drake-dock dock takes their midpoints.
# Map frame ENU, z up. The station's docking face points along its +x (yaw_deg = that heading);
# the robot's camera looks along its -x, so it docks backwards with yaw equal to the station's.
seed: 0
station_pose: {x: 0.0, y: 0.0, yaw_deg: 0.0}
# Start ~1.9 m in front of the station, a little off-axis and yawed, station in view.
robot_initial_pose: {x: 1.9, y: 0.25, yaw_deg: 5.0}
# Campaigns draw starts uniformly from these ranges (redrawn while the station is out of view).
randomize: {x: [1.5, 2.1], y: [-0.4, 0.4], yaw_deg: [-12.0, 12.0]}
weighting: {mode: softmax}
max_duration_s: 90.0
# Colour noise and random dropouts of the depth image (the depth error itself is the stereo
# model's below).
noise: {depth_sigma_at_1m: 0.002, pixel_sigma: 2.0, dropout: 0.01}
# The ZED Mini: 63 mm baseline, depth from stereo disparity, frames delivered after the SDK's
# latency; the true camera differs from the calibrated one. Drake's GL engine renders it (on a
# private Xvfb when there is no display; README: Real time).
camera:
  renderer: gl
  latency_s: 0.06
  depth_model: stereo
  baseline_m: 0.063
  disparity_sigma_px: 0.15
  disparity_correlation_px: 4.0
  calibration_error:
    focal_scale: [0.995, 1.005]
    principal_point_px: [0.0, 2.0]
    mount_position_m: [0.0, 0.003]
    mount_yaw_deg: [0.0, 0.3]
# PX4's EKF fed by motion capture, as vehicle_odometry delivers it.
odometry:
  rate_hz: 50.0
  latency_s: 0.02
  position_sigma_m: 0.002
  yaw_sigma_deg: 0.2
  velocity_sigma_m_s: 0.005
  yaw_rate_sigma_deg_s: 0.5
  dropout: 0.01
# The Jetson Orin NX is slower than the machine the work counts were calibrated on.
compute: {onboard_slowdown: 2.5}
# Pneumatic on/off thrusters: solenoid valves under 10 Hz PWM, each thruster a little different.
actuation:
  thrusters: pwm
  pwm_period_s: 0.1
  min_pulse_s: 0.01
  valve_delay_s: 0.01
  force_scale_sigma: 0.05
# The plant is not the controller's model (3.13).
mismatch:
  mass_scale: [0.95, 1.05]
  inertia_scale: [0.9, 1.1]
  com_offset_m: [0.0, 0.01]
  thrust_scale: [0.9, 1.05]
# The epoxy floor is never level; the air bearings drag a little.
disturbance: {floor_tilt_deg: [0.0, 0.02], drag_n_s_m: 0.05}
# The built station is not its CAD model (rendered station only).
station_build_error: {part_offset_m: [0.0, 0.002], fiducial_offset_m: [0.0, 0.001]}
simulation:
  # The real station's magnet pulls the probe into its seat in the last centimetre.
  magnet_capture: true
# The robot floats on a level floor and the station stands on it: GO-ICP searches yaw (and
# tilts within 3 deg) instead of all of SO(3). On sim.yaml's stereo frames (scripts/
# measure_goicp_views.py, 108 trials): as often right and verified, 2.5x less counted work
# (median 0.07 s instead of 0.17 s, worst 0.34 s instead of 4.2 s); README "Results".
perception: {goicp: {planar_prior: true}}
