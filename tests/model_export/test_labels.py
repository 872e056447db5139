import math

import numpy as np
import pytest

from model_export.grasp import GraspRectangle
from model_export.labels import grasp_maps, polygon_mask


def test_q_covers_only_the_middle_third_along_the_opening():
    r = GraspRectangle.from_grasp(50, 50, 0.0, 60, 12)  # opening along u from 20 to 80
    q = grasp_maps([r], [0.4], [], 100).q
    rows, cols = np.nonzero(q)
    assert cols.min() == 40 and cols.max() == 60  # middle third: u in [40, 60]
    assert rows.min() == 44 and rows.max() == 56  # full jaw: v in [44, 56]
    assert q[50, 30] == 0 and q[50, 70] == 0  # inside the rectangle but outside its middle third


def test_angle_and_width_are_painted_on_the_q_pixels_only():
    angle = 0.6
    r = GraspRectangle.from_grasp(50, 50, angle, 75, 20)
    t = grasp_maps([r], [0.5], [], 100)
    on = t.q > 0
    assert np.allclose(t.cos2[on], math.cos(2 * angle)) and np.allclose(t.sin2[on], math.sin(2 * angle))
    assert np.allclose(t.width[on], 0.5)
    assert not t.cos2[~on].any() and not t.sin2[~on].any() and not t.width[~on].any()


def test_width_is_clipped_to_the_width_maps_range():
    t = grasp_maps([GraspRectangle.from_grasp(100, 100, 0.0, 240, 10)], [1.6], [], 200)
    assert t.width[t.q > 0].max() == pytest.approx(1.0)


def test_mask_area_matches_the_rectangle_area():
    r = GraspRectangle.from_grasp(64.3, 60.7, 0.35, 40, 16)
    assert polygon_mask(r, 128).sum() == pytest.approx(r.area(), rel=0.1)


def test_where_positives_overlap_the_grasp_centred_nearest_labels_the_pixel():
    a = GraspRectangle.from_grasp(50, 50, 0.0, 60, 20)
    b = GraspRectangle.from_grasp(55.5, 50, 1.0, 60, 20)
    t = grasp_maps([a, b], [0.3, 0.8], [], 100)
    assert t.cos2[50, 50] == pytest.approx(1.0) and t.width[50, 50] == pytest.approx(0.3)  # a's own centre
    assert t.width[50, 56] == pytest.approx(0.8) and t.cos2[50, 56] == pytest.approx(math.cos(2.0))  # b's centre
    again = grasp_maps([b, a], [0.8, 0.3], [], 100)  # the order of the labels does not matter
    assert np.array_equal(t.width, again.width) and np.array_equal(t.q, again.q)


def test_negatives_are_explicit_zeros_and_untested_pixels_near_objects_weigh_less():
    positive = GraspRectangle.from_grasp(30, 50, 0.0, 30, 10)
    negative = GraspRectangle.from_grasp(70, 50, 0.0, 30, 10)
    near = np.zeros((100, 100), bool)
    near[30:70, 10:90] = True
    t = grasp_maps([positive], [0.4], [negative], 100, near, unlabelled_weight=0.1)
    assert t.q[50, 30] == 1 and t.weight[50, 30] == 1  # tested and held
    assert t.q[50, 70] == 0 and t.weight[50, 70] == 1  # tested and failed: a certain zero
    assert t.q[35, 50] == 0 and t.weight[35, 50] == pytest.approx(0.1)  # untested, beside the object
    assert t.q[90, 90] == 0 and t.weight[90, 90] == 1  # bare table far from any object: a certain zero
    everywhere = grasp_maps([positive], [0.4], [negative], 100, None, unlabelled_weight=0.1)
    assert everywhere.weight[90, 90] == pytest.approx(0.1)  # no mask: every untested pixel is uncertain


def test_a_pixel_among_failures_reads_lower_under_the_mean_target_than_one_among_successes():
    held = GraspRectangle.from_grasp(50, 50, 0.0, 60, 20)
    failed = [GraspRectangle.from_grasp(50, 50, a, 60, 20) for a in (0.5, 1.0, 1.5)]  # three more tried there
    alone = GraspRectangle.from_grasp(50, 150, 0.0, 60, 20)  # held, nothing else tried there
    any_ = grasp_maps([held, alone], [0.3, 0.3], failed, 200)
    mean = grasp_maps([held, alone], [0.3, 0.3], failed, 200, q_target="mean")
    assert any_.q[50, 50] == 1 and any_.q[150, 50] == 1  # the paper's labels cannot tell them apart
    assert mean.q[50, 50] == pytest.approx(0.25) and mean.q[150, 50] == 1  # one of the four held
    assert np.array_equal(mean.cos2, any_.cos2) and np.array_equal(mean.weight, any_.weight)


def test_an_unknown_q_target_is_refused():
    with pytest.raises(ValueError, match="q_target"):
        grasp_maps([], [], [], 10, q_target="max")


def test_the_robust_target_rates_a_pixel_by_its_most_robust_grasp_and_takes_that_grasps_angle():
    fragile = GraspRectangle.from_grasp(50, 50, 0.0, 60, 20)  # held once, then failed under perturbation
    sturdy = GraspRectangle.from_grasp(53.5, 50, 1.0, 60, 20)  # held every time; centred farther from (50, 50)
    alone = GraspRectangle.from_grasp(50, 150, 0.0, 60, 20)
    failed = [GraspRectangle.from_grasp(50, 100, 0.0, 60, 20)]
    t = grasp_maps([fragile, sturdy, alone], [0.3, 0.8, 0.5], failed, 200, q_target="robust",
                   robust=[1 / 3, 1.0, 2 / 3])
    assert t.q[50, 50] == pytest.approx(1.0) and t.cos2[50, 50] == pytest.approx(math.cos(2.0))  # sturdy's
    assert t.width[50, 50] == pytest.approx(0.8)
    assert t.q[150, 50] == pytest.approx(2 / 3) and t.q[100, 50] == 0  # alone's own share; a failure stays 0
    fully = grasp_maps([fragile, sturdy, alone], [0.3, 0.8, 0.5], failed, 200, q_target="robust",
                       robust=[1.0, 1.0, 1.0])
    any_ = grasp_maps([fragile, sturdy, alone], [0.3, 0.8, 0.5], failed, 200)
    for name in ("q", "cos2", "sin2", "width", "weight"):  # every grasp robust: the paper's labels
        assert np.array_equal(getattr(fully, name), getattr(any_, name))


def test_the_robust_target_needs_a_robustness_per_positive():
    r = GraspRectangle.from_grasp(50, 50, 0.0, 60, 20)
    with pytest.raises(ValueError, match="robust"):
        grasp_maps([r], [0.3], [], 100, q_target="robust")
    with pytest.raises(ValueError, match="robust"):
        grasp_maps([r], [0.3], [], 100, q_target="robust", robust=[1.0, 0.5])
