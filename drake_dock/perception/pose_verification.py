"""Pose transformation verification, thesis 5.2.1.1, eqs. (5.1)-(5.2).

GO-ICP may return a solution flipped about the station's x or y axis when the view is partial or
the station near-symmetric (Fig. 5.3). A solution is accepted only if, seen from the camera,

(i)  the station's +x axis (out of its docking face) faces the camera:
     alpha_x = angle(viewing direction, x_obj) >= 90 deg + x_margin_deg, and
(ii) the station is upright relative to the camera:
     alpha_z = angle(camera up, z_obj) <= max_tilt_deg.

The thesis writes these with the rotation R* from object to camera; with Drake's optical frame O
(+z along the view, +y down) the viewing direction is +z_O and the camera's up is -y_O. Both
axes are compared in the map frame here, which is the same angle.

A registration that passes must also fit (:func:`check_fit`): GO-ICP returns its best pose for
any cloud, also for one that is not the station (a wall remnant, clutter, a sliver of the
station at the image border while the robot searches), and verification only looks at the
rotation. The model must explain the cloud (fitness, inlier RMSE), the cloud must span
enough of the model as the camera sees it (extent): a sliver fits well in many wrong poses, and
hold enough of the points the station would give there (point fraction): a sparse cluster of
stereo noise fits and spans a far station.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix
from scipy.spatial import cKDTree

from drake_dock.config.perception import GicpConfig, GoIcpConfig, VerificationConfig
from drake_dock.perception import goicp
from drake_dock.perception.expected_cloud import expected_station_cloud
from drake_dock.perception.preprocess import CloudSampling
from drake_dock.vehicle.frames import upright_pose


@dataclass
class VerificationResult:
    """Outcome of :func:`verify_station_pose`; angles in degrees."""

    valid: bool
    alpha_x_deg: float
    alpha_z_deg: float
    reason: str = ""


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))  # dot clamped to [-1, 1]


def verify_station_pose(
    R_WS: np.ndarray, R_WO: np.ndarray, config: VerificationConfig | None = None
) -> VerificationResult:
    """Check (i) and (ii) for the station rotation R_WS seen by a camera of rotation R_WO."""
    config = config or VerificationConfig()
    R_WS, R_WO = np.asarray(R_WS, dtype=float), np.asarray(R_WO, dtype=float)
    x_obj, z_obj = R_WS[:, 0], R_WS[:, 2]  # (5.1)
    view, up = R_WO[:, 2], -R_WO[:, 1]
    alpha_x, alpha_z = _angle_deg(view, x_obj), _angle_deg(up, z_obj)  # (5.2)
    reasons = []
    if alpha_x < 90.0 + config.x_margin_deg:
        reasons.append(f"x axis does not face the camera (alpha_x {alpha_x:.1f} deg)")
    if alpha_z > config.max_tilt_deg:
        reasons.append(f"not upright (alpha_z {alpha_z:.1f} deg)")
    return VerificationResult(not reasons, alpha_x, alpha_z, "; ".join(reasons))


def stand_on_floor(
    X_WS: np.ndarray, centre_W: np.ndarray, config: VerificationConfig | None = None
) -> tuple[np.ndarray, str]:
    """(the station pose X_WS (4x4) stood on the floor z = 0, "") or (X_WS, why it cannot be).

    With GO-ICP's planar prior the station stands upright on the floor the robot floats on; the
    prior bounds the search's tilt, not the polish ICP after it, which on a far, noisy cloud
    tilts a right registration by 5-15 deg (envelope episode 96 at 3.7 m, 6-7 cm of depth
    noise), pivoting it about the points it fits. So the pose is turned upright about
    ``centre_W`` (the cloud's centroid: what it fitted stays in place) and then moved onto the
    floor (x, y, yaw kept, z = 0). It cannot be when the polish tilted it more than
    ``floor_tilt_deg`` or when, upright, its origin is more than ``floor_margin_m`` above or
    below the floor: a strip of wall 4 m out polished into a station 13 cm up (episode 6)."""
    config = config or VerificationConfig()
    X_WS = np.asarray(X_WS, dtype=float)
    tilted = off_the_floor(X_WS, config)
    if tilted:
        return X_WS, tilted
    upright = turned_upright(X_WS, centre_W)
    height = float(upright[2, 3])
    if abs(height) > config.floor_margin_m:
        return X_WS, f"{100 * height:.1f} cm off the floor"
    return upright_pose(RigidTransform(upright)).GetAsMatrix4(), ""


def off_the_floor(X_WS: np.ndarray, config: VerificationConfig | None = None) -> str:
    """Why the station pose X_WS (4x4) cannot stand on the robot's floor: tilted more than
    ``floor_tilt_deg`` from the map's up; "" when it can. The one floor test of every station
    pose: GO-ICP's (:func:`stand_on_floor`) and each GICP update's (GicpTracker)."""
    config = config or VerificationConfig()
    tilt = tilt_from_up_deg(X_WS)
    return f"tilted {tilt:.1f} deg from the floor's up" if tilt > config.floor_tilt_deg else ""


def tilt_from_up_deg(X_WS: np.ndarray) -> float:
    """Angle between the pose's z axis and the map's up [deg]."""
    return _angle_deg(np.asarray(X_WS, dtype=float)[:3, 2], np.array([0.0, 0.0, 1.0]))


def turned_upright(X_WS: np.ndarray, centre_W: np.ndarray) -> np.ndarray:
    """X_WS (4x4) turned about the point ``centre_W`` by the least rotation that makes its z
    axis the map's up."""
    X_WS = np.asarray(X_WS, dtype=float)
    axis = np.cross(X_WS[:3, 2], [0.0, 0.0, 1.0])
    R_fix = np.eye(3)
    if np.linalg.norm(axis) > 1e-12:
        angle = math.radians(tilt_from_up_deg(X_WS))
        R_fix = RotationMatrix(AngleAxis(angle, axis / np.linalg.norm(axis))).matrix()
    centre = np.asarray(centre_W, dtype=float).reshape(3)
    upright = np.eye(4)
    upright[:3, :3] = R_fix @ X_WS[:3, :3]
    upright[:3, 3] = centre + R_fix @ (X_WS[:3, 3] - centre)
    return upright


@dataclass
class FitCheck:
    """Outcome of :func:`check_fit`."""

    valid: bool
    # Fraction of the cloud's points within the inlier distance of the registered model [-].
    fitness: float
    # RMS distance of those inliers to the model [m].
    inlier_rmse_m: float
    # Span of the inliers over the model's, the lesser of width and height [-].
    extent_fraction: float
    reason: str = ""
    # The inlier distance used: inlier_distance_m, or more for a noisy cloud [m].
    inlier_distance_m: float = math.nan
    # Inliers over the points the station gives the preprocessor at the registered pose
    # (``expected_cloud``) [-]; NaN when the cloud's sampling is not known.
    point_fraction: float = math.nan


def check_fit(
    points_W: np.ndarray,
    X_WS: np.ndarray,
    camera_position_W: np.ndarray,
    model_tree: cKDTree,
    config: VerificationConfig | None = None,
    noise_sigma_m: float = 0.0,
    expected_points: int | None = None,
) -> FitCheck:
    """Does the model (``model_tree`` of its points in S) at X_WS fit the cloud ``points_W``?

    ``noise_sigma_m``: the depth noise predicted for the cloud (RMS, ``goicp.predicted_depth_rms``);
    the inlier distance is ``config.inlier_distance(noise_sigma_m)`` and the RMSE bound grows with
    it (:func:`fit_failures`): stereo depth at 3 m scatters by 4 cm, twice the fixed 2 cm.

    Fitness and inlier RMSE from exact closest-point distances. Extent: the inliers' span along
    the map's z and along the horizontal direction across the line of sight from the camera to
    the cloud's centroid, each over the span of the whole registered model along the same
    direction (its silhouette's extent seen from there); the lesser of the two ratios.

    Point fraction (with ``expected_points``, the size of the cloud the station gives at X_WS:
    ``expected_cloud.expected_station_cloud``): the inliers over that count.
    """
    config = config or VerificationConfig()
    points_W = np.asarray(points_W, dtype=float).reshape(-1, 3)
    if len(points_W) == 0:
        return FitCheck(False, 0.0, math.inf, 0.0, "no points")
    X_SW = np.linalg.inv(X_WS)
    dist, _ = model_tree.query(points_W @ X_SW[:3, :3].T + X_SW[:3, 3])
    inlier_distance = inlier_distance_for(config, noise_sigma_m)
    inliers = dist <= inlier_distance
    fitness = float(inliers.mean())
    rmse = float(np.sqrt(np.mean(dist[inliers] ** 2))) if inliers.any() else math.inf
    sight = points_W.mean(axis=0) - np.asarray(camera_position_W, dtype=float)
    across = np.array([-sight[1], sight[0], 0.0])
    axes = np.column_stack([across / max(np.linalg.norm(across), 1e-12), [0.0, 0.0, 1.0]])
    model_W = model_tree.data @ X_WS[:3, :3].T + X_WS[:3, 3]
    model_span = np.ptp(model_W @ axes, axis=0)
    data_span = np.ptp(points_W[inliers] @ axes, axis=0) if inliers.any() else np.zeros(2)
    extent = float(np.min(data_span / np.maximum(model_span, 1e-12)))
    point_fraction = math.nan
    if expected_points is not None:
        point_fraction = float(inliers.sum()) / max(int(expected_points), 1)
    reasons = fit_failures(fitness, rmse, extent, config, inlier_distance, point_fraction)
    return FitCheck(
        not reasons, fitness, rmse, extent, ", ".join(reasons), inlier_distance, point_fraction
    )


def inlier_distance_for(config: VerificationConfig | GicpConfig, noise_sigma_m: float) -> float:
    """The inlier distance of a cloud with predicted depth noise ``noise_sigma_m`` [m]:
    inlier_distance_m, or inlier_noise_sigmas times the noise when that is more (the fit test's
    and GICP's fitness alike)."""
    return max(config.inlier_distance_m, config.inlier_noise_sigmas * noise_sigma_m)


def fit_failures(
    fitness: float,
    inlier_rmse_m: float,
    extent_fraction: float,
    config: VerificationConfig,
    inlier_distance_m: float | None = None,
    point_fraction: float = math.nan,
) -> list[str]:
    """The thresholds of ``config`` these fit measures fail, each with its values. The RMSE
    bound is max_inlier_rmse_m scaled by the inlier distance used over inlier_distance_m; the
    point fraction is tested only when known (not NaN)."""
    reasons = []
    if fitness < config.min_fitness:
        reasons.append(f"fitness {fitness:.2f} < min_fitness {config.min_fitness:.2f}")
    known = inlier_distance_m is not None and math.isfinite(inlier_distance_m)
    used = inlier_distance_m if known else config.inlier_distance_m
    max_rmse = config.max_inlier_rmse_m * used / config.inlier_distance_m
    if inlier_rmse_m > max_rmse:
        reasons.append(
            f"inlier RMSE {1e3 * inlier_rmse_m:.1f} mm > max_inlier_rmse_m {1e3 * max_rmse:.1f} mm"
        )
    if extent_fraction < config.min_extent_fraction:
        reasons.append(
            f"extent {extent_fraction:.2f} < min_extent_fraction {config.min_extent_fraction:.2f}"
        )
    if point_fraction < config.min_point_fraction:  # False for NaN
        reasons.append(
            f"point fraction {point_fraction:.2f} < min_point_fraction "
            f"{config.min_point_fraction:.2f}"
        )
    return reasons


def facing_rotation_domain(
    points_centroid_W: np.ndarray,
    camera_position_W: np.ndarray,
    config: VerificationConfig | None = None,
    tilt_limit_deg: float | None = None,
):
    """The rotation box (R_c, half-widths) of data->model rotations R_SW that pass verification.

    Centred on the upright station whose +x points horizontally from the data's centroid to the
    camera, with yaw within 90 - x_margin and roll/pitch within the tilt limit. A retry after a
    rejected (flipped) solution searches only there (``goicp.register(rotation_domain=...)``).
    """
    config = config or VerificationConfig()
    d = np.asarray(camera_position_W, dtype=float) - np.asarray(points_centroid_W, dtype=float)
    yaw = math.atan2(d[1], d[0])
    c, s = math.cos(yaw), math.sin(yaw)
    R_WS = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    tilt = math.radians(config.max_tilt_deg if tilt_limit_deg is None else tilt_limit_deg)
    yaw_half = math.radians(90.0 - config.x_margin_deg)
    return R_WS.T, np.array([tilt, tilt, yaw_half])


@dataclass
class InitializationResult:
    """Outcome of :func:`estimate_initial_pose`."""

    # Pose of the station in the map (4x4), verified and fitting; None when every attempt failed.
    X_WS: np.ndarray | None
    # The last GO-ICP result (its transform maps map-frame data into the station frame).
    goicp: object | None
    attempts: int
    # Attempts rejected by verification (5.1)-(5.2), and by :func:`check_fit`.
    rejected_flips: int
    rejected_fits: int
    # Total GO-ICP wall-clock time over the attempts [s].
    runtime_s: float
    verification: VerificationResult | None
    # The fit of the last verified attempt (of X_WS when there is one).
    fit: FitCheck | None = None
    note: str = ""
    # Total GO-ICP runtime over the attempts estimated from their counted work [s]
    # (goicp.estimated_runtime_s): the same on any machine, under any load.
    estimated_runtime_s: float = 0.0


def estimate_initial_pose(
    points_W: np.ndarray,
    X_WO: np.ndarray,
    model_points_S: np.ndarray,
    goicp_config=None,
    verification_config: VerificationConfig | None = None,
    distance_transform=None,
    sampling: CloudSampling | None = None,
) -> InitializationResult:
    """GO-ICP (Algorithm 1) on the station cloud, verified by (5.1)-(5.2) and
    :func:`check_fit`, with retries.

    The first attempt searches the configured domain (full SO(3), or the planar prior; then the
    solution is stood on the floor, :func:`stand_on_floor`). A solution that fails verification
    (or, with the planar prior, cannot stand on the floor) is counted as a rejected flip and
    GO-ICP is run again on a fresh data subsample, searching only the rotations that can pass
    (the station facing the camera, upright: :func:`facing_rotation_domain`), up to
    ``max_attempts`` in all. A verified
    solution that does not fit is counted as a rejected fit and run again on a fresh subsample
    in the same domain. A search that stopped before it closed its gap (its node budget or a
    time limit) is not a solution: it is run again the same way, on a fresh subsample.

    ``sampling`` (how the preprocessor made the cloud from its image): the fit check also
    compares the cloud's size with the station's at the registered pose (point fraction).
    """

    goicp_config = goicp_config or GoIcpConfig()
    verification_config = verification_config or VerificationConfig()
    X_WO = np.asarray(X_WO, dtype=float)
    points_W = np.asarray(points_W, dtype=float).reshape(-1, 3)
    if len(points_W) < 3:
        return InitializationResult(None, None, 0, 0, 0, 0.0, None, note="no points")
    model_tree = cKDTree(np.asarray(model_points_S, dtype=float).reshape(-1, 3))
    sigma_at_1m = goicp_config.depth_sigma_at_1m_m or 0.0
    noise = goicp.predicted_depth_rms(points_W, X_WO, sigma_at_1m)
    runtime = estimated = 0.0
    flips = fits = 0
    result = check = fit = None
    domain = None
    failures = []
    tried = 0
    for attempt in range(max(1, verification_config.max_attempts)):
        params = dataclasses.replace(goicp_config, seed=goicp_config.seed + attempt)
        result = goicp.register(
            points_W,
            model_points_S,
            params,
            distance_transform=distance_transform,
            rotation_domain=domain,
            camera_pose=X_WO,
        )
        runtime += result.runtime_s
        estimated += goicp.estimated_runtime_s(result.work)
        tried = attempt + 1
        if not result.converged:
            # A search that ran into its budget: a fresh subsample of the same cloud rarely
            # converges, and each try costs the whole budget (on the onboard computer up to
            # 7 s), in which the robot waits or turns on. The next cloud is the next try.
            failures.append(f"did not converge ({result.stop_reason})")
            break
        X_WS = np.linalg.inv(result.transform)
        floor = ""
        if goicp_config.planar_prior:
            X_WS, floor = stand_on_floor(X_WS, points_W.mean(axis=0), verification_config)
        check = verify_station_pose(X_WS[:3, :3], X_WO[:3, :3], verification_config)
        if check.valid and floor:
            check = dataclasses.replace(check, valid=False, reason=f"not on the floor ({floor})")
        if not check.valid:
            flips += 1
            failures.append(f"failed verification ({check.reason})")
            tilt = goicp_config.planar_tilt_deg if goicp_config.planar_prior else None
            domain = facing_rotation_domain(
                points_W.mean(axis=0), X_WO[:3, 3], verification_config, tilt
            )
            continue
        expected = None
        if sampling is not None:
            expected = len(expected_station_cloud(X_WS, X_WO, sampling))
        fit = check_fit(
            points_W, X_WS, X_WO[:3, 3], model_tree, verification_config, noise, expected
        )
        if fit.valid:
            return InitializationResult(
                X_WS, result, attempt + 1, flips, fits, runtime, check, fit, "", estimated
            )
        fits += 1
        failures.append(f"does not fit ({fit.reason})")
    return InitializationResult(
        None,
        result,
        tried,
        flips,
        fits,
        runtime,
        check,
        fit,
        "no GO-ICP attempt accepted: "
        + "; ".join(f"{i + 1}. {why}" for i, why in enumerate(failures)),
        estimated,
    )
