import math

import numpy as np
import pytest

from model_export.grasp import GraspRectangle, angle_difference, grasp_matches
from service.postprocess import PixelGrasp


def rect(points):
    return GraspRectangle(np.array(points, dtype=float))


def test_angle_is_measured_from_plus_u_towards_minus_v():
    assert rect([[0, 0], [10, 0], [10, 5], [0, 5]]).angle == pytest.approx(0.0)
    assert rect([[0, 10], [10, 0], [15, 5], [5, 15]]).angle == pytest.approx(math.pi / 4)  # up-right on screen
    assert rect([[0, 0], [10, 10], [5, 15], [-5, 5]]).angle == pytest.approx(-math.pi / 4)  # down-right


def test_angle_wraps_to_half_open_interval():
    up = rect([[0, 10], [0, 0], [5, 0], [5, 10]])  # corner0 -> corner1 points to -v: pi/2, same grasp as -pi/2
    assert up.angle == pytest.approx(-math.pi / 2)
    reversed_axis = rect([[10, 0], [0, 0], [0, 5], [10, 5]])
    assert reversed_axis.angle == pytest.approx(0.0)


def test_opening_is_corner0_to_corner1_and_jaw_is_corner1_to_corner2():
    r = rect([[0, 0], [30, 0], [30, 8], [0, 8]])
    assert (r.opening, r.jaw, r.centre) == (30.0, 8.0, (15.0, 4.0))


@pytest.mark.parametrize("angle", [-math.pi / 2, -1.0, 0.0, 0.4, 1.5])
def test_from_grasp_round_trips_centre_angle_opening_jaw(angle):
    r = GraspRectangle.from_grasp(40.5, 22.25, angle, 37.0, 11.0)
    assert r.centre == pytest.approx((40.5, 22.25))
    assert r.angle == pytest.approx(angle)
    assert (r.opening, r.jaw) == pytest.approx((37.0, 11.0))


def test_pixel_grasp_round_trip_uses_half_the_opening_as_jaw():
    g = PixelGrasp(u=10.0, v=20.0, angle=0.3, width_px=40.0, quality=0.9)
    r = GraspRectangle.from_pixel_grasp(g)
    assert r.jaw == pytest.approx(20.0)
    back = r.to_pixel_grasp(quality=0.9)
    assert (back.u, back.v, back.angle, back.width_px) == pytest.approx((10.0, 20.0, 0.3, 40.0))


def test_iou_of_identical_disjoint_and_shifted_rectangles():
    a = GraspRectangle.from_grasp(50, 50, 0.0, 20, 10)
    assert a.iou(a) == pytest.approx(1.0, abs=1e-6)
    assert a.iou(GraspRectangle.from_grasp(200, 50, 0.0, 20, 10)) == 0.0
    half = GraspRectangle.from_grasp(60, 50, 0.0, 20, 10)  # overlaps by half its opening
    assert a.iou(half) == pytest.approx(1 / 3, abs=1e-6)
    assert a.iou(GraspRectangle(a.points[::-1])) == pytest.approx(1.0, abs=1e-6)  # winding does not matter


def test_angle_difference_is_modulo_pi():
    assert angle_difference(math.pi / 2 - 0.1, -math.pi / 2 + 0.1) == pytest.approx(0.2)
    assert angle_difference(0.0, math.pi / 2) == pytest.approx(math.pi / 2)


def test_rectangle_metric_needs_both_iou_and_angle():
    truth = GraspRectangle.from_grasp(50, 50, 0.0, 40, 20)
    assert grasp_matches(GraspRectangle.from_grasp(52, 50, math.radians(25), 40, 20), [truth])
    assert not grasp_matches(GraspRectangle.from_grasp(50, 50, math.radians(35), 40, 20), [truth])
    assert not grasp_matches(GraspRectangle.from_grasp(85, 50, 0.0, 40, 20), [truth])
    assert grasp_matches(GraspRectangle.from_grasp(50, 50, math.pi / 2 - 0.05, 40, 20),
                         [GraspRectangle.from_grasp(50, 50, -math.pi / 2 + 0.05, 40, 20)])
