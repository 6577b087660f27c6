"""SensorNoise through its ports, and the noise maths: sigma ~ z^2, dropouts, seeding."""

import numpy as np
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from drake_dock.scenario import NoiseConfig
from drake_dock.sensor_noise import add_color_noise, add_depth_noise
from drake_dock.systems.sensor_noise import SensorNoise

W, H = 64, 48


def _images(depth_value=2.0):
    color = ImageRgba8U(W, H)
    color.mutable_data[:] = 100
    depth = ImageDepth32F(W, H)
    depth.mutable_data[:] = depth_value
    return color, depth


def _run(noise, seed, advance_to=0.0):
    """Initialise (first frame) and optionally advance the sampler; return its held images."""
    from pydrake.systems.analysis import Simulator

    system = SensorNoise(W, H, 30.0, noise, seed)
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    color, depth = _images()
    system.GetInputPort("color_image").FixValue(context, color)
    system.GetInputPort("depth_image").FixValue(context, depth)
    simulator.Initialize()
    simulator.AdvanceTo(advance_to)
    return (
        system.GetOutputPort("color_image").Eval(context).data.copy(),
        system.GetOutputPort("depth_image").Eval(context).data.copy(),
    )


def test_zero_noise_passes_images_through():
    color, depth = _run(NoiseConfig(0.0, 0.0, 0.0), seed=1)
    assert np.all(color == 100)
    assert np.all(depth == 2.0)


def test_same_seed_same_frame_same_noise_other_seed_differs():
    noise = NoiseConfig(0.01, 3.0, 0.05)
    a = _run(noise, seed=7)
    b = _run(noise, seed=7)
    c = _run(noise, seed=8)
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(a[0], b[0])
    assert not np.array_equal(a[1], c[1])


def test_frames_are_resampled_at_the_camera_rate_with_fresh_noise():
    noise = NoiseConfig(0.01, 0.0, 0.0)
    first = _run(noise, seed=3, advance_to=0.0)[1]
    later = _run(noise, seed=3, advance_to=0.1)[1]  # three frames later at 30 Hz
    assert not np.array_equal(first, later)
    assert abs(float(np.mean(later)) - 2.0) < 0.01


def test_depth_sigma_grows_with_square_of_range():
    rng = np.random.default_rng(0)
    config = NoiseConfig(depth_sigma_at_1m=0.004, pixel_sigma=0.0, dropout=0.0)
    for z in (0.5, 1.0, 2.0, 4.0):
        depth = np.full((200, 200), z, np.float32)
        sigma = np.std(add_depth_noise(depth, config, rng) - z)
        assert abs(sigma - 0.004 * z * z) < 0.05 * 0.004 * z * z


def test_dropout_fraction_and_no_return_pixels_kept():
    rng = np.random.default_rng(1)
    config = NoiseConfig(depth_sigma_at_1m=0.0, pixel_sigma=0.0, dropout=0.2)
    depth = np.full((300, 300), 1.5, np.float32)
    depth[:10] = np.inf
    noisy = add_depth_noise(depth, config, rng)
    dropped = np.isinf(noisy[10:]).mean()
    assert abs(dropped - 0.2) < 0.01
    assert np.all(np.isinf(noisy[:10]))


def test_pixel_noise_sigma_and_alpha_untouched():
    rng = np.random.default_rng(2)
    rgba = np.full((200, 200, 4), 128, np.uint8)
    noisy = add_color_noise(rgba, NoiseConfig(0.0, 5.0, 0.0), rng)
    assert abs(np.std(noisy[..., :3].astype(float)) - 5.0) < 0.2
    assert np.all(noisy[..., 3] == 128)
