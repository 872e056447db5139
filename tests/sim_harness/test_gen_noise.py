"""The depth noise model carries the paper's height effect: noisier and sparser with height."""
import numpy as np

from sim_harness.camera import SR300
from sim_harness.noise import NoiseConfig, add_depth_noise, axial_sigma_m, noise_curve, synthetic_scene


def test_noise_sigma_and_missing_fraction_increase_with_height():
    curve = noise_curve(np.array([0.30, 0.45, 0.60]), SR300, seed=0)
    assert np.all(np.diff(curve["sigma_m"]) > 0)
    assert np.all(np.diff(curve["missing_fraction"]) > 0)
    assert 0.0005 < curve["sigma_m"][1] < 0.002  # about a millimetre at mid range, as for the SR300 class


def test_axial_sigma_follows_z_squared_and_is_a_millimetre_at_half_a_metre():
    assert np.isclose(axial_sigma_m(0.5), 0.001)
    assert np.isclose(axial_sigma_m(0.6) / axial_sigma_m(0.3), 4.0)


def test_missing_readings_are_zero_and_valid_ones_stay_near_the_truth():
    intr = SR300
    depth, rgb = synthetic_scene(0.45, intr)
    noisy = add_depth_noise(depth, rgb, intr, np.random.default_rng(3))
    assert noisy.dtype == np.float32 and noisy.shape == depth.shape
    assert 0.0 < np.mean(noisy == 0) < 0.3
    flat = (depth == 0.45) & (noisy > 0)
    assert np.median(np.abs(noisy[flat] - 0.45)) < 0.003


def test_dark_surfaces_lose_more_depth_than_bright_ones():
    intr = SR300
    depth = np.full((intr.height, intr.width), 0.5, np.float32)
    dark, bright = np.full((*depth.shape, 3), 5, np.uint8), np.full((*depth.shape, 3), 200, np.uint8)
    cfg = NoiseConfig()
    lost_dark = np.mean(add_depth_noise(depth, dark, intr, np.random.default_rng(0), cfg) == 0)
    lost_bright = np.mean(add_depth_noise(depth, bright, intr, np.random.default_rng(0), cfg) == 0)
    assert lost_dark > lost_bright + 0.1
