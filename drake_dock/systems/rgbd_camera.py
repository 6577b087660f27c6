"""SampledRgbdCamera: the simulated RGB-D camera, with seeded sensor noise and latency, drawn on
demand."""

import math
from typing import Protocol

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from drake_dock.config.scenario import NoiseConfig
from drake_dock.sim.sensor_noise import add_color_noise, add_depth_noise
from drake_dock.sim.stereo_depth import DepthNoise
from drake_dock.systems.image_outputs import declare_rgbd_image_outputs

# Noise streams of a frame: default_rng([seed, k, stream]).
COLOR_STREAM, DEPTH_STREAM = 0, 1
# The stream of the depth faults' draws (dropped pixels); 2 is the odometry's.
FAULT_STREAM = 3
# frame_time before the first frame arrives (as the hardware's RgbdFrameToImages).
NO_FRAME_TIME = -1.0


class FrameRenderer(Protocol):
    """Noise-free images of the scene from a robot pose (x [m], y [m], yaw [rad])."""

    def color_rgba(self, x: float, y: float, yaw: float) -> np.ndarray: ...

    def depth(self, x: float, y: float, yaw: float) -> np.ndarray: ...


class WindowRenderer(FrameRenderer, Protocol):
    """A FrameRenderer that can draw a window of the colour image alone
    (:meth:`drake_dock.sim.rendering.RgbdRenderer.color_rgba_window`)."""

    def color_rgba_window(self, x: float, y: float, yaw: float, window) -> tuple: ...


class FrameFaults(Protocol):
    """Faults of the camera (:class:`drake_dock.sim.camera_faults.CameraFaults`): the images of
    the frame captured at t from a pose, and whether the frames shown are frozen at t."""

    def frozen(self, t: float) -> bool: ...

    def station_pose(self, t: float) -> tuple[float, float, float] | None: ...

    def color(self, rgba: np.ndarray, t: float, pose) -> np.ndarray: ...

    def depth(self, depth: np.ndarray, t: float, pose, rng: np.random.Generator) -> np.ndarray: ...


class SampledRgbdCamera(LeafSystem):
    """RGB-D camera at ``rate_hz``: takes frame k at t_k = k / rate_hz, delivers it
    ``latency_s`` later, draws it when read.

    .. pydrake_system::

        name: SampledRgbdCamera
        input_ports:
        - robot_state (6: x, y, yaw, vx, vy, omega)
        - color_window (4, optional: x0, y0, x1, y1 [px] of color_image_window)
        output_ports:
        - color_image (ImageRgba8U)
        - depth_image (ImageDepth32F)
        - frame_time (1: capture time t_k of the frame shown; -1 before the first arrives)
        - frame_pose (3: x, y, yaw of the robot when the frame was taken)
        - color_image_window (ImageRgba8U: color_image within color_window, zeros elsewhere)

    At each frame time (and at initialisation) the camera latches the robot pose. The outputs at
    time t show the newest frame taken at or before t - latency_s: with no latency the latched
    pose is the frame's state at once; with latency it waits in a ring of discrete state and a
    second periodic event (offset latency_s) moves it to the outputs' state at t_k + latency_s.
    Before the first frame arrives the colour image is black and the depth image +inf (no
    return). All of it is in simulated time: the same frames arrive at the same times however
    the simulation is stepped.

    The images are a function of the shown frame alone: ``renderer`` draws the scene from its
    pose, and the noise of frame k comes from ``default_rng([seed, k, 0])`` for colour
    (sensor_noise.add_color_noise) and ``[seed, k, 1]`` for depth (``depth_noise``, default
    sensor_noise.add_depth_noise with ``noise``; stereo_depth.depth_noise_model gives the
    scenario's). They are computed when a system reads them, once per frame (Drake's output
    cache, and the last noisy frame of each kind kept, since the ring's updates invalidate the
    cache while the shown frame stays), so a frame nobody reads is never rendered: the blob
    detector reads every other colour frame, the point-cloud pipeline every third depth frame.

    ``faults`` (:class:`FrameFaults`, the scenario's camera faults) change the noise-free render
    of a frame by its capture time, before the noise; the depth faults draw from
    ``default_rng([seed, k, 3])``.

    ``color_image_window`` is the colour image drawn only within the window its reader asks for
    on ``color_window`` (the blob detector's search window): its pixels there are those of
    ``color_image`` (the same render, faults and noise: the colour noise is counter-based per
    pixel), and a window costs the renderer only its own pixels. Without a window (unconnected,
    or x1 <= x0) or a renderer that cannot draw one it is the whole image.
    """

    def __init__(
        self,
        width: int,
        height: int,
        rate_hz: float,
        noise: NoiseConfig,
        seed: int,
        renderer: FrameRenderer,
        *,
        latency_s: float = 0.0,
        depth_noise: DepthNoise | None = None,
        faults: FrameFaults | None = None,
    ):
        super().__init__()
        self._faults = faults
        self._noise = noise
        self._seed = int(seed)
        self._rate_hz = float(rate_hz)
        self._latency_s = float(latency_s)
        self._renderer = renderer
        self._depth_noise = depth_noise or (lambda depth, rng: add_depth_noise(depth, noise, rng))
        # The last noisy image of each stream, and of a colour window:
        # {stream or "window": (((k, pose), window or None), image)}.
        self._drawn = {}
        self._state_in = self.DeclareVectorInputPort("robot_state", 6)
        # The frame the outputs show: its capture time and the robot pose then (without latency
        # the frame at t = 0 is there from the start).
        period = 1.0 / self._rate_hz
        self._time = self.DeclareDiscreteState([0.0 if self._latency_s == 0.0 else NO_FRAME_TIME])
        self._pose = self.DeclareDiscreteState(3)
        if self._latency_s == 0.0:
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._take_frame)
            self.DeclareInitializationDiscreteUpdateEvent(self._take_frame)
        else:
            # Frames in flight: one slot (t_k, x, y, yaw) per frame taken in the last latency_s,
            # plus one for the frame taken when the oldest is delivered.
            self._slots = int(math.floor(self._latency_s * self._rate_hz + 1e-9)) + 2
            self._ring = self.DeclareDiscreteState(np.full(4 * self._slots, np.nan))
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._capture)
            self.DeclareInitializationDiscreteUpdateEvent(self._capture)
            self.DeclarePeriodicDiscreteUpdateEvent(period, self._latency_s, self._deliver)
        declare_rgbd_image_outputs(
            self, width, height, self._calc_color, self._calc_depth, {self.xd_ticket()}
        )
        self.DeclareStateOutputPort("frame_time", self._time)
        self.DeclareStateOutputPort("frame_pose", self._pose)
        self._window_in = self.DeclareVectorInputPort("color_window", 4)
        self.DeclareAbstractOutputPort(
            "color_image_window",
            lambda: AbstractValue.Make(ImageRgba8U(width, height)),
            self._calc_color_window,
            prerequisites_of_calc={self.xd_ticket(), self._window_in.ticket()},
        )

    def _frozen(self, context) -> bool:
        return self._faults is not None and self._faults.frozen(context.get_time())

    def _take_frame(self, context, discrete_state):
        if self._frozen(context):
            return  # camera_freeze: the frame shown stays, with its capture time
        discrete_state.get_mutable_vector(self._time).SetAtIndex(0, context.get_time())
        discrete_state.get_mutable_vector(self._pose).SetFromVector(
            self._state_in.Eval(context)[:3]
        )

    def _capture(self, context, discrete_state):
        t = context.get_time()
        slot = int(round(t * self._rate_hz)) % self._slots
        ring = discrete_state.get_mutable_vector(self._ring)
        for i, value in enumerate((t, *self._state_in.Eval(context)[:3])):
            ring.SetAtIndex(4 * slot + i, value)

    def _deliver(self, context, discrete_state):
        """Show frame k = (t - latency) * rate, read from the ring as it was before this instant
        (a frame taken now goes to another slot)."""
        if self._frozen(context):
            return
        k = int(round((context.get_time() - self._latency_s) * self._rate_hz))
        slot = k % self._slots
        frame = context.get_discrete_state(self._ring).get_value()[4 * slot : 4 * slot + 4]
        if not np.isfinite(frame[0]) or int(round(frame[0] * self._rate_hz)) != k:
            return  # not taken (the simulation started after t_k)
        discrete_state.get_mutable_vector(self._time).SetAtIndex(0, frame[0])
        discrete_state.get_mutable_vector(self._pose).SetFromVector(frame[1:])

    def _frame(self, context, stream: int):
        """(key, capture time, pose, noise generator) of the frame shown in ``context``; key
        None before the first."""
        t = context.get_discrete_state(self._time).GetAtIndex(0)
        if t == NO_FRAME_TIME:
            return None, None, None, None
        k = int(round(t * self._rate_hz))
        pose = context.get_discrete_state(self._pose).get_value()
        key = (k, *(float(v) for v in pose))
        return key, t, pose, np.random.default_rng([self._seed, k, stream])

    def _draw(self, context, stream: int, draw, window=None) -> np.ndarray | None:
        """The noisy image of ``stream`` for the shown frame: ``draw(t, pose, rng)``, or the one
        drawn last when it is the same frame; None before the first frame. With ``window`` a
        drawing of that window alone, kept apart from the whole image's."""
        key, t, pose, rng = self._frame(context, stream)
        if key is None:
            return None
        cache = stream if window is None else "window"
        drawn = self._drawn.get(cache)
        if drawn is None or drawn[0] != (key, window):
            drawn = ((key, window), draw(t, pose, rng))
            self._drawn[cache] = drawn
        return drawn[1]

    def _place_station(self, t) -> None:
        """A moved station (station_bump) is drawn where it was at the capture time ``t``."""
        station = self._faults.station_pose(t)
        if station is not None:
            self._renderer.set_station_pose(*station)

    def _render_color(self, t, pose, rng, window=None):
        """The noisy colour image of the frame taken at ``t`` from ``pose``; with ``window``
        (x0, y0, x1, y1) [px] drawn only within (a block-grown copy of) it."""
        if self._faults is not None:
            self._place_station(t)
        if window is None:
            image, drawn = self._renderer.color_rgba(*pose), None
        else:
            image, drawn = self._renderer.color_rgba_window(*pose, window)
        if self._faults is not None:
            image = self._faults.color(image, t, pose)
        return add_color_noise(image, self._noise, rng, drawn)

    def _requested_window(self, context):
        """The color_window asked for as a tuple of ints, or None (none, empty, or a renderer
        that is not a :class:`WindowRenderer`)."""
        if not self._window_in.HasValue(context) or not hasattr(
            self._renderer, "color_rgba_window"
        ):
            return None
        x0, y0, x1, y1 = (int(round(v)) for v in self._window_in.Eval(context))
        return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None

    def _calc_color_window(self, context, output):
        window = self._requested_window(context)
        if window is None:
            self._calc_color(context, output)
            return
        full = self._drawn.get(COLOR_STREAM)
        key = self._frame(context, COLOR_STREAM)[0]
        if full is not None and full[0] == (key, None):  # the whole frame is drawn
            output.get_mutable_value().mutable_data[:] = full[1]
            return

        def draw(t, pose, rng):
            return self._render_color(t, pose, rng, window)

        image = self._draw(context, COLOR_STREAM, draw, window)
        output.get_mutable_value().mutable_data[:] = 0 if image is None else image

    def _render_depth(self, t, pose, rng):
        if self._faults is not None:
            self._place_station(t)
        image = self._renderer.depth(*pose)
        if self._faults is not None:
            k = int(round(t * self._rate_hz))
            fault_rng = np.random.default_rng([self._seed, k, FAULT_STREAM])
            image = self._faults.depth(image, t, pose, fault_rng)
        return self._depth_noise(image, rng)

    def _calc_color(self, context, output):
        image = self._draw(context, COLOR_STREAM, self._render_color)
        output.get_mutable_value().mutable_data[:] = 0 if image is None else image

    def _calc_depth(self, context, output):
        image = self._draw(context, DEPTH_STREAM, self._render_depth)
        output.get_mutable_value().mutable_data[:] = np.inf if image is None else image


def frames_read_by(period_s: float, offset_s: float, rate_hz: float, latency_s: float):
    """Whether a reader updating every ``period_s`` from ``offset_s`` reads the camera frame taken
    at a capture time: the frame taken at k / rate_hz is shown from k / rate_hz + latency_s until
    the next one is (SampledRgbdCamera; the frame delivered at an instant is seen by updates
    after it), and the reader sees it when one of its updates falls in (shown, next shown].
    Returns a function of the capture time [s]."""
    period, offset = float(period_s), float(offset_s)
    rate, latency = float(rate_hz), float(latency_s)

    def reads(capture_time_s: float) -> bool:
        k = round(capture_time_s * rate)
        shown, hidden = k / rate + latency, (k + 1) / rate + latency
        update = offset + period * math.ceil((shown - offset) / period + 1e-9)
        return update <= hidden + 1e-9

    return reads
