"""Augmenting then decoding must give the transformed rectangles, in labels and in pixels alike."""
import math
from dataclasses import replace

import numpy as np
import pytest

from model_export.augment import AugmentConfig, affine_about, random_affine
from model_export.datasets import load_dataset
from model_export.example import make_example, target_maps
from model_export.grasp import angle_difference
from model_export.labels import polygon_mask
from service.postprocess import PostprocessConfig, decode_grasps
from service.preprocess import PreprocessConfig, choose_crop

PRE = PreprocessConfig(input_size=128)
POST = PostprocessConfig()
AFFINES = [
    (0.0, 1.0, (0.0, 0.0), False),
    (math.radians(90), 1.0, (0.0, 0.0), False),
    (math.radians(-137), 1.15, (6.0, -4.0), False),
    (math.radians(33), 0.85, (-8.0, 5.0), False),
    (0.0, 1.0, (0.0, 0.0), True),
    (math.radians(-61), 1.0, (5.0, 3.0), True),
]


@pytest.fixture
def one_grasp_sample(tmp_path, writers):
    """A box scene keeping only its central positive, so decoding has a single answer."""
    writers.write_cornell(tmp_path, 1, seed=5)
    sample = load_dataset(tmp_path)[0]
    return replace(sample, positives=sample.positives[1:2])


@pytest.mark.parametrize("angle, zoom, shift, mirrored", AFFINES)
def test_decoding_the_augmented_labels_gives_the_transformed_rectangle(one_grasp_sample, angle, zoom, shift, mirrored):
    crop = choose_crop(np.zeros((120, 160), np.float32), PRE, 474.0)
    centre = (crop.x0 + (crop.size - 1) / 2, crop.y0 + (crop.size - 1) / 2)
    matrix = affine_about(centre, angle, zoom, shift, mirrored)
    example = make_example(one_grasp_sample, "rgbd", PRE, lambda c: matrix)
    expected = one_grasp_sample.positives[0].transformed(matrix).mapped(crop.frame_to_model)
    (grasp,) = decode_grasps(*target_maps(example, POST)[:4], POST, top_k=1)
    u, v = expected.centre
    assert math.hypot(grasp.u - u, grasp.v - v) <= 1.5
    assert angle_difference(grasp.angle, expected.angle) < math.radians(2)
    assert grasp.width_px == pytest.approx(expected.opening, abs=1.0)
    original = one_grasp_sample.positives[0]
    mirrored_angle = -original.angle if mirrored else original.angle  # a mirror turns the grasp the other way
    assert angle_difference(expected.angle, mirrored_angle + angle) < 1e-9  # turning the image turns the grasp
    assert expected.opening == pytest.approx(original.opening * zoom * crop.scale)


@pytest.mark.parametrize("angle, zoom, shift, mirrored", AFFINES)
def test_augmented_depth_and_colour_stay_under_the_transformed_box(tmp_path, writers, angle, zoom, shift, mirrored):
    scene = writers.box_scene(np.random.default_rng(2))
    writers.write_cornell(tmp_path, 1, seed=2)
    sample = load_dataset(tmp_path)[0]
    crop = choose_crop(np.zeros((120, 160), np.float32), PRE, 474.0)
    centre = (crop.x0 + (crop.size - 1) / 2, crop.y0 + (crop.size - 1) / 2)
    matrix = affine_about(centre, angle, zoom, shift, mirrored)
    example = make_example(sample, "rgbd", PRE, lambda c: matrix)
    expected = polygon_mask(scene.box.transformed(matrix).mapped(crop.frame_to_model), PRE.input_size)
    raised = example.input[3] < 0.5  # the box top is nearer than the table: low normalised depth
    red = (example.input[0] > 0.72) & (example.input[1] < 0.4)
    for observed in (raised, red):
        iou = (observed & expected).sum() / (observed | expected).sum()
        assert iou > 0.8


def test_random_affines_are_reproducible_and_cover_any_rotation():
    crop = choose_crop(np.zeros((120, 160), np.float32), PRE, 474.0)
    cfg = AugmentConfig()
    a = [random_affine(np.random.default_rng([0, 1, i]), cfg, crop) for i in range(200)]
    b = [random_affine(np.random.default_rng([0, 1, i]), cfg, crop) for i in range(200)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    turns = [math.degrees(math.atan2(-m[1, 0], m[0, 0])) for m in a]
    assert min(turns) < -150 and max(turns) > 150


def test_mirroring_reflects_about_half_the_frames_only_when_asked():
    crop = choose_crop(np.zeros((120, 160), np.float32), PRE, 474.0)
    centre = (crop.x0 + (crop.size - 1) / 2, crop.y0 + (crop.size - 1) / 2)
    reflected = affine_about(centre, 0.0, 1.0, (0.0, 0.0), mirrored=True)
    assert reflected @ np.array([centre[0] - 10, centre[1] + 3, 1]) == pytest.approx([centre[0] + 10, centre[1] + 3])
    for mirror, low, high in ((False, 0, 0), (True, 80, 120)):
        cfg = AugmentConfig(mirror=mirror)
        dets = [np.linalg.det(random_affine(np.random.default_rng([3, i]), cfg, crop)[:, :2]) for i in range(200)]
        assert low <= sum(d < 0 for d in dets) <= high
    plain = [random_affine(np.random.default_rng([3, i]), AugmentConfig(), crop) for i in range(20)]
    flipped = [random_affine(np.random.default_rng([3, i]), AugmentConfig(mirror=True), crop) for i in range(20)]
    for a, b in zip(plain, flipped, strict=True):  # the same turn, zoom and shift: mirroring only adds a reflection
        assert np.allclose(np.abs(a[:, :2]), np.abs(b[:, :2]))
