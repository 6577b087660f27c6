"""Blob fiducial detection (thesis 6.2.2) and correspondence with the station's fiducial layout.

Pipeline, plain functions (numpy/OpenCV in, numpy out):

1. :func:`detect_blob_candidates`: threshold the HSV value channel at a fraction of a bright
   percentile (so it follows the lighting), trace contours with their holes, keep dark, grey,
   elliptical blobs that carry a light centre (the NASA-CNF style fiducial: dark disk, light
   centre), and give each a sub-pixel centre from the grey-level centroids of the filled disk
   and of its light centre (``BlobDetectorConfig.centre_estimate``; by default the light
   centre's, whose outline is always its own: immune to the disk merging with dark pixels
   beyond the panel edge, and to blur; 0.1 px RMS on flat synthetic disks).
2. :func:`match_fiducials`: put the candidates in the fixed order of ``s_star`` using the
   asymmetric layout (``sg.FIDUCIAL_CENTRES_YZ_M``). Each injective assignment of
   4 (else 3) candidates to the 4 model fiducials, among those running left to right in the
   order of the fiducials along the face (as an upright camera must see them), is scored by the
   reprojection error of the best upright-camera pose (camera at the known height, yawing about
   the vertical: a linear solve, then Gauss-Newton), with the blobs' sizes checked against the
   fitted depths. The best is accepted only if it fits and no conflicting assignment comes
   close: a wrong ordering is worse than a missing feature. A station pose estimate, when
   given, gates the result (and takes over when fewer than three blobs are seen).
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from drake_dock.config.features import BlobDetectorConfig
from drake_dock.perception.upright_fit import (  # noqa: F401 - re-exported
    _project_upright,
    camera_height_m,
    fit_upright_camera,
    fit_upright_camera_reference,
)
from drake_dock.station import geometry as sg

N_FIDUCIALS = 4
CENTRE_ESTIMATES = ("light", "mean", "disk", "extrapolated")
CENTRE_AREA_RATIO = (sg.FIDUCIAL_CENTRE_RADIUS_M / sg.FIDUCIAL_RADIUS_M) ** 2


@dataclass
class BlobCandidate:
    """A dark elliptical blob with a light centre, found in the colour image."""

    # Sub-pixel centre estimate (u, v) [px] (bias-corrected projected disk centre).
    centre_px: np.ndarray
    # Semi-major and semi-minor axes of the blob's moment ellipse [px].
    major_px: float
    minor_px: float
    # Area of the blob's outer contour [px^2].
    area_px: float
    # Whether a light centre (hole in the dark mask) was found.
    has_centre: bool
    # Contrast between surround and ink [levels of 255].
    contrast: float


@dataclass
class FiducialMatch:
    """The four fiducials in the order of s_star; missing ones are NaN with valid False."""

    # (4, 2) pixels (u, v); NaN where not valid.
    s_px: np.ndarray = field(default_factory=lambda: np.full((N_FIDUCIALS, 2), np.nan))
    # (4,) bool.
    valid: np.ndarray = field(default_factory=lambda: np.zeros(N_FIDUCIALS, dtype=bool))
    # (4,) candidate index of each fiducial, -1 if missing.
    candidate_index: np.ndarray = field(default_factory=lambda: np.full(N_FIDUCIALS, -1, dtype=int))
    # (4,) depths of all four fiducials predicted by the layout fit [m] (NaN without a fit).
    Z_fit: np.ndarray = field(default_factory=lambda: np.full(N_FIDUCIALS, np.nan))
    # (4, 2) pixels of all four fiducials predicted by the layout fit (NaN without a fit).
    s_fit_px: np.ndarray = field(default_factory=lambda: np.full((N_FIDUCIALS, 2), np.nan))
    # RMS reprojection error of the accepted layout fit [px] (NaN without a fit).
    residual_px: float = float("nan")
    # How the order was decided: "layout", "prediction" or "none".
    method: str = "none"


# --------------------------------------------------------------------------------------------
# 1. Candidates


def value_channel(rgb: np.ndarray) -> np.ndarray:
    """HSV value V = max(R, G, B) of an (H, W, 3|4) uint8 RGB(A) image."""
    channels = cv2.split(rgb)
    return cv2.max(cv2.max(channels[0], channels[1]), channels[2])


def chroma(rgb: np.ndarray) -> np.ndarray:
    """Chroma max(R, G, B) - min(R, G, B) [levels] of a (small) uint8 RGB(A) image."""
    rgb = rgb[..., :3].astype(np.int16)
    return rgb.max(axis=-1) - rgb.min(axis=-1)


def dark_threshold(value: np.ndarray, config: BlobDetectorConfig) -> float:
    """Threshold [levels]: dark_fraction of the bright_percentile of the value channel."""
    sample = value[::4, ::4].reshape(-1)
    k = int(np.clip(config.bright_percentile / 100.0 * (sample.size - 1), 0, sample.size - 1))
    bright = float(np.partition(sample, k)[k])
    return config.dark_fraction * bright


def _ellipse_axes(m: dict) -> tuple[float, float, np.ndarray]:
    """Semi-axes (major, minor) [px] and centroid of a region from its OpenCV moments."""
    area = m["m00"]
    c = np.array([m["m10"] / area, m["m01"] / area])
    cov = np.array([[m["mu20"], m["mu11"]], [m["mu11"], m["mu02"]]]) / area
    mean = 0.5 * (cov[0, 0] + cov[1, 1])
    spread = np.hypot(0.5 * (cov[0, 0] - cov[1, 1]), cov[0, 1])
    # Uniform ellipse: the variance along a semi-axis a is a^2 / 4.
    return 2.0 * np.sqrt(mean + spread), 2.0 * np.sqrt(max(mean - spread, 0.0)), c


def ellipse_deviation(contour: np.ndarray, moments: dict) -> float:
    """RMS of (Mahalanobis radius - 1) of the contour's vertices about its moment ellipse: 0 for
    an ellipse, 0.22 for a square (whose area and moments match an ellipse's closely)."""
    area = moments["m00"]
    a, b, c = moments["mu20"] / area, moments["mu11"] / area, moments["mu02"] / area
    det = a * c - b * b
    if det <= 0:
        return np.inf
    d = contour.reshape(-1, 2) - (moments["m10"] / area, moments["m01"] / area)
    dx, dy = d[:, 0], d[:, 1]
    q = (c * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det
    r = 0.5 * np.sqrt(np.maximum(q, 0.0))
    return float(np.sqrt(np.mean((r - 1.0) ** 2)))


def detect_blob_candidates(
    rgb: np.ndarray, config: BlobDetectorConfig | None = None
) -> list[BlobCandidate]:
    """Dark grey elliptical blobs with a light centre in an (H, W, 3|4) uint8 RGB(A) image.

    Candidates are returned best-shaped first (at most ``config.max_candidates``).
    """
    config = config or BlobDetectorConfig()
    if config.centre_estimate not in CENTRE_ESTIMATES:
        raise ValueError(
            f"centre_estimate must be one of {CENTRE_ESTIMATES}, got {config.centre_estimate!r}"
        )
    rgb = np.ascontiguousarray(rgb)
    value = value_channel(rgb)
    threshold = dark_threshold(value, config)
    # 1 where value < threshold (THRESH_BINARY_INV keeps src <= thresh; values are integers).
    _, mask = cv2.threshold(value, np.ceil(threshold) - 1.0, 1, cv2.THRESH_BINARY_INV)
    contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is None:
        return []
    scored: list[tuple[float, BlobCandidate]] = []
    _scan_contours(contours, hierarchy[0], mask, value, rgb, config, scored, retry=True)
    scored.sort(key=lambda item: item[0])
    return [c for _, c in scored[: config.max_candidates]]


def _scan_contours(contours, hierarchy, mask, value, rgb, config, scored, retry):
    """Test each outer contour; a large one that fails the shape test (a fiducial touching a
    dark line or edge) is opened morphologically in its box and scanned once more."""
    min_area = np.pi * config.min_radius_px**2 * config.min_axis_ratio * 0.5
    max_area = np.pi * config.max_radius_px**2
    height, width = value.shape
    for i, contour in enumerate(contours):
        if hierarchy[i][3] != -1:
            continue  # a hole, handled with its parent
        area = cv2.contourArea(contour)
        if area < min_area:
            continue
        moments = cv2.moments(contour)
        if moments["m00"] <= 0:
            continue
        major, minor, _ = _ellipse_axes(moments)
        fill = moments["m00"] / (np.pi * major * minor + 1e-9)
        shaped = (
            area <= max_area
            and config.min_radius_px <= major <= config.max_radius_px
            and minor >= config.min_axis_ratio * major
            and config.min_ellipse_fill <= fill <= config.max_ellipse_fill
            and ellipse_deviation(contour, moments) <= config.max_ellipse_deviation + 0.5 / minor
        )
        if not shaped:
            if retry and hierarchy[i][2] != -1:
                _retry_from_holes(contours, hierarchy, i, mask, value, rgb, config, scored)
            continue
        # Largest hole = the light centre.
        hole = None
        child = hierarchy[i][2]
        while child != -1:
            if hole is None or cv2.contourArea(contours[child]) > cv2.contourArea(hole):
                hole = contours[child]
            child = hierarchy[child][0]
        candidate = _refine_candidate(
            moments,
            contour,
            hole,
            value,
            rgb,
            major,
            minor,
            area,
            (height, width),
            config,
            merged=not retry,
        )
        if candidate is not None:
            scored.append((abs(fill - 1.0), candidate))


def _retry_from_holes(contours, hierarchy, index, mask, value, rgb, config, scored):
    """A fiducial whose ink touches other dark pixels (background beyond the panel edge, a bar)
    merges into their contour; its light centre is still a hole of it. Rebuild the disk from
    the hole's ellipse scaled by the model's radius ratio and test that region instead."""
    ratio = sg.FIDUCIAL_RADIUS_M / sg.FIDUCIAL_CENTRE_RADIUS_M
    height, width = mask.shape
    child = hierarchy[index][2]
    while child != -1:
        hole = contours[child]
        child = hierarchy[child][0]
        area = cv2.contourArea(hole)
        if area < np.pi * 1.5**2:
            continue
        moments = cv2.moments(hole)
        major, minor, c = _ellipse_axes(moments)
        if minor < config.min_axis_ratio * major or major * ratio > config.max_radius_px:
            continue
        reach = int(np.ceil(major * ratio * 1.3)) + 2
        x0, y0 = max(int(c[0]) - reach, 0), max(int(c[1]) - reach, 0)
        x1, y1 = min(int(c[0]) + reach + 1, width), min(int(c[1]) + reach + 1, height)
        vv, uu = np.mgrid[y0:y1, x0:x1]
        d = np.stack([uu - c[0], vv - c[1]], axis=-1)
        cov = np.array([[moments["mu20"], moments["mu11"]], [moments["mu11"], moments["mu02"]]])
        cov_inv = np.linalg.inv(cov / moments["m00"] + 1e-9 * np.eye(2))
        inside = np.einsum("...i,ij,...j->...", d, cov_inv, d) <= 4.0 * (ratio * 1.05) ** 2 + 1.0
        region = np.zeros((y1 - y0 + 2, x1 - x0 + 2), np.uint8)
        region[1:-1, 1:-1] = inside & (mask[y0:y1, x0:x1] > 0)
        sub, sub_h = cv2.findContours(
            region, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE, offset=(x0 - 1, y0 - 1)
        )
        if sub_h is not None:
            _scan_contours(sub, sub_h[0], mask, value, rgb, config, scored, retry=False)


def centre_area_ratio_bounds(major_px: float, config: BlobDetectorConfig) -> tuple[float, float]:
    """Accepted (centre contour area) / (disk contour area) for a disk of semi-major axis
    ``major_px``. OpenCV's contours run through boundary pixel centres, so a hole's contour area
    grows by about half a pixel of radius and the disk's shrinks by as much; blur adds more."""
    k = np.sqrt(CENTRE_AREA_RATIO)
    slack = config.centre_radius_slack_px
    hi = ((k * major_px + slack) / max(major_px - 0.5 * slack, 1e-6)) ** 2
    lo = (max(k * major_px - slack, 0.0) / (major_px + 0.5 * slack)) ** 2
    margin = config.centre_area_ratio_margin
    return max(lo - margin, 0.0), hi + margin


def _centroid(weight: np.ndarray, x0: int, y0: int) -> np.ndarray | None:
    """Weighted centroid of a float32 ROI at (x0, y0), in Drake's pixel coordinates (the centre
    of pixel (i, j) is at (i + 0.5, j + 0.5))."""
    m = cv2.moments(weight)
    if m["m00"] <= 1e-9:
        return None
    return np.array([m["m10"] / m["m00"] + x0 + 0.5, m["m01"] / m["m00"] + y0 + 0.5])


def _combine_centroids(c_disk, c_light, merged: bool, how: str) -> np.ndarray:
    """The feature point from the centroids of the filled disk and of its light centre.

    ``extrapolated``: the centroid of a projected disk is off the projected centre by an amount
    that grows with radius^2 (perspective), so extrapolate the two radii to zero. ``mean``: their
    average. ``disk`` / ``light``: one of them. A merged disk's outline is not its own: then only
    the light centre is used."""
    if merged or how == "light":
        return c_light
    if how == "disk":
        return c_disk
    if how == "mean":
        return 0.5 * (c_disk + c_light)
    k = CENTRE_AREA_RATIO
    return (c_light - k * c_disk) / (1.0 - k)


def _refine_candidate(
    om, contour, hole, value, rgb, major, minor, area, shape, config, merged=False
):
    """Colour/contrast/centre checks and the sub-pixel centre; None if rejected.

    ``merged``: the disk was cut out of a larger dark region, so its outline is not its own and
    only the light centre's centroid is used."""
    height, width = shape
    pad = 3
    x, y, w, h = cv2.boundingRect(contour)
    x0, y0 = max(x - pad, 0), max(y - pad, 0)
    x1, y1 = min(x + w + pad, width), min(y + h + pad, height)
    offset = (-x0, -y0)
    roi_v = value[y0:y1, x0:x1].astype(np.float32)
    disk = np.zeros(roi_v.shape, np.uint8)
    cv2.drawContours(disk, [contour], -1, 1, thickness=cv2.FILLED, offset=offset)
    centre = np.zeros_like(disk)
    has_centre = False
    centre_area = 0.0
    if hole is not None:
        centre_area = cv2.contourArea(hole)
        ratio = centre_area / max(area, 1e-9)
        hm = cv2.moments(hole)
        lo, hi = centre_area_ratio_bounds(major, config)
        if hm["m00"] > 0 and lo <= ratio <= hi:
            c_outer = np.array([om["m10"], om["m01"]]) / om["m00"]
            c_hole = np.array([hm["m10"], hm["m01"]]) / hm["m00"]
            has_centre = np.linalg.norm(c_hole - c_outer) <= config.max_centre_offset * major
        cv2.drawContours(centre, [hole], -1, 1, thickness=cv2.FILLED, offset=offset)
    if not has_centre and major > config.max_radius_for_blurred_centre_px:
        return None
    ink = cv2.subtract(disk, centre)
    if cv2.countNonZero(ink) == 0:
        return None
    kernel = np.ones((3, 3), np.uint8)
    grown = cv2.dilate(disk, kernel, iterations=1)
    surround = cv2.subtract(cv2.dilate(grown, kernel, iterations=2), grown)
    surround_values = value[y0:y1, x0:x1][surround > 0]
    if surround_values.size < 4:
        return None
    level_ink = cv2.mean(value[y0:y1, x0:x1], mask=ink)[0]
    level_bright = float(np.median(surround_values))
    contrast = level_bright - level_ink
    if contrast < config.min_contrast:
        return None
    channels = cv2.split(rgb[y0:y1, x0:x1])
    chroma_roi = cv2.subtract(
        cv2.max(cv2.max(channels[0], channels[1]), channels[2]),
        cv2.min(cv2.min(channels[0], channels[1]), channels[2]),
    )
    if cv2.mean(chroma_roi, mask=ink)[0] > config.max_chroma:
        return None
    if not has_centre and major >= config.min_radius_for_centre_px:
        # A small blob whose light centre blurred below the threshold: its middle must still be
        # clearly lighter than its ink.
        cu, cv_ = om["m10"] / om["m00"] - x0, om["m01"] / om["m00"] - y0
        middle = cv2.getRectSubPix(roi_v, (3, 3), (float(cu), float(cv_)))
        if float(middle.max()) - level_ink < config.min_blurred_centre_contrast * contrast:
            return None
    if has_centre:
        # Size from the light centre, whose outline is always its own (the disk's may merge with
        # dark pixels around it); its contour runs about half a pixel outside the light pixels.
        hole_major, hole_minor, _ = _ellipse_axes(hm)
        ratio = sg.FIDUCIAL_RADIUS_M / sg.FIDUCIAL_CENTRE_RADIUS_M
        if hole_major >= 4.0:
            from_centre = ratio * (hole_major - 0.5)
            merged = merged or major > 1.25 * from_centre + 1.0
            major, minor = from_centre, ratio * max(hole_minor - 0.5, 0.5)
    # Grey-level centroids: darkness in [0, 1] over the grown disk (the centre counted as disk).
    darkness = np.clip((level_bright - roi_v) * np.float32(1.0 / max(contrast, 1e-6)), 0.0, 1.0)
    disk_weight = np.where(centre > 0, np.float32(1.0), darkness) * grown
    centre_px = _centroid(disk_weight.astype(np.float32), x0, y0)
    if centre_px is None:
        return None
    if has_centre and np.sqrt(centre_area / np.pi) >= config.min_centre_radius_for_refinement_px:
        c_light = _centroid(((1.0 - darkness) * centre).astype(np.float32), x0, y0)
        if c_light is not None:
            centre_px = _combine_centroids(centre_px, c_light, merged, config.centre_estimate)
    return BlobCandidate(
        centre_px=centre_px,
        major_px=float(major),
        minor_px=float(minor),
        area_px=float(area),
        has_centre=bool(has_centre),
        contrast=contrast,
    )


# --------------------------------------------------------------------------------------------
# 2. Correspondence


@functools.lru_cache(maxsize=32)
def _assignments(n_candidates: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """All injective assignments of k of n candidates to k of the 4 fiducials: (rows, k) each."""
    cand, fid = [], []
    for subset in itertools.combinations(range(n_candidates), k):
        for perm in itertools.permutations(range(N_FIDUCIALS), k):
            cand.append(subset)
            fid.append(perm)
    return np.array(cand, dtype=int).reshape(-1, k), np.array(fid, dtype=int).reshape(-1, k)


def _left_to_right(u: np.ndarray, cand: np.ndarray, y_S: np.ndarray, fid: np.ndarray):
    """Rows whose candidates run left to right (u) in the order of their fiducials' y in S.

    For an upright camera in front of the face, u = fx X/Z + cx is monotonic in y_S along the
    face (the vertical does not enter), so no other assignment can fit the upright model; this
    only skips fits that would fail."""
    uc, yf = u[cand], y_S[fid]
    keep = np.ones(len(cand), dtype=bool)
    for i, j in itertools.combinations(range(cand.shape[1]), 2):
        keep &= (uc[:, i] - uc[:, j]) * (yf[:, i] - yf[:, j]) > 0
    return keep


def _conflicts(cand_a, fid_a, cand_rows, fid_rows) -> np.ndarray:
    """Rows whose assignment disagrees with (cand_a -> fid_a) on a shared candidate or fiducial."""
    fid_of = np.full(int(cand_rows.max()) + 1, -2)
    fid_of[cand_a] = fid_a
    cand_of = np.full(N_FIDUCIALS, -2)
    cand_of[fid_a] = cand_a
    mapped_f = fid_of[cand_rows]
    mapped_c = cand_of[fid_rows]
    bad = ((mapped_f != -2) & (mapped_f != fid_rows)) | ((mapped_c != -2) & (mapped_c != cand_rows))
    return np.any(bad, axis=1)


def match_by_layout(
    candidates: list[BlobCandidate], K: np.ndarray, config: BlobDetectorConfig | None = None
) -> FiducialMatch:
    """Order candidates as the model fiducials from the asymmetric layout alone (no pose prior)."""
    config = config or BlobDetectorConfig()
    K = np.asarray(K, dtype=float)
    fx, fy = K[0, 0], K[1, 1]
    m = len(candidates)
    result = FiducialMatch()
    if m < 3:
        return result
    uv = np.array([c.centre_px for c in candidates])
    xy_all = np.column_stack([(uv[:, 0] - K[0, 2]) / fx, (uv[:, 1] - K[1, 2]) / fy])
    major = np.array([c.major_px for c in candidates])
    P_model = sg.fiducial_centres_S()
    hc = camera_height_m()
    scale = 0.5 * (fx + fy)
    threshold = config.max_layout_residual_px / scale
    for k in (4, 3):
        if m < k:
            continue
        cand, fid = _assignments(m, k)
        if config.upright_order_prior:
            keep = _left_to_right(uv[:, 0], cand, P_model[:, 1], fid)
            cand, fid = cand[keep], fid[keep]
            if not len(cand):
                continue
        params, rms = fit_upright_camera(
            xy_all[cand], P_model[fid], hc, refine_below=10.0 * threshold
        )
        # The camera must look at the docking face (+x of S), from in front of it.
        rms[np.cos(params[:, 2]) > -0.2] = np.inf
        _, _, Z = _project_upright(params, P_model[fid], hc)
        with np.errstate(divide="ignore", invalid="ignore"):
            size_ratio = major[cand] / (scale * sg.FIDUCIAL_RADIUS_M / Z)
        bad_size = ~np.all(
            (size_ratio >= config.min_size_ratio) & (size_ratio <= config.max_size_ratio), axis=1
        )
        rms[bad_size] = np.inf
        best = int(np.argmin(rms))
        # The camera height's tolerance at this fit's depth, in normalised image units.
        depth = max(float(np.median(Z[best])), 0.05)
        allowed = threshold + config.layout_height_tolerance_m / depth
        if not rms[best] <= allowed:
            continue
        conflict = _conflicts(cand[best], fid[best], cand, fid)
        runner_up = float(np.min(rms[conflict])) if np.any(conflict) else np.inf
        if runner_up <= max(config.ambiguity_ratio * rms[best], allowed):
            return result  # ambiguous: a missing ordering is better than a wrong one
        result.candidate_index[fid[best]] = cand[best]
        result.valid[fid[best]] = True
        result.s_px[fid[best]] = uv[cand[best]]
        xh, yh, Zfit = _project_upright(params[best][None], P_model[None], hc)
        result.Z_fit = Zfit[0]
        result.s_fit_px = np.column_stack([fx * xh[0] + K[0, 2], fy * yh[0] + K[1, 2]])
        result.residual_px = float(rms[best] * scale)
        result.method = "layout"
        return result
    return result


def match_by_prediction(
    candidates: list[BlobCandidate],
    s_pred_px: np.ndarray,
    Z_pred: np.ndarray,
    K: np.ndarray,
    config: BlobDetectorConfig | None = None,
) -> FiducialMatch:
    """Order candidates by the features predicted from a station pose estimate: each fiducial
    takes the nearest candidate inside the gate whose size fits the predicted depth, provided no
    second candidate is nearly as close (then that fiducial stays missing)."""

    config = config or BlobDetectorConfig()
    result = FiducialMatch()
    if not candidates:
        return result
    uv = np.array([c.centre_px for c in candidates])
    major = np.array([c.major_px for c in candidates])
    scale = 0.5 * (K[0, 0] + K[1, 1])
    gate = config.prediction_gate_px
    D = np.linalg.norm(s_pred_px[:, None, :] - uv[None, :, :], axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = major[None, :] / (scale * sg.FIDUCIAL_RADIUS_M / Z_pred[:, None])
    ok = (D <= gate) & (ratio >= config.min_size_ratio) & (ratio <= config.max_size_ratio)
    ok &= np.isfinite(D)
    cost = np.where(ok, D, 1e6)
    rows, cols = linear_sum_assignment(cost)
    for f, c in zip(rows, cols, strict=True):
        if not ok[f, c]:
            continue
        others = np.delete(D[f][ok[f]], np.flatnonzero(np.flatnonzero(ok[f]) == c))
        # Another fitting blob about as close: ambiguous. Neighbouring fiducials are far apart
        # compared with the gate's remaining uncertainty, so require a clear margin.
        if others.size and np.min(others) < 2.0 * D[f, c] + 1.0:
            continue
        result.valid[f] = True
        result.candidate_index[f] = c
        result.s_px[f] = uv[c]
    if np.any(result.valid):
        result.method = "prediction"
    return result


def match_fiducials(
    candidates: list[BlobCandidate],
    K: np.ndarray,
    config: BlobDetectorConfig | None = None,
    s_pred_px: np.ndarray | None = None,
    Z_pred: np.ndarray | None = None,
) -> FiducialMatch:
    """Candidates in the order of s_star: layout fit, gated by the prediction when one is given.

    With a prediction (features projected from the station pose estimate), layout-matched
    features farther than ``prediction_gate_px`` from their prediction are dropped; when the
    layout cannot decide (fewer than 3 blobs, or ambiguous), the prediction orders them alone.
    """
    config = config or BlobDetectorConfig()
    K = np.asarray(K, dtype=float)
    result = match_by_layout(candidates, K, config)
    if s_pred_px is None or Z_pred is None or not np.all(np.isfinite(s_pred_px)):
        return result
    if result.method == "layout":
        far = np.linalg.norm(result.s_px - s_pred_px, axis=1) > config.prediction_gate_px
        far &= result.valid
        if np.count_nonzero(result.valid & ~far) < 3:
            return match_by_prediction(candidates, s_pred_px, Z_pred, K, config)
        result.valid[far] = False
        result.s_px[far] = np.nan
        result.candidate_index[far] = -1
        return result
    return match_by_prediction(candidates, s_pred_px, Z_pred, K, config)


def detect_fiducials(
    rgb: np.ndarray,
    K: np.ndarray,
    config: BlobDetectorConfig | None = None,
    s_pred_px: np.ndarray | None = None,
    Z_pred: np.ndarray | None = None,
    roi_hint_px: np.ndarray | None = None,
    *,
    window_rgb: np.ndarray | None = None,
) -> FiducialMatch:
    """One frame: :func:`detect_blob_candidates` then :func:`match_fiducials` (what the
    BlobDetector system runs each update, and what the ``blobs`` benchmark stage times).

    ``roi_hint_px`` (4, 2), where the fiducials are expected (last detection or prediction):
    search a window around them first (:func:`roi_window`: fewer background contours, less
    time) and the whole image only if that does not give all four. ``rgb``: the image, or a
    function that returns it (called only when the whole image is searched). ``window_rgb``: an
    image of the same size whose pixels in that window are the frame's (the rest may be
    anything), searched there instead of ``rgb``.
    """
    config = config or BlobDetectorConfig()

    def whole():
        return rgb() if callable(rgb) else rgb

    source = window_rgb if window_rgb is not None else whole()
    window = roi_window(roi_hint_px, source.shape, config)
    if window is not None:
        x0, y0, x1, y1 = window
        candidates = detect_blob_candidates(source[y0:y1, x0:x1], config)
        for c in candidates:
            c.centre_px = c.centre_px + (x0, y0)
        match = match_fiducials(candidates, K, config, s_pred_px, Z_pred)
        if np.all(match.valid):
            return match
    return match_fiducials(detect_blob_candidates(whole(), config), K, config, s_pred_px, Z_pred)


def roi_window(hint_px, shape, config: BlobDetectorConfig):
    """(x0, y0, x1, y1) around the hinted fiducials, or None (no usable hint, or too large)."""
    if hint_px is None:
        return None
    hint = np.asarray(hint_px, dtype=float).reshape(-1, 2)
    if hint.shape[0] != N_FIDUCIALS or not np.all(np.isfinite(hint)):
        return None
    height, width = shape[:2]
    lo, hi = hint.min(axis=0), hint.max(axis=0)
    margin = config.roi_margin_px + config.roi_margin_fraction * float(np.max(hi - lo))
    x0, y0 = (max(int(np.floor(v - margin)), 0) for v in lo)
    x1 = min(int(np.ceil(hi[0] + margin)), width)
    y1 = min(int(np.ceil(hi[1] + margin)), height)
    if x1 - x0 < 16 or y1 - y0 < 16:
        return None
    if (x1 - x0) * (y1 - y0) > config.roi_max_area_fraction * width * height:
        return None
    return x0, y0, x1, y1


# --------------------------------------------------------------------------------------------
# 3. Depths


def robust_depths(depth_m: np.ndarray, s_px: np.ndarray, half_window_px: int = 2) -> np.ndarray:
    """Median of the valid depths (finite, > 0) in a (2w+1)^2 window at each pixel; NaN if none."""
    h, w = depth_m.shape[:2]
    out = np.full(len(s_px), np.nan)
    for i, (u, v) in enumerate(np.asarray(s_px, dtype=float)):
        if not (np.isfinite(u) and np.isfinite(v)):
            continue
        cu, cv_ = int(round(u)), int(round(v))
        u0, u1 = max(cu - half_window_px, 0), min(cu + half_window_px + 1, w)
        v0, v1 = max(cv_ - half_window_px, 0), min(cv_ + half_window_px + 1, h)
        if u0 >= u1 or v0 >= v1:
            continue
        patch = np.asarray(depth_m[v0:v1, u0:u1], dtype=float).reshape(-1)
        patch = patch[np.isfinite(patch) & (patch > 0)]
        if patch.size:
            out[i] = float(np.median(patch))
    return out
