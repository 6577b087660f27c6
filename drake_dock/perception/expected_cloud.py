"""The cloud the station would give the preprocessor at a registered pose.

A registration can fit well and span the model while its cloud is not the station: a sparse
cluster of stereo noise off a side wall at 3 m (envelope seed 35: 60 points, fitness 0.88, extent
passed) fits the model in a pose where the real station would have given 105-195 points. The
count of points the station gives at a pose is a test such a cloud fails
(``VerificationConfig.min_point_fraction``, ``pose_verification.check_fit``).

The count: the station's surfaces (its boxes and the guide's funnel, the geometry of
``models/station.sdf``) ray-cast with Open3D at the pixels the preprocessor reads (every
``pixel_stride``-th pixel of the image, thesis 2.4), the hits kept as the preprocessor keeps its
returns (depth range, range around the camera, ROI box, above the floor clearance) and
voxel-down-sampled at its leaf size (2.2.1): the cloud a noiseless camera would give.
"""

from __future__ import annotations

import functools

import numpy as np

from drake_dock.perception.preprocess import (
    CloudSampling,
    crop_roi,
    transform_points,
    voxel_downsample,
)
from drake_dock.station import geometry as sg
from drake_dock.util.paths import MODELS_DIR


@functools.lru_cache(maxsize=1)
def station_scene():
    """(Open3D ray-casting scene of the station's surfaces in its frame S, the corners (8, 3) of
    their bounding box), built once per process."""
    # Open3D on first use (~0.5 s to import): only the processes that check registrations.
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh()
    for box in sg.STATION_BOXES:
        size = np.asarray(box.size, dtype=float)
        part = o3d.geometry.TriangleMesh.create_box(*size)
        mesh += part.translate(np.asarray(box.centre, dtype=float) - size / 2)
    guide = o3d.io.read_triangle_mesh(str(MODELS_DIR / "meshes" / "station_guide.obj"))
    mesh += guide.translate([0.0, 0.0, sg.GUIDE_HEIGHT_M])  # its pose in station.sdf
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    corners = np.asarray(mesh.get_axis_aligned_bounding_box().get_box_points())
    return scene, corners


def expected_station_cloud(
    X_WS: np.ndarray, X_WO: np.ndarray, sampling: CloudSampling
) -> np.ndarray:
    """(N, 3) map-frame points a noiseless camera at X_WO gives of the station at X_WS after
    the preprocessor's sampling, cropping and voxel grid (steps 1-3 of ``preprocess``)."""
    # Open3D on first use, as in station_scene.
    import open3d as o3d

    config = sampling.preprocess
    scene, corners_S = station_scene()
    X_OS = np.linalg.inv(np.asarray(X_WO, dtype=float)) @ np.asarray(X_WS, dtype=float)
    corners_O = transform_points(X_OS, corners_S)
    if corners_O[:, 2].max() <= max(config.depth_min_m, 1e-3):
        return np.zeros((0, 3))
    K = np.asarray(sampling.K, dtype=float)
    stride = max(1, int(config.pixel_stride))
    window = _image_window(corners_O, K, sampling.width, sampling.height)
    if window is None:
        return np.zeros((0, 3))
    u0, v0, u1, v1 = window
    # The pixels depth_to_points_O reads: multiples of the stride from the image's corner.
    us = np.arange(-(-u0 // stride) * stride, u1, stride)
    vs = np.arange(-(-v0 // stride) * stride, v1, stride)
    if len(us) == 0 or len(vs) == 0:
        return np.zeros((0, 3))
    v, u = np.meshgrid(vs, us, indexing="ij")
    rays_O = np.column_stack(
        [(u.ravel() - K[0, 2]) / K[0, 0], (v.ravel() - K[1, 2]) / K[1, 1], np.ones(u.size)]
    )
    X_SO = np.linalg.inv(X_OS)
    directions_S = rays_O @ X_SO[:3, :3].T
    origins_S = np.broadcast_to(X_SO[:3, 3], directions_S.shape)
    rays = o3d.core.Tensor(np.hstack([origins_S, directions_S]).astype(np.float32))
    depth = scene.cast_rays(rays)["t_hit"].numpy().astype(float)  # z_O: the rays have z = 1
    keep = np.isfinite(depth) & (depth > max(config.depth_min_m, 0.0))
    keep &= depth <= config.depth_max_m
    hits_S = origins_S[keep] + depth[keep, None] * directions_S[keep]
    hits_S = hits_S[hits_S[:, 2] > config.floor_clearance_m]  # the floor's removal takes the rest
    hits_W = transform_points(np.asarray(X_WS, dtype=float), hits_S)
    hits_W = crop_roi(hits_W, config, np.asarray(X_WO, dtype=float)[:3, 3])
    return voxel_downsample(hits_W, config.voxel_size_m)


def _image_window(corners_O: np.ndarray, K: np.ndarray, width: int, height: int):
    """Pixel rectangle (u0, v0, u1, v1) holding the projection of the station's bounding box,
    clipped to the image; the whole image when a corner is behind the camera; None when the
    box projects outside the image."""
    if np.any(corners_O[:, 2] <= 1e-3):
        return 0, 0, int(width), int(height)
    u = K[0, 0] * corners_O[:, 0] / corners_O[:, 2] + K[0, 2]
    v = K[1, 1] * corners_O[:, 1] / corners_O[:, 2] + K[1, 2]
    u0, v0 = max(0, int(np.floor(u.min()))), max(0, int(np.floor(v.min())))
    u1, v1 = min(int(width), int(np.ceil(u.max())) + 1), min(int(height), int(np.ceil(v.max())) + 1)
    if u1 <= u0 or v1 <= v0:
        return None
    return u0, v0, u1, v1
