"""SensorNoise: samples the RGB-D camera at its frame rate and adds seeded noise."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from drake_dock.scenario import NoiseConfig
from drake_dock.sensor_noise import add_color_noise, add_depth_noise


class SensorNoise(LeafSystem):
    """Zero-order-hold camera sampler with depth noise (sigma ~ z^2), pixel noise and dropouts.

    .. pydrake_system::

        name: SensorNoise
        input_ports:
        - color_image (ImageRgba8U)
        - depth_image (ImageDepth32F)
        output_ports:
        - color_image (ImageRgba8U)
        - depth_image (ImageDepth32F)
        - frame_time (1)

    Frames are taken every 1/rate_hz seconds (and once at initialisation) and held in state, so the
    renderer runs only at the camera rate however often downstream systems read the images. The
    noise of frame k is drawn from ``default_rng([seed, k])``: reproducible for a seed, independent
    of how the simulation is stepped.
    """

    def __init__(self, width: int, height: int, rate_hz: float, noise: NoiseConfig, seed: int):
        super().__init__()
        self._noise = noise
        self._seed = int(seed)
        self._rate_hz = float(rate_hz)
        self._color_in = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U(width, height))
        )
        self._depth_in = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F(width, height))
        )
        self._color_state = self.DeclareAbstractState(
            AbstractValue.Make(ImageRgba8U(width, height))
        )
        self._depth_state = self.DeclareAbstractState(
            AbstractValue.Make(ImageDepth32F(width, height))
        )
        self._time_state = self.DeclareDiscreteState(1)
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / rate_hz, 0.0, self._sample)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._sample)
        self.DeclareStateOutputPort("color_image", self._color_state)
        self.DeclareStateOutputPort("depth_image", self._depth_state)
        self.DeclareStateOutputPort("frame_time", self._time_state)

    def _sample(self, context, state):
        t = context.get_time()
        frame_index = int(round(t * self._rate_hz))
        rng = np.random.default_rng([self._seed, frame_index])
        color = self._color_in.Eval(context)
        depth = self._depth_in.Eval(context)
        noisy_color = ImageRgba8U(color.width(), color.height())
        noisy_color.mutable_data[:] = add_color_noise(color.data, self._noise, rng)
        noisy_depth = ImageDepth32F(depth.width(), depth.height())
        noisy_depth.mutable_data[:] = add_depth_noise(depth.data, self._noise, rng)
        state.get_mutable_abstract_state(int(self._color_state)).set_value(noisy_color)
        state.get_mutable_abstract_state(int(self._depth_state)).set_value(noisy_depth)
        state.get_mutable_discrete_state(int(self._time_state)).SetAtIndex(0, t)
