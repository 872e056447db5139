"""Relief that belongs to the scene, not to an object a hand can pick: a bin's walls, a tray's rim, a wall or a
fixture running across the view.

A bin's rim, seen from above, is a closed 1-2 cm chord standing well above the bin's floor — exactly what the
network rates as a good grasp — yet no robot lifts a bin by its rim. Two signs tell such relief from an object,
read in the model's view (heights above the support, model pixels):

- it encloses support wider than twice the gripper's opening: a container more than a hand lifts by its rim (a
  mug's rim, or a ring a little wider than the hand opens, encloses less and stays an object);
- it runs out of what was seen at two separate places (the view's edge, the frame's edge): a wall crossing the
  view, a bin's corner. An object cut by the view's edge leaves it once.

A part is a connected piece of relief, so an object leaning on a wall is read as part of the wall (no grasp is
offered on it: the safe side), and an object longer than the view, seen crossing it, reads as a wall too. No FastAPI
or onnxruntime here.
"""

from __future__ import annotations

import cv2
import numpy as np

RELIEF_M = 0.01  # what stands this far above the support is relief (the walls' rule reads no lower)
BORDER_PX = 4  # what lies this close to the view's or the frame's edge runs out of what was seen (the frame's
# last pixels blur into its padding)
ENCLOSING_SPANS = 2.0  # a hole wider than this many gripper openings makes its part a container's wall
SAME_EXIT_PX = 12  # two places a part leaves the view, closer than this along the edge, are one place


def wall_mask(height_m: np.ndarray, in_frame: np.ndarray, span_px: float) -> np.ndarray:
    """Map pixels on a wall (module docstring): parts of the relief that enclose support wider than ENCLOSING_SPANS
    times `span_px` (the gripper's largest opening in model pixels) or leave what was seen (`in_frame`: not
    padding) at two places."""
    relief = height_m > RELIEF_M
    parts = relief.astype(np.uint8)  # a part: a connected piece of relief
    count, labels = cv2.connectedComponents(parts, connectivity=8)
    if count <= 1:
        return np.zeros_like(relief)
    walls = np.zeros(count, bool)
    walls[_enclosing(parts, labels, ENCLOSING_SPANS * span_px)] = True
    walls[_leaving_twice(labels, in_frame)] = True
    walls[0] = False
    return walls[labels]


def _enclosing(parts: np.ndarray, labels: np.ndarray, span_px: float) -> list[int]:
    """Labels of the parts with a hole wider than `span_px` across its narrowest side (and larger than a square of
    that side: a long thin gap between two parts encloses nothing)."""
    contours, hierarchy = cv2.findContours(parts, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    found = []
    for contour, (_, _, _, parent) in zip(contours, hierarchy[0] if hierarchy is not None else [], strict=True):
        if parent >= 0 and cv2.contourArea(contour) > span_px**2 and min(cv2.minAreaRect(contour)[1]) > span_px:
            col, row = contours[parent][0][0]
            found.append(int(labels[row, col]))
    return found


def _leaving_twice(labels: np.ndarray, in_frame: np.ndarray) -> list[int]:
    """Labels of the parts that reach the edge of what was seen at two places at least SAME_EXIT_PX apart."""
    outside = np.pad(~in_frame, 1, constant_values=True).astype(np.uint8)
    kernel = np.ones((2 * BORDER_PX + 1, 2 * BORDER_PX + 1), np.uint8)
    band = cv2.dilate(outside, kernel)[1:-1, 1:-1].astype(bool) & in_frame
    found = []
    merge = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (SAME_EXIT_PX, SAME_EXIT_PX))
    for label in np.unique(labels[band]):
        if label == 0:
            continue
        exits = cv2.dilate(((labels == label) & band).astype(np.uint8), merge)
        if cv2.connectedComponents(exits, connectivity=8)[0] - 1 >= 2:
            found.append(int(label))
    return found
