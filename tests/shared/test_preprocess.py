"""The shared frame -> input transform: crops from the image alone, holes filled, channels by mode."""

import numpy as np
import pytest

from service.preprocess import (
    Crop,
    NoValidDepth,
    PreprocessConfig,
    choose_crop,
    inpaint_depth,
    normalise_depth,
    preprocess,
)

CFG = PreprocessConfig()


def frame(h: int = 480, w: int = 640) -> tuple[np.ndarray, np.ndarray]:
    depth = np.full((h, w), 0.45, np.float32)
    depth[200:260, 300:340] = 0.42
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[..., 0] = 200
    rgb[..., 2] = 10
    return depth, rgb


def test_default_crop_is_the_centred_square_of_the_short_side():
    crop = choose_crop(np.zeros((480, 640), np.float32), CFG, 474.0)
    assert (crop.x0, crop.y0, crop.size, crop.out_size) == (80, 0, 480, 304)


def test_crop_maps_pixel_centres_both_ways():
    crop = Crop(80, 0, 480, 304)
    for u, v in [(80.0, 0.0), (320.0, 240.0), (559.0, 479.0), (100.3, 7.9)]:
        back = crop.model_to_frame(*crop.frame_to_model(u, v))
        assert back == pytest.approx((u, v), abs=1e-9)
    # the frame's centre lands on the model's centre
    assert crop.frame_to_model(319.5, 239.5) == pytest.approx((151.5, 151.5))


def test_roi_crop_is_square_and_inside_frame():
    crop = choose_crop(np.zeros((480, 640), np.float32), CFG, 474.0, roi=(600, 400, 40, 80))
    assert crop.size == 80
    assert crop.x0 + crop.size <= 640 and crop.y0 + crop.size <= 480


@pytest.mark.parametrize("roi", [(-1, 0, 10, 10), (630, 0, 20, 10), (0, 0, 0, 10), (0, 470, 10, 20)])
def test_roi_outside_frame_is_rejected(roi):
    with pytest.raises(ValueError, match="roi"):
        choose_crop(np.zeros((480, 640), np.float32), CFG, 474.0, roi=roi)


def test_inpaint_fills_holes_with_neighbouring_depth():
    depth = np.full((50, 50), 0.5, np.float32)
    depth[20:25, 20:25] = 0
    depth[30, 30] = np.nan
    depth[10, 40] = np.inf
    filled = inpaint_depth(depth)
    assert np.isfinite(filled).all()
    assert np.allclose(filled, 0.5, atol=1e-3)


def test_all_invalid_depth_raises():
    with pytest.raises(NoValidDepth):
        preprocess(np.zeros((480, 640), np.float32), None, "depth", CFG,
                   choose_crop(np.zeros((480, 640), np.float32), CFG, 474.0))


def test_normalise_is_min_max_to_unit_range():
    depth = np.linspace(0.3, 0.6, 304 * 304, dtype=np.float32).reshape(304, 304)
    out = normalise_depth(depth, PreprocessConfig(depth_low_percentile=0, depth_high_percentile=100))
    assert out.min() == pytest.approx(0.0, abs=1e-3) and out.max() == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("mode,channels", [("depth", 1), ("grey_depth", 2), ("rgbd", 4)])
def test_channels_are_stacked_by_mode(mode, channels):
    depth, rgb = frame()
    x = preprocess(depth, rgb, mode, CFG, choose_crop(np.zeros((480, 640), np.float32), CFG, 474.0))
    assert x.shape == (channels, 304, 304) and x.dtype == np.float32
    assert 0.0 <= x.min() and x.max() <= 1.0
    if mode == "rgbd":
        assert x[0].mean() == pytest.approx(200 / 255, abs=1e-3)  # R first, not OpenCV's B
        assert x[2].mean() == pytest.approx(10 / 255, abs=1e-3)


def test_object_is_nearer_than_table_after_normalisation():
    depth, rgb = frame()
    crop = choose_crop(np.zeros((480, 640), np.float32), CFG, 474.0)
    x = preprocess(depth, rgb, "depth", CFG, crop)[0]
    u, v = (int(round(a)) for a in crop.frame_to_model(320, 230))
    assert x[v, u] < x[5, 5]


def test_holes_do_not_change_the_result_much():
    depth, rgb = frame()
    crop = choose_crop(np.zeros((480, 640), np.float32), CFG, 474.0)
    clean = preprocess(depth, rgb, "depth", CFG, crop)
    holed = depth.copy()
    holed[np.random.default_rng(0).random(holed.shape) < 0.05] = 0
    noisy = preprocess(holed, rgb, "depth", CFG, crop)
    assert np.abs(clean - noisy).mean() < 0.02


def test_missing_rgb_for_colour_mode_is_an_error():
    depth, _ = frame()
    with pytest.raises(ValueError, match="rgb"):
        preprocess(depth, None, "rgbd", CFG, choose_crop(np.zeros((480, 640), np.float32), CFG, 474.0))


def test_flat_table_noise_is_not_stretched_to_full_range():
    rng = np.random.default_rng(0)
    flat = (0.5 + rng.normal(0, 0.001, (304, 304))).astype(np.float32)
    out = normalise_depth(flat, CFG)
    assert out.std() < 0.15


def test_the_support_is_the_table_not_the_floor_beyond_its_edge_nor_padding():
    from service.preprocess import Crop, depth_view, fit_support

    cfg = PreprocessConfig(kind="metric")
    rows = cols = 96
    depth = np.full((rows, cols), 0.45, np.float32)
    depth[:, 70:] = 1.15  # the floor 70 cm below the table, beyond its edge
    depth[40:56, 40:52] = 0.42  # a box
    seen = np.ones_like(depth, bool)
    support = fit_support(depth, seen, 0.45, cfg, grid_px=2)
    assert support.found and support.depth_at(10, 10) == pytest.approx(0.45, abs=1e-3)
    # a tilted table, the crop half beyond the frame: the padding does not bend the fitted plane
    v, u = np.mgrid[0:480, 0:640]
    tilted = (1.0 / (1 / 0.5 + 2e-4 * (v - 240))).astype(np.float32)
    crop = Crop(-150, -150, 400, 304, 0.5)
    _, view = depth_view(tilted, crop, cfg)
    inside = view.seen
    assert inside.mean() < 0.8 and np.abs(view.height_m[inside]).max() < 1e-3
