"""The finger rule on a drawn relief: a finger's place taken by a part of the grasped object itself that stands too
high for the finger to go down (a mug lying on its side grasped across its handle next to the body; a dart grasped
across its shaft next to its fins) is a collision, as a neighbour's would be."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from service.executable import finger_reason
from service.gripper import PANDA

PX_PER_M = 1 / 0.00082  # the metric view's scale
BODY_M, HANDLE_M = 0.08, 0.04


def seen_view(height: np.ndarray) -> SimpleNamespace:
    """What `finger_reason` reads of a view: its heights, every pixel seen."""
    return SimpleNamespace(height_m=height, seen=np.ones_like(height, bool))


def lying_mug() -> SimpleNamespace:
    """Heights of a view: the body (8 cm high) over rows 40-119, its handle (4 cm high, 4 cm along u) below it."""
    height = np.zeros((240, 300))
    height[40:120, 100:200] = BODY_M
    height[120:160, 126:175] = HANDLE_M
    return seen_view(height)


@pytest.mark.parametrize(("row", "reason"), [(126, "collision"), (148, None)])
def test_a_finger_over_the_grasped_objects_taller_part_collides(row, reason):
    level = HANDLE_M - PANDA.jaw_reach_m
    assert finger_reason(lying_mug(), 150.0, row, 0.0, 49.0, level, PANDA, PX_PER_M, HANDLE_M) == reason


SHAFT_M, FINS_M = 0.010, 0.009


def dart() -> SimpleNamespace:
    """A dart lying on the table: a shaft 10 mm high and 8 px wide along u (rows 96-103) from column 60 to 200, and
    fins 9 mm high and 40 px across at its end (columns 200-229)."""
    height = np.zeros((200, 300))
    height[96:104, 60:200] = SHAFT_M
    height[80:120, 200:230] = FINS_M
    return seen_view(height)


@pytest.mark.parametrize(("col", "reason"), [(196, "collision"), (120, None)])
def test_a_finger_on_the_grasped_objects_own_part_next_to_a_thin_shaft_collides(col, reason):
    """Grasped across the shaft 4 px from the fins, each finger (24 px wide) comes down on them, 1 mm below the
    shaft's top: it stops 5 mm above the pads' level and the pads meet the shaft above its middle, which squeezes
    the object out; across the middle of the shaft both fingers go down beside it."""
    level = max(SHAFT_M - PANDA.jaw_reach_m, 0.004)
    assert finger_reason(dart(), float(col), 99.5, math.pi / 2, 8.0, level, PANDA, PX_PER_M, SHAFT_M) == reason
