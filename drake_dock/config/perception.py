"""Configuration of point-cloud preprocessing, GO-ICP and GICP tracking (thesis 5.1-5.2).

One section per pipeline stage, gathered in :class:`PerceptionConfig` (the ``perception:`` key of a
scenario). Lengths in metres, angles in degrees, times in seconds.
"""

import math
from dataclasses import dataclass, field


@dataclass
class PreprocessConfig:
    """Depth image -> station cloud in the map frame (thesis 5.1, Fig. 5.2)."""

    # Keep every k-th pixel in u and v in the first pass (1 = all 640 x 480 pixels): 4 still puts
    # a point every 0.016 m on the station at 2 m, plenty for GO-ICP's few hundred points; the
    # tracking pass below reads every pixel of the station anyway.
    pixel_stride: int = 4
    # Depth returns outside [min, max] are dropped [m].
    depth_min_m: float = 0.15
    depth_max_m: float = 5.0
    # Voxel leaf size of the down-sampling [m] (thesis 5.1: 0.012).
    voxel_size_m: float = 0.012
    # RANSAC plane removal: inlier distance [m], iterations, at most this many planes removed, and a
    # plane must hold at least this many points to be removed.
    plane_distance_m: float = 0.012
    plane_ransac_iterations: int = 100
    max_planes: int = 6  # 4 was too few: a noisy far wall can take 3 planes (seen at 3.3 m)
    plane_min_points: int = 200
    # Orientation constraint: a floor plane's normal is within this angle of +z; a wall's normal is
    # within this angle of horizontal [deg]. Planes of other orientations are kept (not removed).
    plane_angle_tolerance_deg: float = 10.0
    # Points lower than this above the floor plane are removed with it (floor clutter, noise) [m].
    floor_clearance_m: float = 0.015
    # Points closer than this to a removed wall go with it (posters, skirting, noise) [m], or
    # than wall_clearance_sigmas times the depth noise predicted along the point's ray (sigma_z
    # r / z, sigma_z = depth_sigma_at_1m_m z^2 at optical depth z and range r; None: the
    # scenario camera's, scenario.perception_config) when that
    # is more: stereo noise 3.8 m out scatters a wall 5 cm deep, and its remnants beyond 4 cm
    # formed station-sized clusters that GO-ICP registered (envelope seeds 11, 35, 53). A wall's
    # inliers too lie within wall_clearance_sigmas of the noise at the wall's range (or
    # plane_distance_m when that is more; seed 7: the fixed band held a fifth of a far wall).
    wall_clearance_m: float = 0.04
    wall_clearance_sigmas: float = 2.0
    depth_sigma_at_1m_m: float | None = None
    # Region of interest in the map frame: points outside the box are cropped [m]. Empty = no crop.
    roi_min_m: list[float] = field(default_factory=lambda: [-50.0, -50.0, -0.05])
    roi_max_m: list[float] = field(default_factory=lambda: [50.0, 50.0, 1.2])
    # Region of interest around the camera: points farther than this are cropped [m].
    max_range_m: float = 4.0
    # Statistical outlier removal: neighbours considered and the std-ratio threshold.
    outlier_neighbours: int = 16
    outlier_std_ratio: float = 2.0
    # Keep the largest station-sized Euclidean cluster (DBSCAN, eps [m]; 0 disables the step) and
    # the clusters whose centroid lies within cluster_merge_radius_m of its centroid [m].
    cluster_eps_m: float = 0.05
    cluster_merge_radius_m: float = 0.45
    # A cluster is station-sized if at most this tall and this wide across (horizontal diagonal
    # of its box) [m]: the 0.65 m frame plus margin; wall remnants are longer.
    station_max_height_m: float = 0.85
    station_max_width_m: float = 0.6
    # Obstacle points (StationCloud.obstacle_points_W) are at least this high in the map [m]:
    # what the floor's removal leaves of an uneven floor is no obstacle to a robot gliding on it.
    obstacle_min_height_m: float = 0.05
    # Fewer points than this after filtering -> the cloud is flagged invalid.
    min_points: int = 60
    # Tracking cloud (second pass at full resolution inside the station's image rectangle,
    # widened by the margin [px]): its voxel size [m]; 0 = track on the 0.012 m cloud.
    tracking_voxel_size_m: float = 0.006
    tracking_margin_px: int = 4
    # Read every k-th pixel in the tracking pass, k as large as still leaves this many pixels
    # along a voxel edge at the station's nearest depth (0 = every pixel): near the station a
    # pixel spans 1 mm and the full-resolution pass read ~300 000 pixels for 6 mm voxels.
    tracking_samples_per_voxel: float = 2.0


@dataclass
class GoIcpConfig:
    """Global registration (thesis 2.3.1.4, Algorithm 1); lengths in the normalised frame unless
    the name ends in _m. The search stops on counted work, never on the clock, so the same
    inputs give the same result on any machine (``drake_dock.perception.goicp``)."""

    # At most this many data points go into the branch-and-bound (fixed random subsample) [-].
    max_data_points: int = 300
    # Trim factor r of (2.40): the fraction of worst data points ignored [-].
    trim_fraction: float = 0.1
    # Optimality gap: stop when best error - lowest lower bound < mse_threshold * inliers
    # (normalised units^2, the original's MSEThresh; 6e-4 is a ~1 cm RMS distance for the
    # station's 0.4 m radius).
    mse_threshold: float = 6e-4
    # Scale-aware gap: when register() is told the camera pose, the threshold per inlier grows
    # by the mean over the data points of (noise_gap_factor * sigma_z)^2 (in metres, normalised
    # like the rest), sigma_z = depth_sigma_at_1m_m * z^2 the depth noise predicted at a point's
    # depth z [m at 1 m]. None: the scenario camera's depth model predicts it
    # (scenario.predicted_depth_sigma_at_1m: stereo sigma_d / (f b), e.g. the ZED Mini's
    # 0.15 px / (500 px * 0.063 m) = 4.8 mm; gaussian noise.depth_sigma_at_1m). 0 for either:
    # the fixed threshold alone.
    depth_sigma_at_1m_m: float | None = None
    noise_gap_factor: float = 1.0
    # Translation domain: "model_box" (the model's bounding box in the normalised frame, grown by
    # translation_margin: the data centroid maps into the model's hull), or "cube" (a cube of
    # half-width translation_half_width around the origin, as the original).
    translation_domain: str = "model_box"
    translation_margin: float = 0.1
    translation_half_width: float = 1.0
    # Distance-transform grid over the model's bounding box grown by (extent - 1) * model radius
    # on every side: nodes along its longest side (192: 4.5 mm nodes for the station, 2.4 M
    # nodes). Cached on disk under ~/.cache/drake_dock/, keyed by model + grid.
    dt_grid_size: int = 192
    dt_extent_factor: float = 1.25
    # Add the grid's worst-case lookup error to the bounds' uncertainty radius, so that the lower
    # bounds hold for exact closest-point distances, not just the grid's (slower).
    rigorous_bounds: bool = False
    # Node budgets of one inner (translation) search: the lower-bound search returns a valid
    # bound however it stops; the upper-bound search only proposes a candidate for local ICP.
    max_lower_bound_nodes: int = 100
    max_upper_bound_nodes: int = 30
    # Budget of the outer search: rotation boxes expanded. A search that runs out of it is
    # reported unconverged (the gap was not closed).
    max_rotation_nodes: int = 150
    # Seeding: local ICP from the best-scoring centres of the rotation boxes this many splits
    # below the root (3: 22.5 deg half-widths, 280 centres), seed_icp_runs of them; 0 disables.
    seed_depth: int = 3
    seed_icp_runs: int = 32
    # Which open rotation box to split next: "lower_bound" (the original's best-first; ties by
    # centre error) or "centre_error" (least error at the box centre). Termination rests on the
    # lower bounds either way.
    explore_order: str = "lower_bound"
    # Local ICP (candidates of the search): iterations and convergence tolerance (change of the
    # normalised MSE). It runs untrimmed first when icp_untrimmed_first, then trimmed.
    icp_iterations: int = 30
    icp_tolerance: float = 1e-6
    icp_untrimmed_first: bool = True
    # Choice of the result: the final_candidates best distinct poses within the gap, and ICP from
    # their rotations and their images under the model's half-turns with the translation
    # searched again (re_search_nodes inner expansions), are scored by their exact trimmed
    # error; the best polish_candidates of them are polished on all data points and compared.
    final_candidates: int = 2
    re_search_nodes: int = 100
    polish_candidates: int = 3
    # Final polish: trimmed ICP on all data points (metres) from the best candidate, iterations.
    polish_iterations: int = 40
    # Planar prior (option on top of full SO(3)): yaw over [-180, 180] deg, roll and pitch bounded
    # by this [deg], translation z fixed by the common floor to +- planar_z_margin_m.
    planar_prior: bool = False
    planar_tilt_deg: float = 3.0
    planar_z_margin_m: float = 0.03
    # Optional wall-clock safety [s] (inf: off). When it fires the result is the best so far,
    # flagged unconverged, and depends on the machine's speed: leave it off where results must
    # be reproducible.
    time_limit_s: float = math.inf
    # Seed of the data subsample.
    seed: int = 0


@dataclass
class VerificationConfig:
    """Acceptance of a GO-ICP registration: pose transformation verification (thesis 5.2.1.1)
    and the fit of the model to the cloud (``pose_verification.check_fit``). The fit thresholds
    come from ``scripts/measure_goicp_acceptance.py`` (README: GO-ICP acceptance)."""

    # The station's +x axis must face the camera: angle to the viewing direction >= 90 + margin.
    x_margin_deg: float = 5.0
    # The station must be upright relative to the camera: angle of its z to the camera's up.
    max_tilt_deg: float = 25.0
    # GO-ICP attempts per initialisation (each on a fresh data subsample) before giving up.
    max_attempts: int = 3
    # A cloud point is an inlier if closer than this to the registered model [m], or than
    # inlier_noise_sigmas times the cloud's predicted depth noise (RMS of sigma_z over its
    # points, goicp.depth_sigma_at_1m_m) when that is more; max_inlier_rmse_m grows with it.
    inlier_distance_m: float = 0.02
    inlier_noise_sigmas: float = 1.0
    # Fitness: the fraction of the cloud's points that are inliers must be at least this [-]
    # (right registrations measured down to 0.83, at 3.5 m where the depth noise is 2.4 cm).
    min_fitness: float = 0.8
    # RMS distance of the inliers to the model must be at most this [m]: below the 11.5 mm of
    # distances spread evenly over [0, inlier_distance_m] (clutter); right ones measured <= 9.7.
    max_inlier_rmse_m: float = 0.011
    # Extent: the inliers must span at least this fraction of the registered model's width
    # (horizontal, across the line of sight) and of its height [-]. A sliver of the station at
    # the image border, or a panel-sized patch, fits well in wrong poses: measured wrong ones
    # spanned <= 0.35 (a wall patch 0.49), right views of the whole station >= 0.73.
    min_extent_fraction: float = 0.6
    # Point fraction: the inliers over the points the station would give the preprocessor at the
    # registered pose (ray-cast at its pixels, ``perception/expected_cloud.py``) [-]; tested
    # where the cloud's sampling is known (clouds of depth images). Measured on the envelope
    # world's stereo frames at 1.2-3.5 m: right registrations >= 0.60, near ones (within 5 cm,
    # 10 deg) >= 0.52, registrations of clouds that are not the station 0.37 and 0.46.
    min_point_fraction: float = 0.5
    # With GO-ICP's planar prior (the station and the robot on one floor, z = 0) the accepted
    # pose is stood on that floor (pose_verification.stand_on_floor): turned upright about the
    # cloud's centroid and put at z = 0. The prior bounds the search, not the polish ICP after
    # it, which is free in 6-DOF. It is rejected like a pose that fails verification if the
    # polish tilted it by more than floor_tilt_deg or if, upright, its origin is more than
    # floor_margin_m off z = 0: a strip of wall 4 m out (93 points, 7.7 cm of depth noise) was
    # polished into a station 13 cm above the floor and fitted (envelope episode 6). Tilts
    # measured (scripts/measure_goicp_acceptance.py): right and near registrations of the lab at
    # 2-3.5 m within 4.6 deg, two at 2.8 m 10 deg (their only error: upright they are right),
    # right ones at 3.7 m 5-15 deg (episode 96, rejected by a 5 deg bound until the station was
    # never found).
    floor_margin_m: float = 0.05
    floor_tilt_deg: float = 20.0


@dataclass
class GicpConfig:
    """GICP refinement / tracking (thesis 2.3.1.3, 5.2.2)."""

    # small_gicp (default, faster and more accurate here), open3d, or planar: point-to-plane in
    # (x, y, yaw) only, the station upright on the floor (perception/gicp.py; experimental: on
    # envelope seeds 0-9 one episode hit the station, README).
    backend: str = "small_gicp"
    # Correspondence distance [m] of the first rounds and of the last, and the iteration limit of
    # the last round.
    max_correspondence_distance_m: float = 0.08
    fine_correspondence_distance_m: float = 0.02
    max_iterations: int = 20
    # Neighbours for the per-point covariances (2.29).
    covariance_neighbours: int = 10
    # A point is an inlier if closer than this to the model after refinement [m]; fitness is the
    # inlier fraction of the data points. With the camera pose known the distance grows to
    # inlier_noise_sigmas times the cloud's predicted depth noise (RMS of depth_sigma_at_1m_m z^2
    # over its points) when that is more: stereo depth scatters by 5 cm at 3.3 m, and with a fixed
    # 2 cm a right estimate there had fitness 0.42-0.58 and tracking was lost at once.
    inlier_distance_m: float = 0.02
    inlier_noise_sigmas: float = 1.0
    # Depth noise at 1 m [m] (None: the scenario camera's, config.scenario.perception_config).
    depth_sigma_at_1m_m: float | None = None
    # Tracking is lost when fitness drops below this [-] ...
    min_fitness: float = 0.5
    # ... or when the estimate jumps farther than physically possible since the last good one:
    # max station-relative speed [m/s] and yaw rate [deg/s] (with a floor of one step of each).
    max_speed_m_s: float = 1.0
    max_yaw_rate_deg_s: float = 90.0
    # The station does not move in the map, so the tracker low-pass filters its good estimates
    # there: X <- blend(X, X_gicp, 1 - exp(-dt / tau)) with this tau [s] (0: no filtering). It
    # averages the depth noise (8.8 mm per point at 2.1 m) over the last few updates.
    smoothing_time_constant_s: float = 0.3
    # Consecutive bad updates before the tracker reports loss and asks for re-initialisation.
    max_bad_updates: int = 3
    # Rounds of a refinement when the camera pose is known (gicp.py explains why): this many
    # coarse GICP rounds (correspondences up to max_correspondence_distance_m, loose convergence),
    # each against the model visible from the estimate so far, then the fine round (fine
    # correspondence distance, tight convergence), point-to-plane ICP if final_point_to_plane:
    # GICP's wider basin first, then the plane fit's accuracy (0.05 deg instead of 0.3 deg on the
    # noise-free station at 2 m); with outlier trimming the fine round runs once more on the
    # trimmed data. Tracking updates (from the last GICP result, not from GO-ICP) run
    # tracking_coarse_rounds coarse rounds instead.
    coarse_rounds: int = 1
    tracking_coarse_rounds: int = 0
    # Iteration limit of a tracking update's fine rounds (max_iterations for the others). From
    # the last estimate the fine convergence below is never reached on stereo depth and the
    # rounds run to the limit. 10 instead of 20 (scripts/measure_gicp_tracking.py, three
    # 20-update sequences per range): the same error at 1.2 and 2.1 m at 0.86x the CPU at 2.1 m,
    # but at 3 m one sequence of three went from 22 to 75 mm (with 10 for the first refinement
    # too it had not: tracking at 3 m is that sensitive). Left at 20 until it is steadier.
    tracking_max_iterations: int = 20
    final_point_to_plane: bool = True
    # Convergence of the coarse and the fine rounds: the update's rotation [deg] and
    # translation [m] below these stop a round.
    coarse_rotation_epsilon_deg: float = 0.2
    coarse_translation_epsilon_m: float = 1e-3
    # Iteration limit of a coarse round (the fine round's is max_iterations): it only has to land
    # within the fine round's basin (fine_correspondence_distance_m).
    coarse_max_iterations: int = 15
    fine_rotation_epsilon_deg: float = 0.005
    fine_translation_epsilon_m: float = 1e-5
    # The visible model is rebuilt once the camera's position in the station frame moved by this
    # fraction of its distance since it was last built (0.02: a 1.1 deg change of viewpoint; a
    # model seen from 2 deg off, as GO-ICP's estimate leaves it, doubles the attitude error).
    visible_reuse_distance_fraction: float = 0.02
    # ... and always before the fine round when the coarse rounds corrected the estimate's view
    # by more than this fraction (after a GO-ICP start: 1-2 deg, i.e. 2-7 cm of viewpoint at
    # 2 m; tracking updates run no coarse round).
    visible_rebuild_correction_fraction: float = 0.005
    # Threads of the registration and of the closest-point queries. One: a parallel reduction
    # sums in the order the threads finish, so two runs of the same episode would differ (by
    # ~1e-17, growing from there); GICP runs in its own worker process beside the loop anyway.
    num_threads: int = 1
    # Before the trimmed fine round, drop data points farther from the visible model than this
    # factor times the median distance, but never closer than outlier_trim_min_m [m] (on clean
    # data the median is sub-millimetre and the factor alone would drop good edge points; 0:
    # keep all).
    outlier_trim_factor: float = 2.5
    outlier_trim_min_m: float = 0.005
    model_spacing_m: float = 0.004
    # At most this many data points per refinement (fixed random subsample; 0 = all), and of
    # those at most this many in the coarse GICP rounds and the first fine round, which only
    # need the basin (0 = all).
    max_data_points: int = 2000
    coarse_data_points: int = 1000
    # A tracking update takes fewer points where the depth is less noisy: a fit's error to N
    # points of noise sigma goes as sigma / sqrt(N), so it takes tracking_min_data_points times
    # (the cloud's predicted RMS depth noise / tracking_noise_reference_m)^2 points, within
    # [tracking_min_data_points, max_data_points], and the coarse share in proportion (0: always
    # max_data_points; without a camera pose or noise model too). Measured on stereo frames
    # (scripts/measure_gicp_tracking.py): 600 points track as well as 2000 at 1.2 m and at 2.1 m
    # (2.1 cm of noise) for a third of the CPU; at 3.0 m (4.3 cm) 600 or 1000 double the error.
    tracking_min_data_points: int = 600
    tracking_noise_reference_m: float = 0.021


@dataclass
class PerceptionConfig:
    """Point-cloud pipeline parameters. Every field: meaning and units."""

    # Period of the pose-tracking update (GICP) [s]; >= 10 Hz.
    tracking_period_s: float = 0.1
    # Period at which the initializer checks whether a (re-)initialisation is needed [s].
    initializer_period_s: float = 0.5
    # Offset of both updates after the multiples of their periods [s]: just after the camera's
    # frame (SampledRgbdCamera takes frames at multiples of 1/rate), so that the depth image and
    # the robot state read together are from the same instant, not 1/rate apart (at 0.3 rad/s of
    # yaw a 33 ms lag moves the station 2 cm sideways at 2 m).
    update_offset_s: float = 0.001
    # Run the point-cloud pipeline and GICP in worker processes, each one tracking period
    # behind (PipelinedPointCloudPreprocessor; GicpTracker applies a refinement at the update
    # after the one that started it): they then run on the second core beside the renderer and
    # the controller. Clouds and refinements are the same, 0.2 s later; the station does not move.
    pipelined: bool = True
    # Spacing of the station's model cloud for GO-ICP and its verification, sampled from the CAD
    # boxes [m] (GICP's own, finer model: gicp.model_spacing_m).
    goicp_model_spacing_m: float = 0.01
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    goicp: GoIcpConfig = field(default_factory=GoIcpConfig)
    verification: VerificationConfig = field(default_factory=VerificationConfig)
    gicp: GicpConfig = field(default_factory=GicpConfig)


def perception_config_problems(config: PerceptionConfig) -> list[str]:
    """Values the type system cannot check, as 'key: why' strings (empty when all is well)."""
    problems = []
    if config.gicp.backend not in ("small_gicp", "open3d", "planar"):
        problems.append(
            f"gicp.backend: {config.gicp.backend!r} is not small_gicp, open3d or planar"
        )
    problems += goicp_config_problems(config.goicp)
    for key in ("tracking_period_s", "initializer_period_s", "goicp_model_spacing_m"):
        if getattr(config, key) <= 0:
            problems.append(f"{key}: must be > 0, got {getattr(config, key)}")
    if config.preprocess.voxel_size_m <= 0:
        problems.append(
            f"preprocess.voxel_size_m: must be > 0, got {config.preprocess.voxel_size_m}"
        )
    problems += verification_config_problems(config.verification)
    if config.preprocess.pixel_stride < 1:
        problems.append(
            f"preprocess.pixel_stride: must be >= 1, got {config.preprocess.pixel_stride}"
        )
    return problems


def goicp_config_problems(goicp: GoIcpConfig, prefix: str = "goicp.") -> list[str]:
    """The GO-ICP checks of :func:`perception_config_problems`, as 'key: why' strings."""
    problems = []
    choices = {
        "explore_order": ("lower_bound", "centre_error"),
        "translation_domain": ("model_box", "cube"),
    }
    for key, allowed in choices.items():
        if getattr(goicp, key) not in allowed:
            problems.append(f"{prefix}{key}: {getattr(goicp, key)!r} is not {' or '.join(allowed)}")
    if not 0.0 <= goicp.trim_fraction < 1.0:
        problems.append(f"{prefix}trim_fraction: must be in [0, 1), got {goicp.trim_fraction}")
    if goicp.dt_grid_size < 8:
        problems.append(f"{prefix}dt_grid_size: must be >= 8, got {goicp.dt_grid_size}")
    if goicp.dt_extent_factor < 1.0:
        problems.append(
            f"{prefix}dt_extent_factor: must be >= 1 (a margin around the model), got "
            f"{goicp.dt_extent_factor}"
        )
    for key in (
        "max_rotation_nodes",
        "max_lower_bound_nodes",
        "max_upper_bound_nodes",
        "final_candidates",
        "re_search_nodes",
        "polish_candidates",
    ):
        if getattr(goicp, key) < 1:
            problems.append(f"{prefix}{key}: must be >= 1, got {getattr(goicp, key)}")
    for key in ("seed_depth", "seed_icp_runs", "icp_iterations", "polish_iterations"):
        if getattr(goicp, key) < 0:
            problems.append(f"{prefix}{key}: must be >= 0, got {getattr(goicp, key)}")
    for key in ("mse_threshold", "time_limit_s", "translation_half_width"):
        if not getattr(goicp, key) > 0:
            problems.append(f"{prefix}{key}: must be > 0, got {getattr(goicp, key)}")
    for key in ("depth_sigma_at_1m_m", "noise_gap_factor"):
        if getattr(goicp, key) is not None and getattr(goicp, key) < 0:
            problems.append(f"{prefix}{key}: must be >= 0, got {getattr(goicp, key)}")
    if goicp.translation_margin < 0:
        problems.append(f"{prefix}translation_margin: must be >= 0, got {goicp.translation_margin}")
    return problems


def verification_config_problems(
    verification: VerificationConfig, prefix: str = "verification."
) -> list[str]:
    """The acceptance checks of :func:`perception_config_problems`, as 'key: why' strings."""
    problems = []
    if verification.max_attempts < 1:
        problems.append(f"{prefix}max_attempts: must be >= 1, got {verification.max_attempts}")
    for key in ("inlier_distance_m", "max_inlier_rmse_m", "inlier_noise_sigmas"):
        if not getattr(verification, key) > 0:
            problems.append(f"{prefix}{key}: must be > 0, got {getattr(verification, key)}")
    for key in ("min_fitness", "min_extent_fraction"):
        if not 0.0 <= getattr(verification, key) <= 1.0:
            problems.append(f"{prefix}{key}: must be in [0, 1], got {getattr(verification, key)}")
    return problems
