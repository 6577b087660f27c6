"""GICP refinement of the station pose (thesis 2.3.1.3, eqs. (2.29)-(2.32), and 5.2.2).

:func:`refine` aligns the preprocessed data cloud (map frame W) to the station model (frame S)
from an initial X_SW and returns the refined X_SW with its fitness. Three backends:

* ``small_gicp`` (default): koide3/small_gicp's GICP with per-point covariances from k-NN;
* ``open3d``: ``open3d.pipelines.registration.registration_generalized_icp``;
* ``planar``: point-to-plane ICP in (x, y, yaw) only, for a station standing upright on the
  floor (:func:`_refine_planar`; small_gicp's KdTree and model normals). Far from the station
  the stereo cloud is mostly its front face, and a 6-DOF fit tilts it by 10-50 deg from one
  update to the next (the envelope's 3.3 m starts) while its planar part jumps by 5-17 cm.

small_gicp is the default: it is several times faster than Open3D's GICP on the station cloud
(``drake-dock bench``, ``scripts/bench_perception.py``), and Open3D's can diverge on small
subsamples.

The model is the station's CAD cloud, which holds faces no camera sees at once (backs, the
panel's rear, posts behind the panel). Registered against all of it, GICP slides into local
minima a few centimetres off (a 5 cm start offset along the view puts the front panel onto the
rear posts). So when the camera pose and intrinsics are given, each refinement registers against
the *visible* model: points whose outward normal faces the camera and that survive a coarse
z-buffer from the current estimate. Model normals come from the station's boxes and cone
(:func:`station_gicp_model`). A visible model is costly to prepare (k-NN normals and
covariances of ~9000 points), so it is kept while the camera's position in the station frame
moves less than a fraction of its distance, and rebuilt after a coarse round corrected the
estimate.

Rounds (:func:`_rounds`): from an initial pose (GO-ICP's), a coarse GICP round on a subsample
(wide correspondence distance) finds the basin; then point-to-plane rounds at the fine distance,
first on the subsample, then on all data points without outliers. A tracking update starts from
the last GICP result and leaves the coarse round out: from a good start it only adds error.

Fitness and inlier RMSE are computed the same way for both backends, from exact closest-point
distances (small_gicp's KdTree of the whole model) after alignment: fitness = fraction of data
points within ``inlier_distance_m`` of the model, inlier RMSE = RMS of those distances.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from pydrake.math import RigidTransform

from drake_dock.config.perception import GicpConfig
from drake_dock.perception.goicp import predicted_depth_rms
from drake_dock.perception.pose_verification import inlier_distance_for
from drake_dock.station import geometry as sg
from drake_dock.station.model_cloud import station_model_cloud
from drake_dock.vehicle import frames

# Visible models a GicpModel keeps (GicpModel.visible_model).
VISIBLE_CACHE_SIZE = 8


@dataclass
class GicpResult:
    """Refined alignment; ``X_SW`` maps data (map frame) points into the station frame."""

    X_SW: np.ndarray
    fitness: float
    inlier_rmse_m: float
    converged: bool
    iterations: int
    runtime_s: float
    data_points: int


class GicpModel:
    """The station model (frame S), with optional outward normals for visibility culling.

    Closest-point queries (trimming, fitness) use the same small_gicp KdTree as the
    registration; each model is prepared (tree, covariances) once, on first use.
    """

    def __init__(
        self,
        model_points_S: np.ndarray,
        covariance_neighbours: int = 10,
        normals_S: np.ndarray | None = None,
    ):
        self.points = np.array(model_points_S, dtype=float).reshape(-1, 3)
        self.normals = None if normals_S is None else np.array(normals_S, dtype=float)
        self._k = int(covariance_neighbours)
        self._small = None
        self._open3d = None
        # The visible models built last, newest last: [(camera position in S, model)].
        self._visible_cache: list[tuple[np.ndarray, GicpModel]] = []

    def nearest_distances(self, points: np.ndarray, num_threads: int = 1) -> np.ndarray:
        """Distance [m] from each point (frame S) to its closest model point."""
        _, tree = self.small_gicp(num_threads)
        _, sq = tree.batch_nearest_neighbor_search(
            np.ascontiguousarray(points, dtype=float), num_threads=num_threads
        )
        return np.sqrt(np.asarray(sq, dtype=float))

    def visible_model(
        self,
        X_WS: np.ndarray,
        X_WO: np.ndarray,
        K: np.ndarray,
        reuse_distance_fraction: float = 0.01,
    ) -> GicpModel:
        """The model restricted to :meth:`visible_from`, prepared; reused while the camera's
        position in the station frame stays within ``reuse_distance_fraction`` of its distance
        from where it was built. What a pinhole camera sees of a rigid object depends on that
        position only, not on the camera's orientation, so yawing in place keeps the model;
        building one costs ~10 ms (normals and covariances of ~9000 points). The last
        VISIBLE_CACHE_SIZE models are kept, the one built nearest the camera taken: an estimate
        that jitters by the depth noise (a few cm and degrees at 2-3 m) moves that position back
        and forth between a few models instead of rebuilding at every update."""
        p_SO = camera_position_S(np.linalg.inv(X_WS), X_WO)
        limit = reuse_distance_fraction * np.linalg.norm(p_SO)
        best = None
        for index, (p_built, _) in enumerate(self._visible_cache):
            distance = np.linalg.norm(p_SO - p_built)
            if distance < limit and (best is None or distance < best[0]):
                best = (distance, index)
        if best is not None:
            entry = self._visible_cache.pop(best[1])
            self._visible_cache.append(entry)  # most recently used last
            return entry[1]
        visible = self.visible_from(X_WS, X_WO, K)
        model = self.subset(visible) if visible.sum() >= 10 else self
        self._visible_cache.append((p_SO, model))
        del self._visible_cache[:-VISIBLE_CACHE_SIZE]
        return model

    def forget_visible_models(self) -> None:
        """Drop the visible models kept (a tracker's start: which one is reused then depends on
        that tracker's own updates only, in any process)."""
        self._visible_cache.clear()

    def subset(self, keep: np.ndarray) -> GicpModel:
        """The model restricted to ``keep`` (boolean or index array), prepared afresh."""
        normals = None if self.normals is None else self.normals[keep]
        return GicpModel(self.points[keep], self._k, normals)

    def visible_from(
        self,
        X_WS: np.ndarray,
        X_WO: np.ndarray,
        K: np.ndarray,
        block_px: int = 2,
        depth_tolerance_m: float = 0.004,
    ) -> np.ndarray:
        """Boolean mask of model points visible from camera X_WO if the station is at X_WS:
        front-facing (normal towards the camera) and within ``depth_tolerance_m`` of the nearest
        model point in their ``block_px`` x ``block_px`` pixel block (a coarse z-buffer)."""
        X_OS = np.linalg.inv(X_WO) @ X_WS
        normals = self.normals if self.normals is not None else np.zeros((0, 3))
        return _visible_mask(
            self.points,
            normals,
            np.ascontiguousarray(X_OS),
            np.ascontiguousarray(K, dtype=float),
            int(block_px),
            float(depth_tolerance_m),
        )

    def small_gicp(self, num_threads: int = 1):
        """(small_gicp cloud with normals and covariances, its KdTree), built on first use."""
        if self._small is None:
            # small_gicp on first use: only the process that runs GICP loads it.
            import small_gicp

            cloud = small_gicp.PointCloud(self.points)
            tree = small_gicp.KdTree(cloud, num_threads=num_threads)
            small_gicp.estimate_normals_covariances(
                cloud, tree, num_neighbors=self._k, num_threads=num_threads
            )
            self._small = (cloud, tree)
        return self._small

    def open3d(self):
        if self._open3d is None:
            # Open3D on first use (~0.5 s to import): only the processes that build clouds load it.
            import open3d as o3d

            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points.copy()))
            cloud.estimate_covariances(o3d.geometry.KDTreeSearchParamKNN(self._k))
            cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(self._k))
            self._open3d = cloud
        return self._open3d


@njit(cache=True)
def _visible_mask(points, normals, X_OS, K, block_px, depth_tolerance_m):
    """Kernel of :meth:`GicpModel.visible_from`: front-facing points (if normals are given,
    one per point) within the tolerance of their pixel block's nearest point."""
    n = points.shape[0]
    u = np.empty(n, np.int64)
    v = np.empty(n, np.int64)
    z = np.empty(n)
    ok = np.zeros(n, np.bool_)
    u_min, v_min, u_max, v_max = 1 << 40, 1 << 40, -(1 << 40), -(1 << 40)
    R, t = X_OS[:3, :3], X_OS[:3, 3]
    with_normals = normals.shape[0] == n
    for i in range(n):
        a, b, c = points[i, 0], points[i, 1], points[i, 2]
        px = R[0, 0] * a + R[0, 1] * b + R[0, 2] * c + t[0]
        py = R[1, 0] * a + R[1, 1] * b + R[1, 2] * c + t[1]
        pz = R[2, 0] * a + R[2, 1] * b + R[2, 2] * c + t[2]
        z[i] = pz
        if pz <= 0.05:
            continue
        if with_normals:
            a, b, c = normals[i, 0], normals[i, 1], normals[i, 2]
            nx = R[0, 0] * a + R[0, 1] * b + R[0, 2] * c
            ny = R[1, 0] * a + R[1, 1] * b + R[1, 2] * c
            nz = R[2, 0] * a + R[2, 1] * b + R[2, 2] * c
            if nx * px + ny * py + nz * pz >= 0.0:
                continue
        ok[i] = True
        u[i] = int(np.floor((K[0, 0] * px / pz + K[0, 2]) / block_px))
        v[i] = int(np.floor((K[1, 1] * py / pz + K[1, 2]) / block_px))
        u_min, u_max = min(u_min, u[i]), max(u_max, u[i])
        v_min, v_max = min(v_min, v[i]), max(v_max, v[i])
    if u_max < u_min:
        return ok
    # Beyond a 4096-block square the z-buffer would be huge: clamp (points that far off-image
    # share border blocks, which only makes the culling more conservative).
    width = min(u_max - u_min + 1, 4096)
    height = min(v_max - v_min + 1, 4096)
    nearest = np.full((height, width), np.inf)
    for i in range(n):
        if ok[i]:
            r = min(v[i] - v_min, height - 1)
            c = min(u[i] - u_min, width - 1)
            nearest[r, c] = min(nearest[r, c], z[i])
    for i in range(n):
        if ok[i]:
            r = min(v[i] - v_min, height - 1)
            c = min(u[i] - u_min, width - 1)
            ok[i] = z[i] <= nearest[r, c] + depth_tolerance_m
    return ok


def box_surface_normals(points_S: np.ndarray, boxes) -> np.ndarray:
    """Outward normals of points on the surfaces of axis-aligned boxes (the nearest face's)."""
    centres = np.array([b.centre for b in boxes], dtype=float)
    halves = np.array([b.size for b in boxes], dtype=float) / 2
    rel = (points_S[:, None, :] - centres[None]) / halves[None]  # (N, B, 3)
    level = np.abs(rel).max(axis=2)  # 1 on a box's surface
    box = np.abs(level - 1.0).argmin(axis=1)
    rows = np.arange(len(points_S))
    r = rel[rows, box]
    axis = np.abs(r).argmax(axis=1)
    normals = np.zeros_like(points_S)
    normals[rows, axis] = np.sign(r[rows, axis])
    return normals, np.abs(level[rows, box] - 1.0)


def station_registration_cloud(spacing_m: float = 0.004) -> tuple[np.ndarray, np.ndarray]:
    """(points, outward normals) of the station in S, as the camera sees it.

    ``station_model_cloud`` plus the cap of the docking guide: the guide is rendered as a closed
    frustum (``models/meshes/station_guide.obj``, mouth at x = GUIDE_MOUTH_X_M), whose mouth disk
    the CAD cloud lacks; without it 3 % of the station's points from the front would have no
    model surface to match.
    """

    points = np.array(station_model_cloud(spacing_m), dtype=float)
    normals, off_box = box_surface_normals(points, sg.STATION_BOXES)
    cone = off_box > 0.05
    if cone.any():
        # Outside of the frustum: radially outward, tilted towards -x as it widens towards +x.
        p = points[cone]
        radial = p - np.column_stack(
            [p[:, 0], np.zeros(len(p)), np.full(len(p), sg.GUIDE_HEIGHT_M)]
        )
        radial /= np.linalg.norm(radial, axis=1, keepdims=True) + 1e-12
        slope = (sg.GUIDE_MOUTH_RADIUS_M - sg.GUIDE_THROAT_RADIUS_M) / (
            sg.GUIDE_MOUTH_X_M - sg.GUIDE_BASE_X_M
        )
        n = radial + np.array([-slope, 0.0, 0.0])
        normals[cone] = n / np.linalg.norm(n, axis=1, keepdims=True)
    # The mouth's cap, a disk facing +x.
    r = np.arange(0.0, sg.GUIDE_MOUTH_RADIUS_M, spacing_m)
    y, z = np.meshgrid(np.r_[-r[:0:-1], r], np.r_[-r[:0:-1], r])
    inside = y**2 + z**2 <= sg.GUIDE_MOUTH_RADIUS_M**2
    cap = np.column_stack(
        [np.full(inside.sum(), sg.GUIDE_MOUTH_X_M), y[inside], z[inside] + sg.GUIDE_HEIGHT_M]
    )
    cap_normals = np.tile([1.0, 0.0, 0.0], (len(cap), 1))
    return np.vstack([points, cap]), np.vstack([normals, cap_normals])


def station_gicp_model(spacing_m: float = 0.004, covariance_neighbours: int = 10) -> GicpModel:
    """The station's registration cloud with outward normals, for :func:`refine`."""
    points, normals = station_registration_cloud(spacing_m)
    return GicpModel(points, covariance_neighbours, normals)


@functools.lru_cache(maxsize=2)
def station_gicp_model_cached(spacing_m: float, covariance_neighbours: int) -> GicpModel:
    """:func:`station_gicp_model`, built once per process and parameters (it holds the visible-model
    cache, so every caller in a process shares it)."""
    return station_gicp_model(spacing_m, covariance_neighbours)


def refine_against_station(
    spacing_m: float,
    covariance_neighbours: int,
    config: GicpConfig,
    K: np.ndarray,
    data_W: np.ndarray,
    X_SW_init: np.ndarray,
    X_WO: np.ndarray,
    tracking: bool,
    warm_up: bool = False,
) -> GicpResult:
    """:func:`refine` against the station model of these parameters, seen from camera X_WO with
    intrinsics K: the picklable form the pipelined tracker hands to its worker process.
    ``warm_up``: a call that only builds the model and compiles the kernels; it leaves no
    visible model behind."""
    model = station_gicp_model_cached(spacing_m, covariance_neighbours)
    result = refine(data_W, model, X_SW_init, config, (X_WO, K), tracking)
    if warm_up:
        model.forget_visible_models()
    return result


def alignment_quality(
    data_W: np.ndarray,
    model: GicpModel,
    X_SW: np.ndarray,
    inlier_distance_m: float,
    num_threads: int = 1,
) -> tuple[float, float]:
    """(fitness, inlier RMSE [m]) of the data under X_SW against the model."""
    if len(data_W) == 0:
        return 0.0, float("inf")
    dist = model.nearest_distances(data_W @ X_SW[:3, :3].T + X_SW[:3, 3], num_threads)
    inliers = dist <= inlier_distance_m
    fitness = float(inliers.mean())
    rmse = float(np.sqrt(np.mean(dist[inliers] ** 2))) if inliers.any() else float("inf")
    return fitness, rmse


def inlier_distance(data_W: np.ndarray, config: GicpConfig, view=None) -> float:
    """The fitness's inlier distance [m]: ``inlier_distance_m``, or ``inlier_noise_sigmas`` times
    the RMS depth noise predicted for the points (seen from the camera of ``view`` = (X_WO, K))
    when that is more."""
    if view is None or not config.depth_sigma_at_1m_m:
        return config.inlier_distance_m
    noise = predicted_depth_rms(data_W, view[0], config.depth_sigma_at_1m_m)
    return inlier_distance_for(config, noise)


def data_point_limits(
    data_W: np.ndarray, config: GicpConfig, view=None, tracking: bool = False
) -> tuple[int, int]:
    """(at most this many data points, of those this many in the subsampled rounds) of a
    refinement (0: all): ``max_data_points`` and ``coarse_data_points``; for a tracking update
    seen from the camera of ``view`` = (X_WO, K), ``tracking_min_data_points`` times (the
    predicted RMS depth noise / ``tracking_noise_reference_m``)^2 within [min, max] (the fit's
    error goes as the noise over the square root of the count), the coarse share in proportion."""
    limit, coarse = config.max_data_points, config.coarse_data_points
    least = config.tracking_min_data_points
    if not (tracking and view is not None and least > 0 and limit > least):
        return limit, coarse
    if not config.depth_sigma_at_1m_m or config.tracking_noise_reference_m <= 0:
        return limit, coarse
    noise = predicted_depth_rms(data_W, view[0], config.depth_sigma_at_1m_m)
    wanted = least * (noise / config.tracking_noise_reference_m) ** 2
    count = int(min(limit, max(least, math.ceil(wanted))))
    return count, int(round(coarse * count / limit))


def refine(
    data_W: np.ndarray,
    model: GicpModel,
    X_SW_init: np.ndarray,
    config: GicpConfig | None = None,
    view: tuple[np.ndarray, np.ndarray] | None = None,
    tracking: bool = False,
) -> GicpResult:
    """GICP from X_SW_init (4x4); never raises for small or empty clouds (returns unconverged).

    ``view = (X_WO, K)``, the camera pose and intrinsics of the data, turns on registration
    against the visible model (module docstring). ``tracking``: X_SW_init is the previous
    refinement's result, within millimetres, so the coarse rounds are left out
    (``GicpConfig.tracking_coarse_rounds``): on a good start the coarse GICP on the subsample
    moves the estimate 1-3 cm away, and the fine rounds have to bring it back.
    """
    config = config or GicpConfig()
    start = time.perf_counter()
    data = np.asarray(data_W, dtype=float).reshape(-1, 3)
    data = data[np.all(np.isfinite(data), axis=1)]
    X_SW = np.asarray(X_SW_init, dtype=float)
    if len(data) < 10:
        return GicpResult(
            X_SW.copy(), 0.0, float("inf"), False, 0, time.perf_counter() - start, len(data)
        )
    # A fixed random order (not a stride: the cloud comes in image-row order, and strided subsets
    # of it form lines whose k-NN covariances are degenerate; Open3D's GICP then diverged); the
    # coarse rounds take a prefix of it (GicpConfig.coarse_data_points).
    data = data[np.random.default_rng(0).permutation(len(data))]
    limit, coarse_points = data_point_limits(data, config, view, tracking)
    if limit and len(data) > limit:
        data = data[:limit]
    data = np.ascontiguousarray(data)
    if config.backend not in BACKENDS:
        raise ValueError(f"unknown GICP backend {config.backend!r} ({', '.join(BACKENDS)})")
    converged, iterations = False, 0
    align = BACKENDS[config.backend]
    if config.backend == "planar":
        X_SW = upright_X_SW(X_SW)
    X_SW_start = X_SW.copy()
    coarse_rounds = config.tracking_coarse_rounds if tracking else config.coarse_rounds
    fine_iterations = config.tracking_max_iterations if tracking else config.max_iterations
    rounds = _rounds(config, view is not None, coarse_rounds, fine_iterations)
    for index, round_ in enumerate(rounds):
        target = model
        if view is not None:
            reuse = config.visible_reuse_distance_fraction
            first_fine = coarse_rounds > 0 and index == coarse_rounds
            if first_fine and _corrected_view(X_SW_start, X_SW, view[0], config):
                reuse = 0.0  # the coarse round moved the estimate: see it from where it is now
            target = model.visible_model(np.linalg.inv(X_SW), view[0], view[1], reuse)
        round_data = data
        if round_.subsample and 0 < coarse_points < len(data):
            round_data = data[:coarse_points]
        if round_.trim:
            # Drop the points far from the (visible) model -- depth noise behind silhouettes,
            # mixed surfaces -- before the accurate final round: they bias its in-plane rotation.
            d = target.nearest_distances(data @ X_SW[:3, :3].T + X_SW[:3, 3], config.num_threads)
            keep = d <= max(
                config.outlier_trim_factor * float(np.median(d)), config.outlier_trim_min_m
            )
            if keep.sum() >= 10:
                round_data = np.ascontiguousarray(data[keep])
        X_new, converged, n = align(round_data, target, X_SW, config, round_)
        iterations += n
        if not np.all(np.isfinite(X_new)):
            converged = False  # a diverged solve (Open3D can return NaN): keep the last pose
            break
        X_SW = X_new
    fitness, rmse = alignment_quality(
        data, model, X_SW, inlier_distance(data, config, view), config.num_threads
    )
    return GicpResult(
        X_SW, fitness, rmse, converged, iterations, time.perf_counter() - start, len(data)
    )


def camera_position_S(X_SW: np.ndarray, X_WO: np.ndarray) -> np.ndarray:
    """The camera's position in the station frame, for the estimate X_SW: what decides which of
    the station a pinhole camera sees."""
    return (X_SW @ X_WO)[:3, 3]


def _corrected_view(X_SW_a, X_SW_b, X_WO, config: GicpConfig) -> bool:
    """Whether the camera's position in the station frame differs between the estimates X_SW_a
    and X_SW_b by more than ``visible_rebuild_correction_fraction`` of its distance."""
    p_a, p_b = camera_position_S(X_SW_a, X_WO), camera_position_S(X_SW_b, X_WO)
    limit = config.visible_rebuild_correction_fraction * np.linalg.norm(p_b)
    return bool(np.linalg.norm(p_a - p_b) > limit)


class Round(NamedTuple):
    """One registration round of :func:`refine`."""

    kind: str  # "GICP" or "PLANE_ICP"
    distance_m: float  # correspondence distance
    rotation_epsilon_deg: float  # convergence: update rotation below this ...
    translation_epsilon_m: float  # ... and translation below this
    max_iterations: int
    subsample: bool  # on the first GicpConfig.coarse_data_points data points only
    trim: bool  # without the data's outliers (GicpConfig.outlier_trim_factor)


def _rounds(
    config: GicpConfig, have_view: bool, coarse_rounds: int, fine_iterations: int
) -> list[Round]:
    """The rounds of :func:`refine`.

    With a view: ``coarse_rounds`` GICP rounds (wide correspondence distance, loose
    convergence, subsampled data; each against the model visible from the estimate so far), then
    the fine round (point-to-plane if ``final_point_to_plane``, at the fine distance, tight
    convergence, at most ``fine_iterations``). With ``outlier_trim_factor`` the fine round runs
    first on the subsample, then on all data without its outliers. Without a view: one GICP
    round at the wide distance with tight convergence.
    """
    wide, fine = config.max_correspondence_distance_m, config.fine_correspondence_distance_m
    tight = (config.fine_rotation_epsilon_deg, config.fine_translation_epsilon_m)
    tight += (int(fine_iterations),)
    loose = (config.coarse_rotation_epsilon_deg, config.coarse_translation_epsilon_m)
    loose += (config.coarse_max_iterations,)
    last = "PLANE_ICP" if config.final_point_to_plane else "GICP"
    if not have_view:
        return [Round("GICP", wide, *tight, False, False)]
    rounds = [Round("GICP", wide, *loose, True, False)] * max(0, coarse_rounds)
    if config.outlier_trim_factor <= 0:
        return rounds + [Round(last, fine, *tight, False, False)]
    # Trim only once the fine round has converged: residuals at the coarse estimate are largest
    # on the points that show its remaining rotation error, so trimming there would hide it
    # (1.3 deg left from a 5 deg start instead of 0.1 deg).
    return rounds + [Round(last, fine, *tight, True, False), Round(last, fine, *tight, False, True)]


def _small_gicp_source(data: np.ndarray, neighbours: int, kind: str, num_threads: int):
    """The data as a small_gicp cloud; GICP needs its covariances (2.29), point-to-plane only
    the target's normals."""
    # small_gicp on first use: only the process that runs GICP loads it.
    import small_gicp

    source = small_gicp.PointCloud(data)
    if kind == "GICP":
        tree = small_gicp.KdTree(source, num_threads=num_threads)
        small_gicp.estimate_covariances(
            source, tree, num_neighbors=neighbours, num_threads=num_threads
        )
    return source


def _refine_small_gicp(data, model: GicpModel, X_init, config: GicpConfig, round_: Round):
    # small_gicp on first use: only the process that runs GICP loads it.
    import small_gicp

    target, target_tree = model.small_gicp(config.num_threads)
    result = small_gicp.align(
        target,
        _small_gicp_source(data, config.covariance_neighbours, round_.kind, config.num_threads),
        target_tree,
        init_T_target_source=X_init,
        registration_type=round_.kind,
        max_correspondence_distance=round_.distance_m,
        max_iterations=round_.max_iterations,
        rotation_epsilon=np.radians(round_.rotation_epsilon_deg),
        translation_epsilon=round_.translation_epsilon_m,
        num_threads=config.num_threads,
    )
    return np.asarray(result.T_target_source), bool(result.converged), int(result.iterations)


def _refine_open3d(data, model: GicpModel, X_init, config: GicpConfig, round_: Round):
    # Open3D on first use (~0.5 s to import): only the processes that build clouds load it.
    import open3d as o3d

    reg = o3d.pipelines.registration
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(data))
    source.estimate_covariances(o3d.geometry.KDTreeSearchParamKNN(config.covariance_neighbours))
    criteria = reg.ICPConvergenceCriteria(
        relative_fitness=1e-7, relative_rmse=1e-7, max_iteration=round_.max_iterations
    )
    distance = round_.distance_m
    if round_.kind == "PLANE_ICP":
        result = reg.registration_icp(
            source,
            model.open3d(),
            distance,
            X_init,
            reg.TransformationEstimationPointToPlane(),
            criteria,
        )
    else:
        result = reg.registration_generalized_icp(
            source,
            model.open3d(),
            distance,
            X_init,
            reg.TransformationEstimationForGeneralizedICP(),
            criteria,
        )
    return np.asarray(result.transformation).copy(), True, round_.max_iterations


def upright_X_SW(X_SW: np.ndarray) -> np.ndarray:
    """The X_SW of an upright station (on the floor, rotated about z only) with the planar part
    (x, y, yaw of the projected x axis) of the station pose X_WS = X_SW^-1."""
    return frames.upright_pose(RigidTransform(np.linalg.inv(X_SW))).inverse().GetAsMatrix4()


def _refine_planar(data, model: GicpModel, X_init, config: GicpConfig, round_: Round):
    """Point-to-plane ICP (2.31) restricted to the station's planar pose: Gauss-Newton on
    sum_i (n_i . (T p_i - q_i))^2 over a planar increment T = (tx, ty, theta) in S of the
    upright X_init (q_i the closest model point within the round's distance, n_i its normal);
    converged when the increment is below the round's epsilons."""
    cloud, tree = model.small_gicp(config.num_threads)
    normals = model.normals  # the station's outward normals, else small_gicp's k-NN ones
    if normals is None:
        normals = np.asarray(cloud.normals())[:, :3]
    X = np.asarray(X_init, dtype=float).copy()
    max_sq = round_.distance_m**2
    rot_eps, trans_eps = np.radians(round_.rotation_epsilon_deg), round_.translation_epsilon_m
    for iteration in range(1, round_.max_iterations + 1):
        p = data @ X[:3, :3].T + X[:3, 3]
        index, sq = tree.batch_nearest_neighbor_search(p, num_threads=config.num_threads)
        index, sq = np.asarray(index), np.asarray(sq, dtype=float)
        near = (index >= 0) & (sq <= max_sq)
        if near.sum() < 10:
            return X, False, iteration
        p, n = p[near], normals[index[near]]
        q = model.points[index[near]]
        r = np.einsum("ij,ij->i", n, p - q)
        J = np.column_stack([n[:, 0], n[:, 1], n[:, 1] * p[:, 0] - n[:, 0] * p[:, 1]])
        H = J.T @ J + 1e-9 * np.eye(3)
        tx, ty, theta = np.linalg.solve(H, -J.T @ r)
        c, s = np.cos(theta), np.sin(theta)
        step = np.eye(4)
        step[:2, :2] = [[c, -s], [s, c]]
        step[:2, 3] = (tx, ty)
        X = step @ X
        if abs(theta) < rot_eps and np.hypot(tx, ty) < trans_eps:
            return X, True, iteration
    return X, False, round_.max_iterations


# GicpConfig.backend -> one round's alignment (data, model, X_init, config, round) ->
# (X_SW, converged, iterations).
BACKENDS = {"small_gicp": _refine_small_gicp, "open3d": _refine_open3d, "planar": _refine_planar}
