"""Depth image -> station point cloud in the map frame (thesis 2.2, 5.1, Fig. 5.2).

Pipeline (each step a plain function; :func:`preprocess_depth` runs them all):

1. back-project the depth image (metres, optical frame O) with the intrinsics (2.4), vectorised,
   every ``pixel_stride``-th pixel, and move the points into the map frame with X_WO;
2. crop to the region of interest (a map-frame box and a range around the camera);
3. voxel-grid down-sampling (0.012 m leaf, 2.2.1; Open3D's grid);
4. RANSAC plane removal with an orientation constraint (2.2.2, 5.1): a plane is removed if its
   normal is within ``plane_angle_tolerance_deg`` of +z (floor) or of horizontal (wall) and it is
   large -- the floor anywhere, a wall only if a connected patch of its inliers spans more than
   any side of the station, so the station's own faces (vertical planes too) survive; planes not
   removed are set aside and the search goes on. Points just above a removed floor go with it,
   and those near a removed wall (within more than the depth noise at their range);
5. statistical outlier removal (what is left is every obstacle the camera saw), then the largest
   Euclidean cluster of station size (the station) and the clusters next to it;
6. a second, full-resolution pass for tracking: only the pixels inside the image rectangle onto
   which the station cloud projects are back-projected (every pixel), cropped to the station's
   box and kept near its points, and down-sampled with a finer voxel (GICP's accuracy needs it;
   GO-ICP works on the 0.012 m cloud of step 5).

Degenerate input (empty, all-NaN or no-return images, too few points left) gives an empty
:class:`StationCloud` with ``valid = False`` and a reason, never an exception.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy import ndimage

from drake_dock.config.perception import PreprocessConfig

# A wall candidate must span more than this in its plane [m] (the station's largest side is
# 0.65 m), so that the station's own vertical faces are never removed as walls.
MIN_WALL_EXTENT_M = 0.9
# Grid cell of the in-plane patches whose extent that is [m]: the DBSCAN neighbourhood.
WALL_CELL_M = 0.05


@dataclass(frozen=True)
class CloudSampling:
    """How the preprocessor sampled a cloud: the camera's intrinsics and image size, and its
    own settings (pixel stride, depth range, ROI, voxel leaf, floor clearance)."""

    K: np.ndarray
    width: int
    height: int
    preprocess: PreprocessConfig


@dataclass
class StationCloud:
    """The preprocessed cloud: points on the station (hopefully only) in the map frame W."""

    # (N, 3) points in W [m]; empty when not valid.
    points_W: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # False for an empty or too small cloud; ``reason`` says why.
    valid: bool = False
    # Simulation (or sensor) time of the depth image [s].
    timestamp_s: float = 0.0
    reason: str = ""
    # Points after back-projection, after the voxel grid, and removed planes (kind, normal, d).
    raw_points: int = 0
    voxel_points: int = 0
    planes: list = field(default_factory=list)
    # Camera position in W when the image was taken [m] (for verification / ROI).
    camera_position_W: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # The finer cloud of step 6 for GICP tracking (W) [m]; equals points_W if the pass is off.
    tracking_points_W: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # Pose of the camera (optical frame) in W, 4x4.
    X_WO: np.ndarray = field(default_factory=lambda: np.eye(4))
    # Everything above the floor that is not a wall, the station's cluster or not: the points
    # left after plane and outlier removal at least obstacle_min_height_m high (W) [m]. The
    # proximity guard keeps clear of all of them, not only of what was taken for the station.
    obstacle_points_W: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # How the cloud was sampled from its image (None for a cloud not made from one).
    sampling: CloudSampling | None = None

    @property
    def points(self) -> np.ndarray:
        """Alias of ``points_W`` for consumers that take any object with ``points`` (N, 3)."""
        return self.points_W


def depth_to_points_O(
    depth: np.ndarray,
    K: np.ndarray,
    stride: int = 1,
    depth_min_m: float = 0.0,
    depth_max_m: float = np.inf,
    window: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """(N, 3) points in the optical frame O from a depth image [m] (H, W) or (H, W, 1).

    Pixels with no return (NaN, inf, 0) or outside [depth_min_m, depth_max_m] are dropped;
    ``window = (u0, v0, u1, v1)`` restricts to pixels u0 <= u < u1, v0 <= v < v1. Pixel (u, v)
    is the ray through ((u - cx) / fx, (v - cy) / fy), Drake's DepthImageToPointCloud convention.
    """
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim == 3:
        depth = depth[..., 0]
    if depth.ndim != 2 or depth.size == 0:
        return np.zeros((0, 3))
    stride = max(1, int(stride))
    u0, v0, u1, v1 = window or (0, 0, depth.shape[1], depth.shape[0])
    u0, v0 = max(0, int(u0)), max(0, int(v0))
    u1, v1 = min(depth.shape[1], int(u1)), min(depth.shape[0], int(v1))
    if u1 <= u0 or v1 <= v0:
        return np.zeros((0, 3))
    z = depth[v0:v1:stride, u0:u1:stride]
    v, u = np.mgrid[v0:v1:stride, u0:u1:stride]
    with np.errstate(invalid="ignore"):
        keep = np.isfinite(z) & (z > max(depth_min_m, 0.0)) & (z <= depth_max_m)
    z = z[keep].astype(float)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    x = (u[keep] - cx) * z / fx
    y = (v[keep] - cy) * z / fy
    return np.column_stack([x, y, z])


def transform_points(X_AB: np.ndarray, points_B: np.ndarray) -> np.ndarray:
    """Points of frame B expressed in A, for a 4x4 X_AB."""
    return points_B @ X_AB[:3, :3].T + X_AB[:3, 3]


def crop_roi(points_W: np.ndarray, config: PreprocessConfig, camera_W: np.ndarray) -> np.ndarray:
    """Keep points inside the map-frame ROI box (if set) and within max_range_m of the camera."""
    keep = np.ones(len(points_W), dtype=bool)
    if config.roi_min_m and config.roi_max_m:
        lo, hi = config.roi_min_m, config.roi_max_m
        for axis in range(3):
            column = points_W[:, axis]
            keep &= (column >= lo[axis]) & (column <= hi[axis])
    if config.max_range_m > 0:
        d = points_W - camera_W
        keep &= np.einsum("ij,ij->i", d, d) <= config.max_range_m**2
    return points_W[keep]


def _o3d_cloud(points: np.ndarray):
    # Open3D on first use (~0.5 s to import): only the processes that build clouds load it.
    import open3d as o3d

    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=float))
    return cloud


def voxel_downsample(points: np.ndarray, voxel_size_m: float) -> np.ndarray:
    """Voxel-grid down-sampling (2.2.1): the centroid of each occupied voxel, in the order the
    voxels are first occupied. The grid is Open3D's ``voxel_down_sample``'s (cells from half a
    voxel below the points' minimum), and so are the centroids; a hash of the cells instead of
    its map is 3-9x faster (0.7 ms against 2.0 at 12 mm and 6.4 at 6 mm on the 13 000 points of a
    2.1 m frame)."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) == 0 or voxel_size_m <= 0:
        return points
    lo = points.min(axis=0) - 0.5 * voxel_size_m
    return _voxel_centroids(np.ascontiguousarray(points), lo, float(voxel_size_m))


@njit(cache=True)
def _voxel_centroids(points, lo, leaf):
    """Kernel of :func:`voxel_downsample`: an open-addressing hash from each point's cell
    (floor((p - lo) / leaf)) to its voxel, summing the points of each voxel in input order."""
    n = points.shape[0]
    cells = np.empty((n, 3), np.int64)
    for i in range(n):
        for a in range(3):
            cells[i, a] = np.int64(np.floor((points[i, a] - lo[a]) / leaf))
    size = 1
    while size < 2 * n:
        size *= 2
    slot_voxel = np.full(size, -1, np.int64)
    first = np.empty(n, np.int64)  # the first point of each voxel (its cell)
    sums = np.zeros((n, 3))
    counts = np.zeros(n, np.int64)
    voxels = 0
    for i in range(n):
        cx, cy, cz = cells[i, 0], cells[i, 1], cells[i, 2]
        h = (cx * 73856093) ^ (cy * 19349663) ^ (cz * 83492791)
        slot = h & (size - 1)
        while True:
            v = slot_voxel[slot]
            if v < 0:
                v = voxels
                voxels += 1
                slot_voxel[slot] = v
                first[v] = i
                break
            j = first[v]
            if cells[j, 0] == cx and cells[j, 1] == cy and cells[j, 2] == cz:
                break
            slot = (slot + 1) & (size - 1)
        for a in range(3):
            sums[v, a] += points[i, a]
        counts[v] += 1
    out = np.empty((voxels, 3))
    for v in range(voxels):
        for a in range(3):
            out[v, a] = sums[v, a] / counts[v]
    return out


def classify_plane(normal: np.ndarray, tolerance_deg: float) -> str:
    """'floor' if the normal is within tolerance of +-z, 'wall' if within tolerance of horizontal,
    else 'other' (the orientation constraint of 5.1)."""
    n = np.asarray(normal, dtype=float) / max(np.linalg.norm(normal), 1e-12)
    tilt = math.degrees(math.acos(min(1.0, abs(n[2]))))  # angle between normal and the z axis
    if tilt <= tolerance_deg:
        return "floor"
    if tilt >= 90.0 - tolerance_deg:
        return "wall"
    return "other"


def _in_plane_extent(points: np.ndarray, normal: np.ndarray, cell_m: float = WALL_CELL_M) -> float:
    """Largest side of the bounding rectangle, within their plane, of the largest connected
    patch of the inliers [m]: ``cell_m`` grid cells they occupy, 8-connected. Stereo noise
    scatters points along the lines of sight, and a plane through the station's face collects
    some from all over the room: their rectangle spanned more than a wall (envelope world at
    1.2 m, the face removed as a wall and the cloud left with the guide only), their patch does
    not."""
    if len(points) == 0:
        return 0.0
    n = normal / np.linalg.norm(normal)
    helper = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    ab = np.column_stack([points @ e1, points @ e2])
    cells = np.floor((ab - ab.min(axis=0)) / cell_m).astype(np.int64)
    grid = np.zeros(cells.max(axis=0) + 1, dtype=bool)
    grid[cells[:, 0], cells[:, 1]] = True
    labels, count = ndimage.label(grid, structure=np.ones((3, 3), dtype=bool))
    if count == 0:
        return 0.0
    sizes = np.bincount(labels.ravel())[1:]
    biggest = np.argwhere(labels == 1 + int(np.argmax(sizes)))
    return float(cell_m * (np.ptp(biggest, axis=0).max() + 1))


def _fit_plane_ransac(
    points: np.ndarray, distance_m: float, iterations: int, rng: np.random.Generator
) -> tuple[np.ndarray, float]:
    """RANSAC plane (2.21)-(2.22), vectorised: every hypothesis scored on one 600-point sample.

    Returns the unit normal and offset d of the best hypothesis (most inliers in the sample).
    """
    sample = points if len(points) <= 600 else points[rng.choice(len(points), 600, False)]
    tri = sample[rng.integers(0, len(sample), size=(iterations, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # (2.21)
    lengths = np.linalg.norm(normals, axis=1)
    ok = lengths > 1e-9
    normals, tri = normals[ok] / lengths[ok, None], tri[ok]
    if len(normals) == 0:
        return np.array([0.0, 0.0, 1.0]), 0.0
    d = -np.einsum("ij,ij->i", normals, tri[:, 0])
    scores = (np.abs(sample @ normals.T + d) < distance_m).sum(axis=0)  # (2.22)
    best = int(np.argmax(scores))
    return normals[best], float(d[best])


def _refine_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane through points (normal = smallest principal axis)."""
    centre = points.mean(axis=0)
    _, _, Vt = np.linalg.svd(points - centre, full_matrices=False)
    normal = Vt[2]
    return normal, float(-normal @ centre)


def remove_planes(
    points: np.ndarray,
    config: PreprocessConfig,
    seed: int = 0,
    camera_W: np.ndarray | None = None,
    camera_axis_W: np.ndarray | None = None,
):
    """RANSAC plane removal with the orientation constraint (2.19)-(2.22); returns
    (remaining points, [(kind, normal, d), ...]). Hypotheses are scored on a sample of at most
    600 points, inliers then taken from all of them and the plane refined by least squares.

    A plane that is not removed (another orientation, or a wall-like plane too small for a wall:
    a station face) keeps its points but is set aside, out of the search for the next plane, so
    the walls behind it are still found: the search stopped at the first such plane before, and
    a side wall in view stayed in the cloud when the station's face came first. At most
    ``max_planes`` planes are removed, in at most twice as many searches. ``camera_W``: the
    camera's position, for a wall's inlier band and clearance, which grow with the depth noise at
    the wall's and at each point's range (:func:`_inlier_band`, :func:`_clear_of_plane`);
    ``camera_axis_W``: its optical axis (the noise model's depth is along it)."""
    camera = None if camera_W is None else (camera_W, camera_axis_W)
    rng = np.random.default_rng(seed)
    removed = []
    rest, kept_aside = points, points[:0]
    for _ in range(2 * config.max_planes):
        if len(removed) >= config.max_planes or len(rest) < max(config.plane_min_points, 3):
            break
        normal, d = _fit_plane_ransac(
            rest, config.plane_distance_m, config.plane_ransac_iterations, rng
        )
        kind = classify_plane(normal, config.plane_angle_tolerance_deg)
        distance = np.abs(rest @ normal + d)
        band = _inlier_band(rest[distance < config.plane_distance_m], kind, config, camera)
        inliers = distance < band
        if inliers.sum() < config.plane_min_points:
            break
        normal, d = _refine_plane(rest[inliers])
        kind = classify_plane(normal, config.plane_angle_tolerance_deg)
        inliers = np.abs(rest @ normal + d) < band
        if kind == "other" or (
            kind == "wall" and _in_plane_extent(rest[inliers], normal) < MIN_WALL_EXTENT_M
        ):
            kept_aside = np.concatenate([kept_aside, rest[inliers]])
            rest = rest[~inliers]
            continue
        if kind == "floor" and normal[2] < 0:
            normal, d = -normal, -d
        rest = rest[~inliers & _clear_of_plane(rest, normal, d, kind, config, camera)]
        kept_aside = kept_aside[_clear_of_plane(kept_aside, normal, d, kind, config, camera)]
        removed.append((kind, normal, d))
    return np.concatenate([rest, kept_aside]), removed


def _noise_band(points, sigmas: float, config: PreprocessConfig, camera):
    """``sigmas`` times the depth noise predicted along each point's ray from ``camera``
    ((position, optical axis or None) in the map frame) [m]; 0 without a camera or a noise
    model. The stereo model's noise is in the optical depth z, sigma_z = depth_sigma_at_1m_m
    z^2 (``sim/stereo_depth``), and moves a point along its ray, by sigma_z r / z; without an
    axis z is taken as the range r."""
    sigma_1m = config.depth_sigma_at_1m_m or 0.0
    if camera is None or sigma_1m <= 0 or sigmas <= 0:
        return 0.0
    position, axis = camera
    rays = points - np.asarray(position, dtype=float)
    r = np.linalg.norm(rays, axis=1)
    z = r if axis is None else np.maximum(rays @ np.asarray(axis, dtype=float), 0.0)
    return sigmas * sigma_1m * z * r


def _inlier_band(near_points, kind: str, config: PreprocessConfig, camera=None) -> float:
    """Distance from a plane within which a point is its inlier [m]: ``plane_distance_m``; for a
    wall, or ``wall_clearance_sigmas`` times the depth noise at the median range of its points
    within ``plane_distance_m`` (``near_points``) when that is more. Stereo depth scatters a wall
    3.9 m out by 7 cm, and the fixed 1.2 cm band held 171 of its 875 points (envelope seed 7):
    fewer than ``plane_min_points``, and too sparse to form a wall-sized patch, so the wall stayed
    and its noise was registered as the station. The plane's range, not each point's: with each
    point's own, a station face 1.2 m out took in a strip of the side wall 3 m behind it (its
    wider band), which made the face a wall."""
    if kind != "wall" or len(near_points) == 0:
        return config.plane_distance_m
    noise = _noise_band(near_points, config.wall_clearance_sigmas, config, camera)
    return float(max(config.plane_distance_m, np.median(noise)))


def _clear_of_plane(
    points, normal, d, kind: str, config: PreprocessConfig, camera=None
) -> np.ndarray:
    """Points that stay after a plane's removal: those more than the floor clearance above a
    floor (or below it go too), more than the wall clearance from a wall (posters, skirting,
    noise): ``wall_clearance_m``, or ``wall_clearance_sigmas`` times the depth noise predicted
    along the point's ray from ``camera`` when that is more."""
    signed = points @ normal + d
    if kind == "floor":
        return signed > config.floor_clearance_m
    noise = _noise_band(points, config.wall_clearance_sigmas, config, camera)
    return np.abs(signed) > np.maximum(config.wall_clearance_m, noise)


def remove_statistical_outliers(points: np.ndarray, config: PreprocessConfig) -> np.ndarray:
    """Open3D's statistical outlier removal (``outlier_neighbours``, ``outlier_std_ratio``)."""
    if len(points) < max(config.outlier_neighbours + 1, 3):
        return points
    cloud = _o3d_cloud(points)
    _, keep = cloud.remove_statistical_outlier(
        nb_neighbors=config.outlier_neighbours, std_ratio=config.outlier_std_ratio
    )
    return points[np.asarray(keep, dtype=np.int64)]


def select_station(points: np.ndarray, config: PreprocessConfig) -> np.ndarray:
    """The station's cluster (:func:`station_cluster`; all points when clustering is off)."""
    if config.cluster_eps_m > 0 and len(points) >= 3:
        points = station_cluster(points, config)
    return points


def station_cluster(points: np.ndarray, config: PreprocessConfig) -> np.ndarray:
    """The station among the DBSCAN clusters: the largest one of station size (at most
    ``station_max_height_m`` tall and ``station_max_width_m`` across horizontally), with the
    clusters whose centroid lies within ``cluster_merge_radius_m`` of it (parts of the station
    the view separates: the guide's cap, back posts seen through the frame). Wall remnants and
    other long structures fail the size test. Empty when no cluster qualifies."""
    labels = np.asarray(_o3d_cloud(points).cluster_dbscan(eps=config.cluster_eps_m, min_points=4))
    if labels.size == 0 or labels.max() < 0:
        return points[:0]
    count = np.bincount(labels[labels >= 0])
    centroids = np.array([points[labels == k].mean(axis=0) for k in range(len(count))])
    candidates = []
    for k in np.argsort(-count):
        cluster = points[labels == k]
        extent = cluster.max(axis=0) - cluster.min(axis=0)
        if (
            extent[2] <= config.station_max_height_m
            and np.hypot(extent[0], extent[1]) <= config.station_max_width_m
        ):
            candidates.append(k)
            break
    if not candidates:
        return points[:0]
    near = np.linalg.norm(centroids - centroids[candidates[0]], axis=1)
    merged = points[np.isin(labels, np.flatnonzero(near <= config.cluster_merge_radius_m))]
    return merged


def preprocess_points(
    points_W: np.ndarray,
    camera_position_W: np.ndarray,
    config: PreprocessConfig | None = None,
    timestamp_s: float = 0.0,
    seed: int = 0,
    camera_axis_W: np.ndarray | None = None,
) -> StationCloud:
    """Steps 2-5 on points already in the map frame (``camera_axis_W``: the optical axis, for
    the depth noise of :func:`remove_planes`)."""
    config = config or PreprocessConfig()
    camera_position_W = np.asarray(camera_position_W, dtype=float).reshape(3)
    points_W = np.asarray(points_W, dtype=float).reshape(-1, 3)
    points_W = points_W[np.all(np.isfinite(points_W), axis=1)]
    out = StationCloud(
        timestamp_s=timestamp_s, raw_points=len(points_W), camera_position_W=camera_position_W
    )
    if len(points_W) == 0:
        out.reason = "no depth returns"
        return out
    pts = crop_roi(points_W, config, camera_position_W)
    pts = voxel_downsample(pts, config.voxel_size_m)
    out.voxel_points = len(pts)
    pts, out.planes = remove_planes(pts, config, seed, camera_position_W, camera_axis_W)
    pts = remove_statistical_outliers(pts, config)
    out.obstacle_points_W = pts[pts[:, 2] >= config.obstacle_min_height_m]
    pts = select_station(pts, config)
    if len(pts) < config.min_points:
        out.reason = f"only {len(pts)} points left (< {config.min_points})"
        return out
    out.points_W = pts
    out.tracking_points_W = pts
    out.valid = True
    return out


def tracking_cloud(
    depth: np.ndarray,
    K: np.ndarray,
    X_WO: np.ndarray,
    station_W: np.ndarray,
    config: PreprocessConfig,
) -> np.ndarray:
    """Step 6: every pixel of the station's image rectangle, near the station cloud, fine voxels.

    "Near" is an occupancy grid of the station cloud (cells of 1.5 voxels, dilated by one cell),
    which keeps the floor and background inside the rectangle out."""
    X_OW = np.linalg.inv(X_WO)
    p_O = transform_points(X_OW, station_W)
    p_O = p_O[p_O[:, 2] > 1e-3]
    if len(p_O) == 0:
        return station_W
    u = K[0, 0] * p_O[:, 0] / p_O[:, 2] + K[0, 2]
    v = K[1, 1] * p_O[:, 1] / p_O[:, 2] + K[1, 2]
    m = config.tracking_margin_px
    window = (
        int(u.min()) - m,
        int(v.min()) - m,
        int(np.ceil(u.max())) + m + 1,
        int(np.ceil(v.max())) + m + 1,
    )
    stride = tracking_stride(float(p_O[:, 2].min()), K, config)
    points = transform_points(
        X_WO, depth_to_points_O(depth, K, stride, config.depth_min_m, config.depth_max_m, window)
    )
    if len(points) == 0:
        return station_W
    cell = 1.5 * config.voxel_size_m
    lo = station_W.min(axis=0) - 2 * cell
    shape = np.floor((station_W.max(axis=0) + 2 * cell - lo) / cell).astype(int) + 1
    occupied = np.zeros(shape, dtype=bool)
    idx = np.floor((station_W - lo) / cell).astype(int)
    occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    near = _dilate(occupied)
    idx = np.floor((points - lo) / cell).astype(int)
    inside = np.all((idx >= 0) & (idx < shape), axis=1)
    points, idx = points[inside], idx[inside]
    points = points[near[idx[:, 0], idx[:, 1], idx[:, 2]]]
    return voxel_downsample(points, config.tracking_voxel_size_m)


def tracking_stride(z_near_m: float, K: np.ndarray, config: PreprocessConfig) -> int:
    """Pixel stride of the tracking pass: as coarse as still puts
    ``tracking_samples_per_voxel`` pixels along a voxel edge at the station's nearest depth
    (1 at 2 m, where a pixel spans 4 mm; 3 at 0.5 m, where it spans 1 mm and the depth noise is
    16x smaller: the same voxels from 9x fewer pixels)."""
    if config.tracking_samples_per_voxel <= 0 or config.tracking_voxel_size_m <= 0:
        return 1
    footprint_m = max(z_near_m, 1e-3) / K[0, 0]
    spacing = config.tracking_voxel_size_m / config.tracking_samples_per_voxel
    return max(1, int(spacing / footprint_m))


def _dilate(grid: np.ndarray) -> np.ndarray:
    """Binary dilation by one cell in each axis direction, diagonals included (3x3x3)."""
    out = grid.copy()
    for axis in range(3):
        shifted = out.copy()
        index = [slice(None)] * 3
        index_src = [slice(None)] * 3
        index[axis], index_src[axis] = slice(1, None), slice(None, -1)
        shifted[tuple(index)] |= out[tuple(index_src)]
        index[axis], index_src[axis] = slice(None, -1), slice(1, None)
        shifted[tuple(index)] |= out[tuple(index_src)]
        out = shifted
    return out


def preprocess_depth(
    depth: np.ndarray,
    K: np.ndarray,
    X_WO: np.ndarray,
    config: PreprocessConfig | None = None,
    timestamp_s: float = 0.0,
    seed: int = 0,
) -> StationCloud:
    """The whole pipeline: depth image [m] + intrinsics K + camera pose X_WO (4x4 or
    RigidTransform) -> :class:`StationCloud` in the map frame."""
    config = config or PreprocessConfig()
    X_WO = X_WO.GetAsMatrix4() if hasattr(X_WO, "GetAsMatrix4") else np.asarray(X_WO, float)
    K = np.asarray(K, dtype=float)
    try:
        points_O = depth_to_points_O(
            depth, K, config.pixel_stride, config.depth_min_m, config.depth_max_m
        )
    except (ValueError, IndexError, TypeError) as error:
        return StationCloud(
            timestamp_s=timestamp_s,
            reason=f"bad depth image: {error}",
            camera_position_W=X_WO[:3, 3].copy(),
            X_WO=X_WO,
        )
    cloud = preprocess_points(
        transform_points(X_WO, points_O), X_WO[:3, 3], config, timestamp_s, seed, X_WO[:3, 2]
    )
    cloud.X_WO = X_WO
    shape = np.shape(depth)
    if len(shape) >= 2:
        cloud.sampling = CloudSampling(K, int(shape[1]), int(shape[0]), config)
    if cloud.valid:
        if config.tracking_voxel_size_m > 0:
            cloud.tracking_points_W = tracking_cloud(depth, K, X_WO, cloud.points_W, config)
        else:
            cloud.tracking_points_W = cloud.points_W
    return cloud
