"""The true chord the `widths` command scores width_m against."""
import math

import pytest

from sim_harness.widths import Case, chord


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0])
def test_a_box_grasped_across_its_short_side_has_the_short_side_as_chord(yaw):
    box = Case("box", 0.03, 0.09, yaw, (0.01, -0.02))
    inside, length = chord(box, 0.01, -0.02, yaw)
    assert inside and length == pytest.approx(0.03)
    inside, length = chord(box, 0.01, -0.02, yaw + math.pi / 2)
    assert length == pytest.approx(0.09)  # along the long side
    assert chord(box, 0.01, -0.02, yaw + math.radians(30))[1] == pytest.approx(0.03 / math.cos(math.radians(30)))


def test_a_cylinder_chord_shrinks_off_centre_and_a_miss_is_off_the_object():
    cylinder = Case("cylinder", 0.04, 0.04, 0.0, (0.0, 0.0))
    assert chord(cylinder, 0.0, 0.0, 1.0) == (True, pytest.approx(0.04))
    assert chord(cylinder, 0.0, 0.01, 0.0)[1] == pytest.approx(2 * math.sqrt(0.02**2 - 0.01**2))
    inside, length = chord(cylinder, 0.05, 0.0, math.pi / 2)
    assert not inside and length == 0.0
