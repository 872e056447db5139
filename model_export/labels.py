"""Training targets: the four maps the network learns and the weight of each pixel in the Q loss.

Q = 1 on the middle third of each positive rectangle along its opening (paper, GG-CNN) and an explicit 0 on the
middle third of each tested failure, or, with `q_target="mean"`, the share of the tested grasps covering a pixel
that held, or, with `q_target="robust"`, the best robustness (the share of its perturbed re-executions that held,
`sim_harness robust-labels`) of the positives covering it; cos 2phi, sin 2phi and width are painted on the positive
pixels only (their losses are taken there alone). The width value is given per rectangle in units of the width map
(the chord over `width_max_m` for metric models, the opening over `width_scale_px` for paper ones), so target and
decoder share one scale. Where positives overlap, a pixel takes the angle and width of the most robust of them
(every positive counts as fully robust unless the target is "robust"), and among those of the grasp whose centre
is nearest (ties: the first): what the network is asked at a pixel is the best grasp centred there, a function of
the shape, not of label order (with two perpendicular answers at one pixel cos 2phi would average to nothing, and
the narrowest-wins rule of an earlier version taught the short chords of corner grasps as the width of a whole
box).

Weighting: a pixel no grasp was tested at is not a certain failure. Tested pixels (positive or negative) weigh 1;
untested pixels on or near an object (`near`, None = everywhere) weigh `unlabelled_weight`; untested pixels far
from every object (bare table: nothing to close on) stay certain zeros with weight 1. Rectangles must already be
in the maps' pixel space.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from model_export.grasp import GraspRectangle

Q_TARGETS = ("any", "mean", "robust")
SUBPIXEL_BITS = 4  # fillPoly fixed-point precision: corners are placed to 1/16 px


@dataclass(frozen=True)
class Targets:
    q: np.ndarray
    cos2: np.ndarray
    sin2: np.ndarray
    width: np.ndarray
    weight: np.ndarray  # per-pixel weight of the Q loss


def grasp_maps(positives: list[GraspRectangle], widths: list[float], negatives: list[GraspRectangle], size: int,
               near: np.ndarray | None = None, unlabelled_weight: float = 1.0, q_target: str = "any",
               robust: list[float] | None = None) -> Targets:
    """Float32 size x size target maps; `widths[i]` is positive i's width in units of the width map, `robust[i]`
    its robustness in [0, 1] (needed by the "robust" target only).

    `q_target` says what Q means at a pixel several tested grasps cover: "any" (1 where any of them held: the
    paper's and GG-CNN's labels) or "mean" (the share of them that held). Under "any" a pixel among failures reads
    as good as one among successes if one grasp held there; under "mean" it reads lower, and the grasps that held
    in a neighbourhood where others failed are the ones that fail again under the robot's own errors; "robust"
    asks that of each grasp itself (Dex-Net's robust quality): Q is the best robustness among the positives there.
    """
    if q_target not in Q_TARGETS:
        raise ValueError(f"q_target must be one of {Q_TARGETS}, not {q_target!r}")
    if q_target == "robust" and (robust is None or len(robust) != len(positives)):
        raise ValueError("the robust Q target needs one robustness per positive (sim_harness robust-labels)")
    shares = robust if q_target == "robust" else [1.0] * len(positives)
    tried = np.zeros((size, size), np.float32)  # tested grasps covering each pixel
    held = np.zeros_like(tried)  # ... and those of them that held
    cos2, sin2, width = np.zeros_like(tried), np.zeros_like(tried), np.zeros_like(tried)
    for rectangle in negatives:
        tried += polygon_mask(rectangle.middle_third(), size)
    nearest = np.full((size, size), np.inf, np.float32)  # squared distance to the centre that labels the pixel
    best = np.full((size, size), -1.0, np.float32)  # robustness of the grasp that labels the pixel
    for rectangle, value, share in zip(positives, widths, shares, strict=True):
        mask = polygon_mask(rectangle.middle_third(), size)
        tried += mask
        held += mask
        rows, cols = np.nonzero(mask)
        u, v = rectangle.centre
        distance = (cols - u) ** 2 + (rows - v) ** 2
        share = np.float32(share)
        labels = (share > best[rows, cols]) | ((share == best[rows, cols]) & (distance < nearest[rows, cols]))
        rows, cols = rows[labels], cols[labels]
        nearest[rows, cols] = distance[labels]
        best[rows, cols] = share
        cos2[rows, cols] = math.cos(2 * rectangle.angle)
        sin2[rows, cols] = math.sin(2 * rectangle.angle)
        width[rows, cols] = min(max(value, 0.0), 1.0)
    tested = tried > 0
    if q_target == "any":
        q = (held > 0).astype(np.float32)
    elif q_target == "mean":
        q = held / np.maximum(tried, np.float32(1))  # 0 where nothing was tested
    else:
        q = np.maximum(best, np.float32(0))
    weight = np.ones_like(q)
    uncertain = ~tested if near is None else (~tested & near)
    weight[uncertain] = unlabelled_weight
    return Targets(q, cos2, sin2, width, weight)


def polygon_mask(rectangle: GraspRectangle, size: int) -> np.ndarray:
    """Boolean size x size mask of the pixels whose centres the rectangle covers."""
    canvas = np.zeros((size, size), np.uint8)
    corners = np.round(rectangle.points * (1 << SUBPIXEL_BITS)).astype(np.int32)
    cv2.fillPoly(canvas, [corners], 1, lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
    return canvas.astype(bool)
