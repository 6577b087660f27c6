"""BlobDetector: the four fiducial features s, their depths Z and validity from the RGB-D frame."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from drake_dock.config.features import BlobDetectorConfig
from drake_dock.perception import blobs, features
from drake_dock.perception.blobs import N_FIDUCIALS
from drake_dock.perception.pose_estimate import StationPoseEstimate
from drake_dock.vehicle import frames


def valid_station_pose(estimate: StationPoseEstimate | None) -> RigidTransform | None:
    """X_WS of a station pose estimate, or None when there is none or it is not valid."""
    if estimate is None or not estimate.valid:
        return None
    return estimate.X_WS


def held_depths(
    last_Z: np.ndarray, last_valid: np.ndarray, offsets: np.ndarray, Z_pred: np.ndarray | None
) -> np.ndarray:
    """Depths [m] of the features between two depth reads: the prediction from the pose
    estimate and this update's robot state plus the offset measured at the last read (the
    estimate's error there), so the depth follows the robot's motion; without a prediction or
    an offset the last depth; NaN for a feature not valid at the last update."""
    held = np.where(last_valid, last_Z, np.nan)
    if Z_pred is None:
        return held
    return np.where(last_valid & np.isfinite(offsets), Z_pred + offsets, held)


class BlobDetector(LeafSystem):
    """Blob fiducial detector (thesis 6.2.2) at a fixed rate (BlobDetectorConfig.period_s and
    offset_s).

    .. pydrake_system::

        name: BlobDetector
        input_ports:
        - color_image (ImageRgba8U)
        - depth_image (ImageDepth32F, metres)
        - robot_state (6: x, y, yaw, vx, vy, omega; map frame)
        - station_pose_estimate (StationPoseEstimate, optional)
        - image_time (1, optional: time [s] the images were taken, e.g. the camera's frame_time)
        - color_image_window (ImageRgba8U, optional: the colour image drawn within color_window)
        output_ports:
        - features_px (8: u1, v1, ..., u4, v4 [px], in the order of s_star)
        - features_normalized (8: x1, y1, ... = ((u - cx)/fx, (v - cy)/fy))
        - depths (4 [m])
        - features_valid (4: 1 = detected and ordered this update, 0 = not)
        - timestamp (1: time [s] of the frame behind the outputs: image_time when connected,
          else the time of the update; -1 before the first)
        - color_window (4: x0, y0, x1, y1 [px] the next update searches first; zeros: none)

    Each periodic update detects blobs in the colour image (first in a window around the last
    detection or the prediction, :func:`blobs.detect_fiducials`), puts them in the order of
    ``s_star`` (:func:`blobs.match_fiducials`, gated by the station pose estimate when one is
    connected and valid) and stores the result as discrete state; outputs only copy it.

    The window searched first is also an output, ``color_window``, for a camera that can draw
    that window alone (the simulated one, SampledRgbdCamera): with ``color_image_window``
    connected the window search reads that image, and the whole
    ``color_image`` is read only when the window does not give all four. It needs the image's
    size (``image_size``, width and height [px]); without it there is no window output.

    Depths: the median of valid depth pixels in a small window at each feature; where there is
    none, the depth predicted from the station pose estimate, else the layout fit's depth. With
    ``depth_frames`` (a function of the frame's capture time,
    :func:`drake_dock.systems.rgbd_camera.frames_read_by`) the depth
    image is read only for the frames it accepts (in simulation those the point-cloud pipeline
    draws anyway); in between a feature valid at the last update moves its depth with the
    prediction (:func:`held_depths`: the robot approaches 1-2 cm between depth frames), a new
    one takes the fallback.
    Entries of features that are not valid hold the prediction from the pose estimate (or the
    layout fit) when there is one, else their last value: read ``valid`` before using them.
    """

    def __init__(
        self,
        K: np.ndarray,
        config: BlobDetectorConfig | None = None,
        image_size: tuple[int, int] | None = None,
        depth_frames=None,
    ):
        super().__init__()
        self._depth_frames = depth_frames
        self._K = np.asarray(K, dtype=float).copy()
        self._config = config or BlobDetectorConfig()
        self._image_shape = None if image_size is None else (int(image_size[1]), int(image_size[0]))
        self._color = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U())
        )
        self._depth = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F())
        )
        self._state = self.DeclareVectorInputPort("robot_state", 6)
        self._estimate = self.DeclareAbstractInputPort(
            "station_pose_estimate", AbstractValue.Make(StationPoseEstimate())
        )
        self._image_time = self.DeclareVectorInputPort("image_time", 1)
        self._color_window = self.DeclareAbstractInputPort(
            "color_image_window", AbstractValue.Make(ImageRgba8U())
        )
        s_star, Z_star = features.desired_features(self._K)
        self._groups = {}
        for name, init in (
            ("features_px", s_star.reshape(-1)),
            ("features_normalized", features.pixels_to_normalized(s_star, self._K).reshape(-1)),
            ("depths", Z_star),
            ("features_valid", np.zeros(N_FIDUCIALS)),
            ("timestamp", np.array([-1.0])),
        ):
            index = self.DeclareDiscreteState(np.asarray(init, dtype=float))
            self._groups[name] = index
            self.DeclareStateOutputPort(name, index)
        # Each feature's measured depth minus its prediction at the last depth read (NaN: none).
        self._groups["depth_offsets"] = self.DeclareDiscreteState(np.full(N_FIDUCIALS, np.nan))
        # The window depends on the state and the pose prediction, not on the images (no loop
        # through a camera that draws it).
        self.DeclareVectorOutputPort(
            "color_window",
            4,
            self._calc_window,
            prerequisites_of_calc={
                self.xd_ticket(),
                self._state.ticket(),
                self._estimate.ticket(),
            },
        )
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=self._config.period_s, offset_sec=self._config.offset_s, update=self._update
        )
        # The same update on demand (CalcForcedDiscreteVariableUpdate), e.g. for tests.
        self.DeclareForcedDiscreteUpdateEvent(self._update)

    @property
    def config(self) -> BlobDetectorConfig:
        return self._config

    def _prediction(self, context):
        """Pixels and depths of the fiducials projected from the pose estimate, or (None, None).

        The station stands on the floor, so the prediction takes the estimate's planar part
        (x, y, yaw) only: near the station the cloud is mostly its face, along which a 6-DOF
        GICP estimate slides down by up to 10 cm and pitches by 3 deg (envelope seed 42 at
        0.5-0.8 m), which moved the predicted fiducials 60 px down, onto the lower pair: the
        gate then took the lower fiducials for the upper ones and DOCK lost its features."""
        if not self._estimate.HasValue(context):
            return None, None
        X_WS = valid_station_pose(self._estimate.Eval(context))
        if X_WS is None:
            return None, None
        x = self._state.Eval(context)
        s_pred, Z_pred = features.project_fiducials(x[:3], frames.upright_pose(X_WS), self._K)
        if not np.all(Z_pred > 0):
            return None, None
        return s_pred, Z_pred

    def _search_hint(self, context):
        """(hint, s_pred, Z_pred): where the next update looks first (the fiducials' last
        detection when all four were found, else their prediction from the pose estimate) and
        the prediction."""
        s_pred, Z_pred = self._prediction(context)
        old = context.get_discrete_state(self._groups["features_px"]).get_value().reshape(-1, 2)
        old_valid = context.get_discrete_state(self._groups["features_valid"]).get_value()
        return (old if np.all(old_valid > 0.5) else s_pred), s_pred, Z_pred

    def _calc_window(self, context, output):
        window = None
        if self._image_shape is not None:
            hint = self._search_hint(context)[0]
            window = blobs.roi_window(hint, self._image_shape, self._config)
        output.SetFromVector(np.zeros(4) if window is None else np.asarray(window, float))

    def _reads_depth(self, context) -> bool:
        if self._depth_frames is None or not self._image_time.HasValue(context):
            return True
        frame_time = float(self._image_time.Eval(context)[0])
        return frame_time < 0 or bool(self._depth_frames(frame_time))

    def _update(self, context, discrete_state):
        hint, s_pred, Z_pred = self._search_hint(context)
        old = context.get_discrete_state(self._groups["features_px"]).get_value().reshape(-1, 2)
        old_Z = context.get_discrete_state(self._groups["depths"]).get_value()
        old_valid = context.get_discrete_state(self._groups["features_valid"]).get_value()
        window_rgb = None
        if self._color_window.HasValue(context) and self._image_shape is not None:
            window_rgb = self._color_window.Eval(context).data
        match = blobs.detect_fiducials(
            lambda: self._color.Eval(context).data,
            self._K,
            self._config,
            s_pred,
            Z_pred,
            roi_hint_px=hint,
            window_rgb=window_rgb,
        )
        valid = match.valid
        if s_pred is not None:
            fallback_s, fallback_Z = s_pred, Z_pred
        elif match.method == "layout":
            fallback_s, fallback_Z = match.s_fit_px, match.Z_fit
        else:
            fallback_s, fallback_Z = old, old_Z
        s = np.where(valid[:, None], match.s_px, fallback_s)
        s = np.where(np.isfinite(s), s, old)
        offsets = context.get_discrete_state(self._groups["depth_offsets"]).get_value().copy()
        if self._reads_depth(context):
            depth_image = self._depth.Eval(context).data
            Z = blobs.robust_depths(depth_image[..., 0], s, self._config.depth_window_px)
            offsets = np.full(N_FIDUCIALS, np.nan) if Z_pred is None else Z - Z_pred
            offsets = np.where(valid, offsets, np.nan)
        else:
            Z = held_depths(old_Z, old_valid > 0.5, offsets, Z_pred)
        Z = np.where(valid & np.isfinite(Z), Z, fallback_Z)
        Z = np.where(np.isfinite(Z) & (Z > 0), Z, old_Z)
        g = self._groups
        discrete_state.get_mutable_vector(g["features_px"]).SetFromVector(s.reshape(-1))
        discrete_state.get_mutable_vector(g["features_normalized"]).SetFromVector(
            features.pixels_to_normalized(s, self._K).reshape(-1)
        )
        discrete_state.get_mutable_vector(g["depths"]).SetFromVector(Z)
        discrete_state.get_mutable_vector(g["depth_offsets"]).SetFromVector(offsets)
        discrete_state.get_mutable_vector(g["features_valid"]).SetFromVector(valid.astype(float))
        stamp = (
            float(self._image_time.Eval(context)[0])
            if self._image_time.HasValue(context)
            else context.get_time()
        )
        discrete_state.get_mutable_vector(g["timestamp"]).SetFromVector([stamp])
        return EventStatus.Succeeded()
