"""The finger rule on a drawn relief: a finger's place taken by a taller part of the grasped object itself (a mug
lying on its side, grasped across its handle next to the body) is a collision, as a neighbour's would be."""

from types import SimpleNamespace

import numpy as np
import pytest

from service.executable import finger_reason
from service.gripper import PANDA

PX_PER_M = 1 / 0.00082  # the metric view's scale
BODY_M, HANDLE_M = 0.08, 0.04


def lying_mug() -> SimpleNamespace:
    """Heights of a view: the body (8 cm high) over rows 40-119, its handle (4 cm high, 4 cm along u) below it."""
    height = np.zeros((240, 300))
    height[40:120, 100:200] = BODY_M
    height[120:160, 126:175] = HANDLE_M
    return SimpleNamespace(height_m=height, seen=np.ones_like(height, bool))


@pytest.mark.parametrize(("row", "reason"), [(126, "collision"), (148, None)])
def test_a_finger_over_the_grasped_objects_taller_part_collides(row, reason):
    level = HANDLE_M - PANDA.jaw_reach_m
    assert finger_reason(lying_mug(), 150.0, row, 0.0, 49.0, level, PANDA, PX_PER_M, HANDLE_M) == reason
