"""Configuration of the blob fiducial detector (thesis 6.2.2, limitations 7.2)."""

from dataclasses import dataclass


@dataclass
class BlobDetectorConfig:
    """Blob detector parameters. Every field: meaning and units."""

    # Period of the detector update [s]. The thesis ran it at 30 Hz; its only consumers, the
    # supervisor, the scheduler and the MPVS controller, read it at their 15 Hz, so it runs at
    # that rate, between two control updates (the default offset assumes ControlConfig's 1/15 s
    # period). Colour frames it does not read are never rendered (SampledRgbdCamera).
    period_s: float = 1.0 / 15.0
    # Offset of the updates after the multiples of period_s [s]: half a control period plus 1 ms,
    # so each update reads the camera frame taken 1 ms earlier together with the robot state of
    # (almost) the same instant, and the controller gets features 32 ms old (with 30 Hz updates at
    # offset 0: the previous frame, 33-67 ms old).
    offset_s: float = 1.0 / 30.0 + 0.001
    # Dark threshold as a fraction of the bright reference level (HSV value channel) [-]; pixels
    # darker than this fraction of the reference are candidate fiducial ink.
    dark_fraction: float = 0.45
    # Percentile of the image's value channel that is the bright reference [%]; scales with the
    # lighting, so a darker scene lowers the threshold with it.
    bright_percentile: float = 95.0
    # Accepted semi-major axis of a blob [px].
    min_radius_px: float = 2.0
    max_radius_px: float = 90.0
    # Minimum minor/major axis ratio of a blob (a disk seen up to ~70 deg off its normal) [-].
    min_axis_ratio: float = 0.3
    # Accepted ratio of the contour's area to that of its moment ellipse [-] (1 = perfect ellipse).
    min_ellipse_fill: float = 0.8
    max_ellipse_fill: float = 1.2
    # Maximum RMS deviation of the outline from its moment ellipse, in ellipse radii, on top of
    # half a pixel's worth (0.5 / minor axis) [-]; a square scores 0.22.
    max_ellipse_deviation: float = 0.07
    # Blobs at least this large [px, semi-major axis] must show their light centre as a hole.
    min_radius_for_centre_px: float = 3.5
    # Blobs up to this size [px, semi-major axis] may show their light centre only as a lighter
    # middle (blur can close the hole in the mask) ...
    max_radius_for_blurred_centre_px: float = 8.0
    # ... which must then be lighter than the ink by this fraction of the ink/surround contrast.
    min_blurred_centre_contrast: float = 0.25
    # Accepted (light-centre area) / (disk area) ratio: the model's (7/18)^2 = 0.15 with the
    # centre radius widened/narrowed by this many pixels (contour pixelation, blur) [px] ...
    centre_radius_slack_px: float = 1.0
    # ... and then by this absolute margin on the ratio [-].
    centre_area_ratio_margin: float = 0.1
    # Maximum offset of the light centre from the disk centre, in semi-major axes [-].
    max_centre_offset: float = 0.35
    # Maximum mean chroma (max - min of R, G, B) of the ink [levels of 255]: grey, not coloured.
    max_chroma: float = 40.0
    # Minimum contrast between the surround and the ink [levels of 255].
    min_contrast: float = 25.0
    # At most this many candidates (best shaped first) enter the correspondence search.
    max_candidates: int = 8
    # Layout fit: maximum RMS reprojection error of an accepted correspondence [px], plus the
    # image shift of layout_height_tolerance_m [m] at the fit's median depth: the fit assumes
    # the camera at its nominal height, and a mount 3 mm off shifts the image by 5 px at 0.3 m
    # (fx 500 px), so near the seat the four-fiducial fit failed its 4 px and a three-fiducial
    # subset won (envelope episode 36: DOCK with one fiducial dropped, 1 cm off, timed out).
    max_layout_residual_px: float = 4.0
    layout_height_tolerance_m: float = 0.005
    # Layout fit: only try assignments whose blobs run left to right in the order of the
    # fiducials along the face (exact for the upright camera the fit assumes; 6-24x fewer fits).
    upright_order_prior: bool = True
    # Layout fit: the runner-up correspondence must be worse by this factor (else ambiguous) [-].
    ambiguity_ratio: float = 3.0
    # Accepted ratio of a blob's measured to its predicted semi-major axis [-].
    min_size_ratio: float = 0.6
    max_size_ratio: float = 2.0
    # Gate around the features predicted from the station pose estimate [px].
    prediction_gate_px: float = 60.0
    # Search window around the expected fiducials (last detection or prediction) before the whole
    # image: margin [px] plus a fraction [-] of the fiducials' extent; skipped when the window
    # would cover more than roi_max_area_fraction [-] of the image.
    roi_margin_px: float = 40.0
    roi_margin_fraction: float = 0.3
    roi_max_area_fraction: float = 0.5
    # Half width of the window of the robust (median) depth around each feature [px].
    depth_window_px: int = 2
    # How the feature point is made of the centroids of the filled disk and of its light centre:
    # "light" (the light centre's: its outline is always its own, so it is immune to the disk
    # merging with dark surroundings and to blur), "mean", "disk", or "extrapolated" (both radii
    # extrapolated to zero, which removes the perspective bias that grows with r^2).
    centre_estimate: str = "light"
    # Light centre at least this large [px, equivalent radius] gives the feature point (else the
    # filled disk's centroid does).
    min_centre_radius_for_refinement_px: float = 1.0
