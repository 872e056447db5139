import math

import numpy as np
import pytest

from model_export.grasp import GraspRectangle
from model_export.labels import grasp_maps, polygon_mask


def test_q_covers_only_the_middle_third_along_the_opening():
    r = GraspRectangle.from_grasp(50, 50, 0.0, 60, 12)  # opening along u from 20 to 80
    q, _, _, _ = grasp_maps([r], 100)
    rows, cols = np.nonzero(q)
    assert cols.min() == 40 and cols.max() == 60  # middle third: u in [40, 60]
    assert rows.min() == 44 and rows.max() == 56  # full jaw: v in [44, 56]
    assert q[50, 30] == 0 and q[50, 70] == 0  # inside the rectangle but outside its middle third


def test_angle_and_width_are_painted_on_the_q_pixels_only():
    angle = 0.6
    r = GraspRectangle.from_grasp(50, 50, angle, 75, 20)
    q, cos2, sin2, width = grasp_maps([r], 100)
    on = q > 0
    assert np.allclose(cos2[on], math.cos(2 * angle)) and np.allclose(sin2[on], math.sin(2 * angle))
    assert np.allclose(width[on], 0.5)
    assert not cos2[~on].any() and not sin2[~on].any() and not width[~on].any()


def test_width_is_clipped_to_150_px_before_scaling():
    q, _, _, width = grasp_maps([GraspRectangle.from_grasp(100, 100, 0.0, 240, 10)], 200)
    assert width[q > 0].max() == pytest.approx(1.0)


def test_mask_area_matches_the_rectangle_area():
    r = GraspRectangle.from_grasp(64.3, 60.7, 0.35, 40, 16)
    assert polygon_mask(r, 128).sum() == pytest.approx(r.area(), rel=0.1)


def test_later_rectangles_overwrite_earlier_ones():
    a = GraspRectangle.from_grasp(50, 50, 0.0, 60, 20)
    b = GraspRectangle.from_grasp(50, 50, 1.0, 60, 20)
    _, cos2, _, _ = grasp_maps([a, b], 100)
    assert cos2[50, 50] == pytest.approx(math.cos(2.0))
