"""GICP refinement of the station pose (thesis 2.3.1.3, eqs. (2.29)-(2.32), and 5.2.2).

:func:`refine` aligns the preprocessed data cloud (map frame W) to the station model (frame S)
from an initial X_SW and returns the refined X_SW with its fitness. Two backends:

* ``small_gicp`` (default): koide3/small_gicp's GICP with per-point covariances from k-NN;
* ``open3d``: ``open3d.pipelines.registration.registration_generalized_icp``.

Measured on the station cloud at ~2 m (``scripts/bench_perception.py``): small_gicp refines in a
few milliseconds, Open3D takes several times longer for the same accuracy, so small_gicp is the
default (DESIGN.md's prototype found the same: 10 ms against 28 ms, and more accurate).

The model is the station's CAD cloud, which holds faces no camera sees at once (backs, the
panel's rear, posts behind the panel). Registered against all of it, GICP slides into local
minima a few centimetres off (a 5 cm start offset along the view puts the front panel onto the
rear posts). So when the camera pose and intrinsics are given, each refinement registers against
the *visible* model: points whose outward normal faces the camera and that survive a coarse
z-buffer from the current estimate; the visible set is recomputed from the result once and the
refinement repeated. Model normals come from the station's boxes and cone
(:func:`station_gicp_model`).

Fitness and inlier RMSE are computed the same way for both backends, from exact closest-point
distances (scipy cKDTree) after alignment: fitness = fraction of data points within
``inlier_distance_m`` of the model, inlier RMSE = RMS of those distances.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from drake_dock.config.perception import GicpConfig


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
    """The station model (frame S), with optional outward normals for visibility culling."""

    def __init__(
        self,
        model_points_S: np.ndarray,
        covariance_neighbours: int = 10,
        normals_S: np.ndarray | None = None,
    ):
        self.points = np.array(model_points_S, dtype=float).reshape(-1, 3)
        self.normals = None if normals_S is None else np.array(normals_S, dtype=float)
        self.tree = cKDTree(self.points)
        self._k = int(covariance_neighbours)
        self._small = None
        self._open3d = None
        self._visible_cache = None

    def visible_model(self, X_WS: np.ndarray, X_WO: np.ndarray, K: np.ndarray) -> GicpModel:
        """The model restricted to :meth:`visible_from`, prepared; reused while the station's
        pose relative to the camera stays within 1 cm / 1 deg of the one it was built for (the
        usual case between tracking updates)."""
        X_OS = np.linalg.inv(X_WO) @ X_WS
        cached = self._visible_cache
        if cached is not None:
            X_prev, model = cached
            dR = X_prev[:3, :3].T @ X_OS[:3, :3]
            angle = np.degrees(np.arccos(np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0)))
            if np.linalg.norm(X_prev[:3, 3] - X_OS[:3, 3]) < 0.01 and angle < 1.0:
                return model
        visible = self.visible_from(X_WS, X_WO, K)
        model = self.subset(visible) if visible.sum() >= 10 else self
        self._visible_cache = (X_OS, model)
        return model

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
        p = self.points @ X_OS[:3, :3].T + X_OS[:3, 3]
        z = p[:, 2]
        ok = z > 0.05
        if self.normals is not None:
            n = self.normals @ X_OS[:3, :3].T
            ok &= np.einsum("ij,ij->i", n, p) < 0.0
        if not ok.any():
            return ok
        zs = np.where(ok, z, 1.0)
        u = np.floor((K[0, 0] * p[:, 0] / zs + K[0, 2]) / block_px).astype(np.int64)
        v = np.floor((K[1, 1] * p[:, 1] / zs + K[1, 2]) / block_px).astype(np.int64)
        key = np.where(ok, (v + 100000) * 1000000 + (u + 100000), -1)
        order = np.lexsort((z, key))
        sorted_keys = key[order]
        first = np.r_[True, sorted_keys[1:] != sorted_keys[:-1]]
        group = np.cumsum(first) - 1
        z_min = np.empty_like(z)
        z_min[order] = z[order][first][group]
        return ok & (z <= z_min + depth_tolerance_m)

    def small_gicp(self):
        if self._small is None:
            import small_gicp

            cloud = small_gicp.PointCloud(self.points)
            tree = small_gicp.KdTree(cloud)
            small_gicp.estimate_normals_covariances(cloud, tree, num_neighbors=self._k)
            self._small = (cloud, tree)
        return self._small

    def open3d(self):
        if self._open3d is None:
            import open3d as o3d

            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points.copy()))
            cloud.estimate_covariances(o3d.geometry.KDTreeSearchParamKNN(self._k))
            cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(self._k))
            self._open3d = cloud
        return self._open3d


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
    from drake_dock import station_geometry as sg
    from drake_dock.station_model import station_model_cloud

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


def alignment_quality(
    data_W: np.ndarray, model: GicpModel, X_SW: np.ndarray, inlier_distance_m: float
) -> tuple[float, float]:
    """(fitness, inlier RMSE [m]) of the data under X_SW against the model."""
    if len(data_W) == 0:
        return 0.0, float("inf")
    dist, _ = model.tree.query(
        data_W @ X_SW[:3, :3].T + X_SW[:3, 3], k=1, distance_upper_bound=inlier_distance_m
    )
    inliers = np.isfinite(dist)
    fitness = float(inliers.mean())
    rmse = float(np.sqrt(np.mean(dist[inliers] ** 2))) if inliers.any() else float("inf")
    return fitness, rmse


def refine(
    data_W: np.ndarray,
    model: GicpModel,
    X_SW_init: np.ndarray,
    config: GicpConfig | None = None,
    seed: int = 0,
    view: tuple[np.ndarray, np.ndarray] | None = None,
) -> GicpResult:
    """GICP from X_SW_init (4x4); never raises for small or empty clouds (returns unconverged).

    ``view = (X_WO, K)``, the camera pose and intrinsics of the data, turns on registration
    against the visible model (module docstring).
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
    if config.max_data_points and len(data) > config.max_data_points:
        rng = np.random.default_rng(seed)
        data = data[rng.choice(len(data), config.max_data_points, replace=False)]
    data = np.ascontiguousarray(data)
    if config.backend not in ("small_gicp", "open3d"):
        raise ValueError(f"unknown GICP backend {config.backend!r} (small_gicp or open3d)")
    if config.backend == "small_gicp":
        align = _refine_small_gicp
        source = _small_gicp_source(data, config.covariance_neighbours)
    else:
        align, source = _refine_open3d, data
    rounds = max(1, config.visibility_rounds) if view is not None else 1
    converged, iterations = False, 0
    for round_index in range(rounds):
        target = model
        if view is not None:
            target = model.visible_model(np.linalg.inv(X_SW), view[0], view[1])
        last = round_index == rounds - 1 and rounds > 1
        kind = "PLANE_ICP" if last and config.final_point_to_plane else "GICP"
        distance = config.fine_correspondence_distance_m if last else None
        round_source = source
        if last and config.outlier_trim_factor > 0:
            # Drop the points far from the (visible) model -- depth noise behind silhouettes,
            # mixed surfaces -- before the accurate final round: they bias its in-plane rotation.
            d, _ = target.tree.query(data @ X_SW[:3, :3].T + X_SW[:3, 3], k=1)
            keep = d <= config.outlier_trim_factor * max(float(np.median(d)), 1e-4)
            if keep.sum() >= 10:
                round_source = (
                    _small_gicp_source(data[keep], config.covariance_neighbours)
                    if config.backend == "small_gicp"
                    else data[keep]
                )
        X_new, converged, n = align(round_source, target, X_SW, config, kind, distance)
        iterations += n
        if not np.all(np.isfinite(X_new)):
            converged = False  # a diverged solve (Open3D can return NaN): keep the last pose
            break
        X_SW = X_new
    fitness, rmse = alignment_quality(data, model, X_SW, config.inlier_distance_m)
    return GicpResult(
        X_SW, fitness, rmse, converged, iterations, time.perf_counter() - start, len(data)
    )


def _small_gicp_source(data: np.ndarray, neighbours: int):
    import small_gicp

    source = small_gicp.PointCloud(data)
    small_gicp.estimate_normals_covariances(
        source, small_gicp.KdTree(source), num_neighbors=neighbours
    )
    return source


def _refine_small_gicp(
    source, model: GicpModel, X_init, config: GicpConfig, kind="GICP", distance=None
):
    import small_gicp

    target, target_tree = model.small_gicp()
    result = small_gicp.align(
        target,
        source,
        target_tree,
        init_T_target_source=X_init,
        registration_type=kind,
        max_correspondence_distance=distance or config.max_correspondence_distance_m,
        max_iterations=config.max_iterations,
        rotation_epsilon=np.radians(0.005),
        translation_epsilon=1e-5,
    )
    return np.asarray(result.T_target_source), bool(result.converged), int(result.iterations)


def _refine_open3d(data, model: GicpModel, X_init, config: GicpConfig, kind="GICP", distance=None):
    import open3d as o3d

    reg = o3d.pipelines.registration
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(data))
    source.estimate_covariances(o3d.geometry.KDTreeSearchParamKNN(config.covariance_neighbours))
    criteria = reg.ICPConvergenceCriteria(
        relative_fitness=1e-7, relative_rmse=1e-7, max_iteration=config.max_iterations
    )
    if kind == "PLANE_ICP":
        result = reg.registration_icp(
            source,
            model.open3d(),
            distance or config.max_correspondence_distance_m,
            X_init,
            reg.TransformationEstimationPointToPlane(),
            criteria,
        )
    else:
        result = reg.registration_generalized_icp(
            source,
            model.open3d(),
            distance or config.max_correspondence_distance_m,
            X_init,
            reg.TransformationEstimationForGeneralizedICP(),
            criteria,
        )
    return np.asarray(result.transformation).copy(), True, config.max_iterations
