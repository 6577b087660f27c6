"""GO-ICP: globally optimal registration by nested branch-and-bound (thesis 2.3.1.4, Algorithm 1).

``register(data, model, params)`` finds the rigid transform that maps the data cloud into the
model frame with the least trimmed sum of squared closest-point distances, without an initial
guess:

* Algorithm 1: both clouds are centred on their means and scaled by s = 1 / max(r_D, r_M) into
  the unit ball; the search runs there and the result is de-normalised,
  T_final = T_model S^-1 T_norm S T_data (:func:`denormalize`).
* Outer branch-and-bound over rotations, parameterised by angle-axis vectors in the radius-pi
  ball (2.33), split into boxes; for each box the inner branch-and-bound over translations gives
  an upper bound (rotation at the box centre) and a lower bound (with the rotation uncertainty
  g_r(x) of (2.34)-(2.35)); boxes whose lower bound cannot beat the best error are pruned.
* Bounds (2.36)-(2.39) from a cached 3-D distance transform of the model
  (:mod:`drake_dock.perception.distance_transform`), with trimming (2.40).
* Local ICP (scipy cKDTree) whenever a better upper bound appears; the search stops when
  best error - lowest lower bound < mse_threshold * K (the MSE threshold stop).
* Optional planar prior (``GoIcpConfig.planar_prior``): for clouds that share the z axis and the
  floor (data in the map frame, model in the station frame), rotations are limited to yaw in
  [-pi, pi] with roll/pitch components within ``planar_tilt_deg``, and the translation's z to the
  value the common floor fixes (+- a margin). It is an option on top of the full SO(3) search.

The numerics live in :mod:`drake_dock.perception.goicp_bnb` (numba).
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from drake_dock.config.perception import GoIcpConfig
from drake_dock.perception import goicp_bnb
from drake_dock.perception.distance_transform import DistanceTransform, cached_distance_transform


@dataclass
class GoIcpResult:
    """Result of :func:`register`. ``transform`` maps data points into the model frame."""

    # 4x4 homogeneous transform X_MD: p_model = R p_data + t.
    transform: np.ndarray
    # Trimmed RMS closest-point distance of the data under ``transform`` [m] (exact, KD-tree).
    error: float
    # Wall-clock time of the registration [s], excluding a distance-transform build.
    runtime_s: float
    # The trimmed SSE of (2.40) that the search minimised, in the normalised frame.
    objective: float = math.inf
    # True when the branch-and-bound closed the gap (False: time limit or empty input).
    converged: bool = False
    # Rotation boxes expanded, inner translation nodes expanded, local ICP runs.
    rotation_nodes: int = 0
    translation_nodes: int = 0
    icp_runs: int = 0
    # Data points used (after subsampling) and inliers K = (1 - r) N counted in the objective.
    data_points: int = 0
    inliers: int = 0
    # Time spent building the distance transform in this call [s] (0 when cached).
    dt_build_s: float = 0.0
    # Normalisation of Algorithm 1: data and model centroids [m] and the scale s [1/m].
    normalization: dict = field(default_factory=dict)


@dataclass
class Normalization:
    """Centring and scaling of Algorithm 1, steps 1-4."""

    c_data: np.ndarray
    c_model: np.ndarray
    scale: float

    @staticmethod
    def of(data: np.ndarray, model: np.ndarray) -> Normalization:
        c_d = data.mean(axis=0)
        c_m = model.mean(axis=0)
        r_d = float(np.max(np.linalg.norm(data - c_d, axis=1)))
        r_m = float(np.max(np.linalg.norm(model - c_m, axis=1)))
        return Normalization(c_d, c_m, 1.0 / max(r_d, r_m, 1e-9))

    def data(self, points: np.ndarray) -> np.ndarray:
        return (points - self.c_data) * self.scale

    def model(self, points: np.ndarray) -> np.ndarray:
        return (points - self.c_model) * self.scale


def denormalize(R_norm: np.ndarray, t_norm: np.ndarray, norm: Normalization) -> np.ndarray:
    """T_final = T_model S^-1 T_norm S T_data (Algorithm 1, steps 6-9), as a 4x4 matrix."""
    T_data = np.eye(4)
    T_data[:3, 3] = -norm.c_data
    T_model = np.eye(4)
    T_model[:3, 3] = norm.c_model
    S = np.diag([norm.scale, norm.scale, norm.scale, 1.0])
    S_inv = np.diag([1.0 / norm.scale] * 3 + [1.0])
    T_norm = np.eye(4)
    T_norm[:3, :3] = R_norm
    T_norm[:3, 3] = t_norm
    return T_model @ S_inv @ T_norm @ S @ T_data


def normalize_transform(T_final: np.ndarray, norm: Normalization) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`denormalize`: (R, t) in the normalised frame of a metric transform."""
    R = T_final[:3, :3]
    t = norm.scale * (T_final[:3, 3] + R @ norm.c_data - norm.c_model)
    return R.copy(), t


def rotation_from_angle_axis(r: np.ndarray) -> np.ndarray:
    """Rodrigues' formula (2.33)."""
    return goicp_bnb.rodrigues(float(r[0]), float(r[1]), float(r[2]))


def rotation_uncertainty(half_diagonal: float, norms: np.ndarray) -> np.ndarray:
    """g_r(x) of (2.35) for a rotation box of half-diagonal |w| (sqrt(3) sigma_r for a cube)."""
    return 2.0 * np.sin(min(half_diagonal / 2.0, np.pi / 2.0)) * norms


class _Problem:
    """The normalised problem: data, model tree, distance-transform lookup constants."""

    def __init__(self, data_n, model_n, norm: Normalization, dt: DistanceTransform, K, tol):
        self.data = np.ascontiguousarray(data_n)
        self.norms = np.linalg.norm(self.data, axis=1)
        self.tree = cKDTree(model_n)
        self.K = int(K)
        # Normalised p -> grid index (p / s + c_M - origin) / h; distance * s back to normalised.
        self.a = 1.0 / (norm.scale * dt.spacing)
        self.b = np.ascontiguousarray((norm.c_model - dt.origin) / dt.spacing)
        self.dscale = float(norm.scale)
        self.grid = dt.values
        self.tol = float(tol)

    def error(self, R: np.ndarray, t: np.ndarray) -> float:
        """Trimmed SSE through the distance transform, the search's objective."""
        rotated = np.ascontiguousarray(self.data @ R.T)
        return float(
            goicp_bnb.trimmed_error(rotated, t, self.K, self.grid, self.a, self.b, self.dscale)
        )

    def icp(self, R, t, iterations: int, tolerance: float):
        """Trimmed point-to-point ICP (2.23)-(2.28) in the normalised frame from (R, t)."""
        n = self.data.shape[0]
        previous = math.inf
        for _ in range(iterations):
            moved = self.data @ R.T + t
            dist, idx = self.tree.query(moved, k=1)
            if self.K < n:
                keep = np.argpartition(dist, self.K - 1)[: self.K]
            else:
                keep = slice(None)
            p = self.data[keep]
            q = self.tree.data[idx[keep]]
            mse = float(np.mean(dist[keep] ** 2))
            p_bar, q_bar = p.mean(axis=0), q.mean(axis=0)
            H = (p - p_bar).T @ (q - q_bar)  # (2.24)
            U, _, Vt = np.linalg.svd(H)
            D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])  # (2.26)
            R = Vt.T @ D @ U.T  # (2.27)
            t = q_bar - R @ p_bar  # (2.28)
            if abs(previous - mse) < tolerance:
                break
            previous = mse
        return R, t


def _split(centre: np.ndarray, half: np.ndarray):
    """Children of a box: halve the axes longer than half the longest."""
    m = half.max()
    axes = half > 0.5 * m
    child_half = np.where(axes, half / 2, half)
    offsets = [np.array([-1.0, 1.0]) if a else np.array([0.0]) for a in axes]
    grid = np.stack(np.meshgrid(*offsets, indexing="ij"), axis=-1).reshape(-1, 3)
    centres = centre + grid * child_half
    halves = np.broadcast_to(child_half, centres.shape).copy()
    return np.ascontiguousarray(centres), halves


def _polish(data: np.ndarray, model: np.ndarray, T: np.ndarray, params: GoIcpConfig):
    """Trimmed point-to-point ICP in metres from T; returns (T, closest distances)."""
    tree = cKDTree(model)
    R, t = T[:3, :3].copy(), T[:3, 3].copy()
    K = max(3, int(round((1.0 - params.trim_fraction) * len(data))))
    previous = math.inf
    for _ in range(params.polish_iterations):
        dist, idx = tree.query(data @ R.T + t, k=1)
        keep = np.argpartition(dist, K - 1)[:K] if K < len(data) else slice(None)
        mse = float(np.mean(dist[keep] ** 2))
        if previous - mse < 1e-10:
            break
        previous = mse
        p, q = data[keep], tree.data[idx[keep]]
        p_bar, q_bar = p.mean(axis=0), q.mean(axis=0)
        U, _, Vt = np.linalg.svd((p - p_bar).T @ (q - q_bar))
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
        R_new = Vt.T @ D @ U.T
        R, t = R_new, q_bar - R_new @ p_bar
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = R, t
    dist, _ = tree.query(data @ R.T + t, k=1)
    return out, dist


def _seed_rotations(centre, half, depth: int, ball_limit: float) -> np.ndarray:
    """Centres of the boxes ``depth`` splits below the root (inside the pi-ball if limited)."""
    centres, halves = centre[None, :], half[None, :]
    for _ in range(depth):
        parts = [_split(c, h) for c, h in zip(centres, halves)]
        centres = np.concatenate([p[0] for p in parts])
        halves = np.concatenate([p[1] for p in parts])
    if ball_limit > 0:
        centres = centres[np.linalg.norm(centres, axis=1) <= ball_limit]
    return np.ascontiguousarray(centres)


_WARM = False


def warm_up() -> None:
    """Compile the numba kernels (or load them from numba's cache) on a tiny problem, so that
    the first real registration's time limit is not spent compiling (~10 s on a fresh clone)."""
    global _WARM
    if _WARM:
        return
    rng = np.random.default_rng(0)
    model = rng.uniform(-0.1, 0.1, (60, 3))
    dt = DistanceTransform(
        values=np.zeros((8, 8, 8), dtype=np.float32),
        origin=np.full(3, -0.2),
        spacing=0.05,
        key="warm-up",
    )
    register(model[:20], model, GoIcpConfig(time_limit_s=60.0), distance_transform=dt)
    _WARM = True


def register(
    data: np.ndarray,
    model: np.ndarray,
    params: GoIcpConfig | None = None,
    *,
    distance_transform: DistanceTransform | None = None,
    rotation_domain: tuple[np.ndarray, np.ndarray] | None = None,
) -> GoIcpResult:
    """Globally register ``data`` (N, 3) to ``model`` (M, 3), both in metres.

    Returns a :class:`GoIcpResult` whose ``transform`` maps data into the model frame. Never
    raises for degenerate clouds: fewer than 3 data points give the identity, unconverged.
    ``distance_transform`` may be passed to reuse one built for this model and grid.

    ``rotation_domain = (R_c, w)`` searches rotations R = exp([r]) R_c with r in the box of
    half-widths w (radians, model-frame axes) instead of the default domain (the pi-ball, or the
    planar prior's yaw circle); the bounds hold unchanged since angle(exp(r) R_c, exp(r0) R_c) =
    angle(exp(r), exp(r0)) <= |r - r0|. Verification retries use it to search only orientations
    that face the camera.
    """
    params = params or GoIcpConfig()
    start = time.perf_counter()
    data = np.asarray(data, dtype=float).reshape(-1, 3)
    model = np.asarray(model, dtype=float).reshape(-1, 3)
    data = data[np.all(np.isfinite(data), axis=1)]
    if data.shape[0] < 3 or model.shape[0] < 3:
        return GoIcpResult(np.eye(4), math.inf, time.perf_counter() - start)
    all_data = data
    if params.max_data_points and data.shape[0] > params.max_data_points:
        rng = np.random.default_rng(params.seed)
        data = data[rng.choice(data.shape[0], params.max_data_points, replace=False)]

    dt = distance_transform
    if dt is None:
        dt = cached_distance_transform(model, params.dt_grid_size, params.dt_extent_factor)
    dt_build_s = dt.build_time_s if distance_transform is None else 0.0
    dt.build_time_s = 0.0  # reported once, by the call that built it
    search_start = time.perf_counter()

    norm = Normalization.of(data, model)
    data_n, model_n = norm.data(data), norm.model(model)
    R_c = np.eye(3) if rotation_domain is None else np.asarray(rotation_domain[0], dtype=float)
    data_n = data_n @ R_c.T  # search R = exp([r]) R_c: pre-rotate the data by R_c
    n = data_n.shape[0]
    K = max(1, int(round((1.0 - params.trim_fraction) * n)))
    tol = dt.lookup_tolerance * norm.scale if params.rigorous_bounds else 0.0
    problem = _Problem(data_n, model_n, norm, dt, K, tol)
    sse_threshold = params.mse_threshold * K

    # Search domains.
    t_centre = np.zeros(3)
    t_half = np.full(3, float(params.translation_half_width))
    if params.planar_prior:
        tilt = math.radians(params.planar_tilt_deg)
        r_centre, r_half = np.zeros(3), np.array([tilt, tilt, math.pi])
        # With a pure yaw R, p_model_z = p_data_z fixes t_z = s (c_D,z - c_M,z).
        t_centre[2] = norm.scale * (norm.c_data[2] - norm.c_model[2])
        t_half[2] = norm.scale * params.planar_z_margin_m + math.sin(tilt)
        ball_limit = 0.0
    else:
        r_centre, r_half = np.zeros(3), np.full(3, math.pi)
        ball_limit = math.pi
    if rotation_domain is not None:
        r_centre = np.zeros(3)
        r_half = np.minimum(np.asarray(rotation_domain[1], dtype=float), math.pi)
        ball_limit = math.pi

    # Initial best: ICP from the identity (as the original) ...
    R_best, t_best = problem.icp(
        np.eye(3), t_centre.copy(), params.icp_iterations, params.icp_tolerance
    )
    best = problem.error(R_best, t_best)
    best_id = problem.error(np.eye(3), t_centre)
    if best_id < best:
        R_best, t_best, best = np.eye(3), t_centre.copy(), best_id
    icp_runs = 1
    # ... then from the most promising centres of a coarse partition of the rotation domain (the
    # boxes at depth ``seed_depth``, scored by their error with the centroids aligned). Any
    # attained error is a valid upper bound, so this only speeds the search up: a good upper bound
    # early prunes most of the tree, and often stops it at once (MSE threshold).
    if params.seed_depth > 0 and params.seed_icp_runs > 0:
        seeds = _seed_rotations(r_centre, r_half, params.seed_depth, ball_limit)
        scores = goicp_bnb.score_rotations(
            problem.data, seeds, t_centre, K, problem.grid, problem.a, problem.b, problem.dscale
        )
        for j in np.argsort(scores)[: params.seed_icp_runs]:
            R_icp, t_icp = problem.icp(
                rotation_from_angle_axis(seeds[j]),
                t_centre.copy(),
                params.icp_iterations,
                params.icp_tolerance,
            )
            icp_runs += 1
            e_icp = problem.error(R_icp, t_icp)
            if e_icp < best:
                best, R_best, t_best = e_icp, R_icp, t_icp
            if best < sse_threshold:
                break

    # Exploration order (``explore_order``): best-first on the lower bound as the original, ties
    # broken by the error at the box centre; or the least centre error first. Termination rests
    # on the lower bounds either way: a second heap (lazily cleaned) holds the open boxes' lower
    # bounds, and the search stops when best - min lower bound < threshold (or nothing is open).
    open_boxes = {0: (r_centre, r_half, 0.0)}
    by_centre_error = params.explore_order == "centre_error"
    by_error = [(0.0, 0.0, 0)]
    by_bound = [(0.0, 0)]
    counter = 1
    rotation_nodes = 0
    translation_nodes = 0
    converged = False
    timed_out = False
    deadline = search_start + params.time_limit_s
    while open_boxes:
        while by_bound[0][1] not in open_boxes:
            heapq.heappop(by_bound)
        if best - by_bound[0][0] < sse_threshold:
            converged = True
            break
        if time.perf_counter() > deadline:
            timed_out = True
            break
        _, _, box = heapq.heappop(by_error)
        centre, half, lb = open_boxes.pop(box)
        if lb >= best:
            continue  # pruned by a better solution found since it was queued
        rotation_nodes += 1
        centres, halves = _split(centre, half)
        ubs, ts, lbs, valid, improved, expanded = goicp_bnb.evaluate_rotation_boxes(
            problem.data,
            problem.norms,
            centres,
            halves,
            ball_limit,
            t_centre,
            t_half,
            best,
            sse_threshold,
            problem.tol,
            K,
            problem.grid,
            problem.a,
            problem.b,
            problem.dscale,
            params.max_lower_bound_nodes,
            params.max_upper_bound_nodes,
        )
        translation_nodes += int(expanded)
        if improved >= 0:
            best = float(ubs[improved])
            R_best = rotation_from_angle_axis(centres[improved])
            t_best = ts[improved].copy()
            R_icp, t_icp = problem.icp(R_best, t_best, params.icp_iterations, params.icp_tolerance)
            icp_runs += 1
            e_icp = problem.error(R_icp, t_icp)
            if e_icp < best:
                best, R_best, t_best = e_icp, R_icp, t_icp
        for c in np.flatnonzero(valid):
            if lbs[c] < best:
                open_boxes[counter] = (centres[c], halves[c], float(lbs[c]))
                key = float(ubs[c]) if by_centre_error else float(lbs[c])
                heapq.heappush(by_error, (key, float(ubs[c]), counter))
                heapq.heappush(by_bound, (float(lbs[c]), counter))
                counter += 1
    if not open_boxes and not timed_out:
        converged = True

    T = denormalize(R_best @ R_c, t_best, norm)
    # Polish with trimmed ICP on all data points, in metres (the search used a subsample).
    T, dist = _polish(all_data, model, T, params)
    trimmed = np.sort(dist)[: max(1, int(round((1.0 - params.trim_fraction) * len(dist))))]
    return GoIcpResult(
        transform=T,
        error=float(np.sqrt(np.mean(trimmed**2))),
        runtime_s=time.perf_counter() - search_start,
        objective=float(best),
        converged=converged,
        rotation_nodes=rotation_nodes,
        translation_nodes=translation_nodes,
        icp_runs=icp_runs,
        data_points=n,
        inliers=K,
        dt_build_s=dt_build_s,
        normalization={
            "c_data": norm.c_data.tolist(),
            "c_model": norm.c_model.tolist(),
            "scale": norm.scale,
        },
    )
