"""Whether a robot can execute a grasp, judged in the model's view: the rules behind `valid` that need the relief.

A grasp is a promise that the fingers can go where it says (docs/design.md, "Validity rules"). In the view this
means: a support was found under the scene (`no_support` otherwise); the centre stands on something above it, never
on bare table, floor, padding or a container's wall (`no_object`; `service.walls`); the chord closed on both sides
inside what the camera saw (`edge`); and each finger, opened to the chord plus the gripper's margin and lowered to
the pads' level, finds its space free of other relief — a neighbour, a wall (`collision`), or leaves the view where
nothing is known (`edge`); and the pads meet no flat face slanted beyond their friction cone (`oblique`). The rules
in the base frame (workspace, table_z, opening) are `service.geometry.validity`'s. No FastAPI or onnxruntime here.
"""

from __future__ import annotations

import math

import numpy as np

from service.chord import MIN_CHORD_RELIEF_M, Chord
from service.gripper import Gripper
from service.preprocess import View

FINGER_STEP_PX = 1.0  # the finger's footprint is sampled every model pixel
COLLISION_MIN_PX = 6  # so many footprint samples above the pads' level make a collision (a few are noise spikes)
GAP_RUN_PX = 3  # a line has left the grasped object after this many seen samples in a row below the pads' level
OWN_PART_DEPTH = 0.5  # a finger must get this share of the way down to the pads' level, past anyone's relief


def centre_height_m(height_m: np.ndarray, u: float, v: float) -> float:
    """Median height of the 3 x 3 pixels around a map point; -inf outside the map."""
    rows, cols = height_m.shape
    col, row = int(round(u)), int(round(v))
    if not (0 <= col < cols and 0 <= row < rows):
        return -math.inf
    return float(np.median(height_m[max(0, row - 1):row + 2, max(0, col - 1):col + 2]))


def on_wall(walls: np.ndarray, u: float, v: float) -> bool:
    """Whether most of the 3 x 3 pixels around a map point are on a wall."""
    col, row = int(round(u)), int(round(v))
    return bool(walls[max(0, row - 1):row + 2, max(0, col - 1):col + 2].mean() > 0.5)


def finger_reason(view: View, u: float, v: float, angle: float, width_px: float, level_m: float,
                  gripper: Gripper, px_per_m: float, centre_m: float) -> str | None:
    """`collision` when other relief above the pads' level lies where a finger goes down, `edge` when a finger's
    place is outside the view; None when both places are free.

    Each finger's place is followed outwards from the contact along lines `pad_width_m` across: relief counts once
    the line has dropped below the pads' level for GAP_RUN_PX samples in a row (so it is something else — a
    neighbour, a wall — not the grasped object's own part that the pad meets, nor a noisy reading at its edge), and
    without a gap where it stands so high that the finger would stop less than OWN_PART_DEPTH of its way down from
    the grasp's centre (`centre_m`) to the pads' level: the object's own part there — a lying mug's body beside the
    handle grasped, a dart's fins beside its shaft — holds the finger up, and pads that meet the grasped part only
    near its top squeeze it out. Unseen pixels say nothing, and fewer than COLLISION_MIN_PX samples are read as the
    depth noise spikes real sensors (and the simulated one) leave at edges.
    """
    height, seen = view.height_m, view.seen
    rows, cols = height.shape
    ax, ay = math.cos(angle), -math.sin(angle)
    start = width_px / 2 + gripper.opening_margin_m / 2 * px_per_m
    along = np.arange(width_px / 2, start + gripper.finger_thickness_m * px_per_m + 1e-9, FINGER_STEP_PX)
    half = gripper.pad_width_m / 2 * px_per_m
    across = np.arange(-half, half + 1e-9, FINGER_STEP_PX)
    in_place = along >= start
    own_limit_m = centre_m - OWN_PART_DEPTH * (centre_m - level_m)
    for side in (1.0, -1.0):
        c, a = np.meshgrid(across, side * along, indexing="ij")  # [line across, step outwards]
        xs, ys = np.rint(u + a * ax - c * ay).astype(int), np.rint(v + a * ay + c * ax).astype(int)
        if xs[:, in_place].min() < 0 or ys[:, in_place].min() < 0 or xs.max() >= cols or ys.max() >= rows:
            return "edge"
        xs, ys = np.clip(xs, 0, cols - 1), np.clip(ys, 0, rows - 1)
        h, looked = height[ys, xs], seen[ys, xs]
        below = looked & (h < level_m)
        run = np.ones_like(below)
        for k in range(GAP_RUN_PX):  # run[:, i]: samples i - GAP_RUN_PX + 1 .. i are all below
            run[:, k:] &= below[:, : below.shape[1] - k]
            run[:, :k] = False
        left_object = np.cumsum(run, axis=1) > 0
        other = ((left_object & (h > level_m)) | (h > own_limit_m)) & looked & in_place[None, :]
        if int(other.sum()) >= COLLISION_MIN_PX:
            return "collision"
    return None


def view_reason(view: View, u: float, v: float, angle: float, chord: Chord | None, gripper: Gripper,
                px_per_m: float, walls: np.ndarray) -> str | None:
    """Why a grasp centred at map point (u, v) cannot be executed (module docstring); None when it can.
    `chord` is the measured one (None: the centre is on no object); `walls` marks the map's walls
    (`service.walls.wall_mask`)."""
    if not view.support.found:
        return "no_support"
    centre = centre_height_m(view.height_m, u, v)
    if chord is None or centre < MIN_CHORD_RELIEF_M or on_wall(walls, u, v):
        return "no_object"
    if not chord.closed:
        return "edge"
    if chord.contact_slope > gripper.friction:
        return "oblique"
    level = max(centre - gripper.jaw_reach_m, MIN_CHORD_RELIEF_M)
    return finger_reason(view, u, v, angle, chord.length_px, level, gripper, px_per_m, centre)
