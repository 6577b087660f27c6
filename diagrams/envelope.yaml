# Dock from anywhere in the lab (#14): the realistic world of sim.yaml, starts drawn around the
# station, 0.9-3.5 m in front of it along its axis, bearings up to 50 deg off the axis and any
# heading, so the station is often out of view at the start and the robot SEARCHes for it.
# Starts off the lab's free floor (its side wall at y = 2.5 m; sim/models.LAB_FREE_FLOOR_XY) are
# redrawn and counted; starts with the station out of view are episodes.
# Run: drake-dock campaign --scenario diagrams/envelope.yaml --episodes 200 --out out/envelope
seed: 0
station_pose: {x: 0.0, y: 0.0, yaw_deg: 0.0}
robot_initial_pose: {x: 2.5, y: -1.0, yaw_deg: 90.0}
randomize:
  station_x_m: [0.9, 3.5]
  bearing_deg: [-50.0, 50.0]
  yaw_deg: [-180.0, 180.0]
  redraw_out_of_view: false
# Search (up to 120 s, stop and look), a long approach and up to three attempts.
max_duration_s: 240.0
weighting: {mode: softmax}
noise: {depth_sigma_at_1m: 0.002, pixel_sigma: 2.0, dropout: 0.01}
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
odometry:
  rate_hz: 50.0
  latency_s: 0.02
  position_sigma_m: 0.002
  yaw_sigma_deg: 0.2
  velocity_sigma_m_s: 0.005
  yaw_rate_sigma_deg_s: 0.5
  dropout: 0.01
compute: {onboard_slowdown: 2.5}
actuation:
  thrusters: pwm
  pwm_period_s: 0.1
  min_pulse_s: 0.01
  valve_delay_s: 0.01
  force_scale_sigma: 0.05
mismatch:
  mass_scale: [0.95, 1.05]
  inertia_scale: [0.9, 1.1]
  com_offset_m: [0.0, 0.01]
  thrust_scale: [0.9, 1.05]
disturbance: {floor_tilt_deg: [0.0, 0.02], drag_n_s_m: 0.05}
station_build_error: {part_offset_m: [0.0, 0.002], fiducial_offset_m: [0.0, 0.001]}
recovery: {max_attempts: 3}
simulation:
  magnet_capture: true
# The robot floats on a level floor and the station stands on it: GO-ICP searches yaw (and
# tilts within 3 deg) instead of all of SO(3). On sim.yaml's stereo frames (scripts/
# measure_goicp_views.py, 108 trials): as often right and verified, 2.5x less counted work
# (median 0.07 s instead of 0.17 s, worst 0.34 s instead of 4.2 s); README "Results".
perception: {goicp: {planar_prior: true}}
