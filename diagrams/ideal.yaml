# The perfect world, for ablations only (headline figures come from diagrams/sim.yaml): the
# exact plant state, no latency, continuous thrust, the plant equal to the model, a level floor,
# the station equal to its CAD model, independent Gaussian depth noise.
# Map frame ENU, z up. The station's docking face points along its +x (yaw_deg = that heading);
# the robot's camera looks along its -x, so it docks backwards with yaw equal to the station's.
seed: 0
station_pose: {x: 0.0, y: 0.0, yaw_deg: 0.0}
# Start ~1.9 m in front of the station, a little off-axis and yawed, station in view.
robot_initial_pose: {x: 1.9, y: 0.25, yaw_deg: 5.0}
# Campaigns draw starts uniformly from these ranges (redrawn while the station is out of view).
randomize: {x: [1.5, 2.1], y: [-0.4, 0.4], yaw_deg: [-12.0, 12.0]}
weighting: {mode: softmax}
noise: {depth_sigma_at_1m: 0.002, pixel_sigma: 2.0, dropout: 0.01}
# Drake's GL engine (on a private Xvfb when there is no display): the same images as VTK within
# the tests' tolerances, half its time per frame on this CPU-only machine (README: Real time).
camera: {renderer: gl}
max_duration_s: 90.0
simulation:
  # No magnet: the probe must reach its seat by the controller alone.
  magnet_capture: false
# The robot floats on a level floor and the station stands on it: GO-ICP searches yaw (and
# tilts within 3 deg) instead of all of SO(3). On sim.yaml's stereo frames (scripts/
# measure_goicp_views.py, 108 trials): as often right and verified, 2.5x less counted work
# (median 0.07 s instead of 0.17 s, worst 0.34 s instead of 4.2 s); README "Results".
perception: {goicp: {planar_prior: true}}
