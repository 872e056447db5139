"""The metric view: the same scene gives the same model input at any height and with any camera, and a width map
in metres decodes to the same opening everywhere."""
from dataclasses import replace
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from service.geometry import Pinhole
from service.gripper import DEFAULT as PANDA
from service.manifest import Manifest
from service.pipeline import Frame, frame_grasps
from service.postprocess import PostprocessConfig
from service.preprocess import (
    NoValidDepth,
    PreprocessConfig,
    choose_crop,
    crop_resize,
    pad_mask,
    preprocess,
    preprocess_view,
)

PRE = PreprocessConfig(kind="metric")
POST = PostprocessConfig(width_max_m=0.10)
CAMERAS = [(640, 480, 474.0), (1280, 720, 615.0), (1280, 720, 920.0)]
HEIGHTS = [0.30, 0.45, 0.60, 0.80]
BOX = (0.04, 0.10, 0.03)  # short side, long side, height in metres
SUPERSAMPLE = 4


def box_frame(height_m: float, width: int, rows: int, fx: float, angle: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Top-down depth (each pixel the mean of 4 x 4 rays, as a sensor mixes depths at edges) and RGB of a box."""
    fy, cx, cy = fx * 471 / 474, width / 2, rows / 2
    sub = (np.arange(width * SUPERSAMPLE) + 0.5) / SUPERSAMPLE - 0.5
    subv = (np.arange(rows * SUPERSAMPLE) + 0.5) / SUPERSAMPLE - 0.5
    top = height_m - BOX[2]
    x = (sub[None, :] - cx) * top / fx
    y = (subv[:, None] - cy) * top / fy
    along, across = x * np.cos(angle) + y * np.sin(angle), -x * np.sin(angle) + y * np.cos(angle)
    inside = (np.abs(across) <= BOX[0] / 2) & (np.abs(along) <= BOX[1] / 2)
    depth = np.where(inside, top, height_m).astype(np.float32)
    depth = depth.reshape(rows, SUPERSAMPLE, width, SUPERSAMPLE).mean(axis=(1, 3))
    share = inside.reshape(rows, SUPERSAMPLE, width, SUPERSAMPLE).mean(axis=(1, 3))
    rgb = np.full((rows, width, 3), 170, np.float32)
    rgb += share[..., None] * (np.array([200, 40, 40], np.float32) - 170)
    return depth.astype(np.float32), rgb.astype(np.uint8)


def model_input(height_m: float, width: int, rows: int, fx: float, roi=None):
    depth, rgb = box_frame(height_m, width, rows, fx)
    crop = choose_crop(depth, PRE, (fx + fx * 471 / 474) / 2, roi)
    return preprocess(depth, rgb, "rgbd", PRE, crop), crop, depth


def test_the_input_is_the_same_at_any_height_and_with_any_camera():
    areas, reliefs = [], []
    for width, rows, fx in CAMERAS:
        for h in HEIGHTS:
            x, crop, _ = model_input(h, width, rows, fx)
            assert crop.z_ref == pytest.approx(h, abs=0.002)
            silhouette = x[-1] > 0.5 * BOX[2] / PRE.relief_scale_m
            areas.append(silhouette.sum())
            core = cv2.erode(silhouette.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
            reliefs.append(float(np.median(x[-1][core])) * PRE.relief_scale_m)
    areas = np.array(areas, float)
    assert np.abs(areas / areas.mean() - 1).max() <= 0.03, areas
    assert np.abs(np.array(reliefs) - BOX[2]).max() <= 0.002, reliefs
    expected = BOX[0] * BOX[1] * PRE.model_px_per_m**2 * (1 / (1 - BOX[2] / 0.45))  # at a typical height
    assert areas.mean() == pytest.approx(expected, rel=0.15)


def test_a_crop_beyond_the_frame_is_padded_not_squeezed():
    x, crop, _ = model_input(0.20, 640, 480, 474.0)  # 0.25 m at 20 cm is 593 px: more than the 480 rows
    assert crop.size > 480 and crop.y0 < 0
    assert np.abs(x[-1][0]).max() < 1e-3 and x[:3, 0].max() == 0.0  # the pad reads as the reference plane, black RGB


def test_no_reading_near_the_centre_or_a_scene_too_far_is_refused():
    depth = np.zeros((480, 640), np.float32)
    depth[:, :20] = 0.5
    with pytest.raises(NoValidDepth):
        choose_crop(depth, PRE, 474.0)
    with pytest.raises(NoValidDepth):
        choose_crop(np.full((480, 640), 500.0, np.float32), PRE, 474.0)


def grasp_at_centre(width_m: float, height_m: float, width: int, rows: int, fx: float, roi=None, angle: float = 0.0,
                    post: PostprocessConfig = POST) -> dict:
    """A perfect metric width map (constant `width_m`) with its Q peak on the box, through the service's decoding."""
    depth, rgb = box_frame(height_m, width, rows, fx)
    crop = choose_crop(depth, PRE, (fx + fx * 471 / 474) / 2, roi)
    _, view = preprocess_view(depth, rgb, "rgbd", PRE, crop)
    size = PRE.input_size
    q = np.zeros((1, 1, size, size), np.float32)
    q[0, 0, size // 2, size // 2] = 1.0
    outputs = {"q": q, "cos2": np.full_like(q, np.cos(2 * angle)), "sin2": np.full_like(q, np.sin(2 * angle)),
               "width": np.full_like(q, width_m / post.width_max_m)}
    manifest = Manifest(name="m", mode="rgbd", onnx_file="m.onnx", sha256="0", preprocess=PRE, postprocess=post)
    options = SimpleNamespace(workspace=None, table_z=None, max_width_m=None, top_k=1, min_quality=0.0, roi=roi,
                              gripper=None, drop_invalid=False)
    frame = Frame(depth, None, Pinhole(fx, fx * 471 / 474, width / 2, rows / 2), None, SimpleNamespace(options=options))
    _, (g,) = frame_grasps(outputs, SimpleNamespace(manifest=manifest), view, frame, PANDA, 5)
    return g


@pytest.mark.parametrize("roi", [None, (200, 140, 240, 200)])
@pytest.mark.parametrize("width_m", [0.03, 0.05, 0.08])
def test_a_width_map_in_metres_decodes_to_those_metres_everywhere(width_m, roi):
    for width, rows, fx in CAMERAS:
        for h in HEIGHTS:
            g = grasp_at_centre(width_m, h, width, rows, fx, roi)
            assert g["robot"]["width_m"] == pytest.approx(width_m, abs=0.001), (width, fx, h)
            z = g["camera"]["z"]
            assert g["pixel"]["width_px"] == pytest.approx(width_m * fx / z, rel=0.01)


@pytest.mark.parametrize("with_roi", [False, True])
def test_a_measured_opening_is_the_box_chord_at_any_height_and_with_any_camera(with_roi):
    measured = replace(POST, measure_width=True)
    across = np.pi / 2 - 0.5  # the closing axis along the box's short side (box_frame turns it by 0.5 rad)
    for width, rows, fx in CAMERAS:
        roi = (width // 2 - 120, rows // 2 - 100, 240, 200) if with_roi else None  # a roi around the box
        for h in HEIGHTS:
            g = grasp_at_centre(0.07, h, width, rows, fx, roi, angle=across, post=measured)  # the map says 7 cm
            assert g["robot"]["width_m"] == pytest.approx(BOX[0], abs=0.002), (width, fx, h)


@pytest.mark.parametrize("roi", [None, (100, 80, 200, 150), (300, 200, 40, 40)])
def test_the_whole_view_keeps_the_metric_scale_and_covers_the_frame_or_roi(roi):
    depth, _ = box_frame(0.45, 640, 480, 474.0)
    focal = (474.0 + 471.0) / 2
    square = choose_crop(depth, PRE, focal)
    whole = choose_crop(depth, PRE, focal, roi, whole=True)
    assert whole.out_size % 16 == 0 and whole.scale == pytest.approx(square.scale, rel=0.01)
    wanted = 640 if roi is None else max(roi[2], roi[3], square.size)
    assert whole.size >= wanted


def test_the_whole_view_of_a_4_3_frame_is_a_rectangle_at_the_square_s_scale():
    depth, rgb = box_frame(0.45, 640, 480, 474.0)
    focal = (474.0 + 471.0) / 2
    square, whole = choose_crop(depth, PRE, focal), choose_crop(depth, PRE, focal, whole=True)
    assert whole.out_width % 16 == 0 and whole.out_height % 16 == 0
    assert whole.out_height / whole.out_width == pytest.approx(0.75, abs=0.03)
    assert whole.scale == pytest.approx(square.scale, rel=0.01)
    assert whole.width >= 640 and whole.height >= 480 and (whole.out_height - 16) / whole.scale < 480  # no more
    x = preprocess(depth, rgb, "rgbd", PRE, whole)
    assert x.shape == (4, whole.out_height, whole.out_width)


def test_an_roi_wider_than_one_metric_square_is_a_rectangle_as_tall_as_the_square():
    depth, _ = box_frame(0.45, 640, 480, 474.0)
    focal = (474.0 + 471.0) / 2
    square = choose_crop(depth, PRE, focal)
    whole = choose_crop(depth, PRE, focal, (20, 210, 600, 60), whole=True)
    assert whole.width >= 600 and whole.height >= square.size and whole.out_height < whole.out_width
    assert whole.out_height == pytest.approx(square.out_size, abs=16)


def test_the_whole_view_resamples_both_axes_at_its_one_scale():
    """A ramp of frame coordinates resampled into the rectangle reads, at every model pixel inside the frame, the
    frame pixel its mapping names: a resize to the rectangle's shape would scale the rows apart from the columns."""
    depth, _ = box_frame(0.45, 640, 480, 474.0)
    whole = choose_crop(depth, PRE, (474.0 + 471.0) / 2, whole=True)
    v, u = np.mgrid[0:480, 0:640].astype(np.float32)
    rows, cols = np.arange(whole.out_height), np.arange(whole.out_width)
    frame_u, _ = whole.model_to_frame(cols, 0)
    _, frame_v = whole.model_to_frame(0, rows)
    inside_u, inside_v = (frame_u >= 0) & (frame_u <= 639), (frame_v >= 0) & (frame_v <= 479)
    assert np.abs(crop_resize(u, whole)[whole.out_height // 2, inside_u] - frame_u[inside_u]).max() < 0.01
    assert np.abs(crop_resize(v, whole)[inside_v, whole.out_width // 2] - frame_v[inside_v]).max() < 0.01


def test_the_whole_view_pads_only_what_lies_beyond_the_frame():
    depth, rgb = box_frame(0.45, 640, 480, 474.0)
    whole = choose_crop(depth, PRE, (474.0 + 471.0) / 2, whole=True)
    pad = pad_mask(whole, depth.shape)
    v, u = np.mgrid[0:whole.out_height, 0:whole.out_width]
    frame_u, frame_v = whole.model_to_frame(u, v)
    beyond = (frame_u < -0.5) | (frame_u > 639.5) | (frame_v < -0.5) | (frame_v > 479.5)
    assert np.array_equal(pad, beyond)
    assert pad.mean() < 0.05  # a square of the frame's width would pad a quarter
    x, view = preprocess_view(depth, rgb, "rgbd", PRE, whole)
    assert not view.seen[pad].any() and view.seen[~pad].mean() > 0.99  # all but a row at the edge, half pad
    assert np.abs(x[-1][pad]).max() < 1e-3  # the pad reads as the support
