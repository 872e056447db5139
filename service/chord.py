"""The jaw opening at contact, measured in the relief: where the closing line through a grasp leaves the object.

Heights are metres above the support (`service.preprocess.View.height_m`), in model pixels. The closing line is
followed both ways from the centre at the level the pads reach; where it drops below that level for wider than a
pad can enter, the jaw meets the object. A chord is `closed` only where both ends were found inside what the camera
saw: a line that runs into the view's edge, the frame's edge or missing depth before it leaves the object has not
been measured, and a robot must not drive its fingers there. No FastAPI, onnxruntime or torch here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CHORD_STEP_PX = 0.5  # the closing line is sampled every half map pixel
MIN_CHORD_RELIEF_M = 0.004  # below this height the line is on the table: the pads pass over it
WALL_LOOKBACK_PX = 3.0  # a wall's top is read this far inside the crossing (wider than the relief's edge blur)
CONTACT_STEP_PX = 4.0  # the faces the pads meet are read on lines this far apart across the pad
PAD_HALF_PX = 12.0  # half a Panda pad (20 mm) at the trained 0.82 mm per pixel: the lines span this either side
PLANAR_TOLERANCE_PX = 2.0  # three neighbouring ends this close to a straight line lie on one face, not two parts
FIT_TOLERANCE_PX = 1.5  # four or more ends within this of their fitted line lie on one face (the sensor frays edges)
CHORD_LINES_PX = (-1.0, 0.0, 1.0)  # the profile is the median of three parallel lines (one noisy reading is no edge)


@dataclass(frozen=True)
class Chord:
    """Where the closing line through a grasp centre leaves the object, in map pixels along the closing axis."""

    length_px: float
    midpoint_px: float  # signed offset of the chord's midpoint from the centre, along (cos a, -sin a)
    closed: bool = True  # both ends found inside what was seen (module docstring)
    contact_slope: float = 0.0  # the steeper side: how far the contact moves along the closing line per unit
    # across it (0: the pad meets a face square on; tan of the angle between the face's normal and the line)


def _bilinear(image: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Bilinear samples of `image` at (xs, ys); points outside the map read 0 (the metric pad's relief)."""
    rows, cols = image.shape
    inside = (xs >= 0) & (xs <= cols - 1) & (ys >= 0) & (ys <= rows - 1)
    x, y = np.clip(xs, 0, cols - 1), np.clip(ys, 0, rows - 1)
    x0, y0 = np.minimum(x.astype(int), cols - 2), np.minimum(y.astype(int), rows - 2)
    fx, fy = x - x0, y - y0
    top = image[y0, x0] * (1 - fx) + image[y0, x0 + 1] * fx
    bottom = image[y0 + 1, x0] * (1 - fx) + image[y0 + 1, x0 + 1] * fx
    return np.where(inside, top * (1 - fy) + bottom * fy, 0.0)


def _first_below(profile: np.ndarray, level: float, start: int = 0, gap: int = 1) -> float | None:
    """Sample position (interpolated) from `start` on where the profile drops below `level` and stays below it for
    `gap` samples (or to its end); None when it never does."""
    below = profile[start:] < level
    if not below.any():
        return None
    run = np.concatenate([np.cumsum(below[::-1])[::-1], [0]])  # run[i] - run[i + gap]: samples below in the window
    n = len(below)
    window = np.minimum(np.arange(n) + gap, n)
    fits = np.nonzero(below & (run[:n] - run[window] >= window - np.arange(n)))[0]
    if len(fits) == 0:
        return None
    k = start + int(fits[0])
    if k == 0:
        return 0.0
    inside, outside = float(profile[k - 1]), float(profile[k])
    return k - 1 + (inside - level) / max(inside - outside, 1e-9)


def _leaves_at(profile: np.ndarray, level: float, gap: int) -> float | None:
    """Distance (px) from the centre at which a profile sampled every CHORD_STEP_PX leaves the object; its whole
    length when it never does.

    The line leaves where the height drops below the pads' `level` for at least `gap` samples: a pad cannot enter a
    narrower groove or a crease between two parts, so the jaw meets what lies beyond it. Where the line drops off a
    wall, that crossing lies outside the wall by part of the blur the resampled relief gives every edge, so the
    wall is placed where the profile falls to half the height it had just before (`WALL_LOOKBACK_PX`) — never
    above the pads' level, which is where a sloped side is met. Where that look-back lands below the pads (in a
    bridged groove before a narrow rim) there is no wall top to read and the crossing itself is the wall.
    None when the profile never leaves the object.
    """
    end = _first_below(profile, level, gap=gap)
    if end is None:
        return None
    before = max(0, int(end) - int(WALL_LOOKBACK_PX / CHORD_STEP_PX))
    if profile[before] < level:  # a rim narrower than the look-back, beyond a bridged groove: its wall is the end
        return end * CHORD_STEP_PX
    wall = _first_below(profile, max(level, float(profile[before]) / 2), before)
    return (end if wall is None else min(end, wall)) * CHORD_STEP_PX


def measure_chord(height_m: np.ndarray, row: int, col: int, angle: float, max_length_px: float,
                  jaw_reach_m: float, pad_gap_px: float, seen: np.ndarray | None = None,
                  confirm_px: float = 0.0, pad_half_px: float = PAD_HALF_PX) -> Chord | None:
    """The jaw opening at contact of a top-down grasp, measured in the relief (metres above the support plane).

    Closing pads that reach `jaw_reach_m` below the surface at the centre (never lower than the table) meet whatever
    stands above that level along the closing line: the chord is the run of such points through the centre, across
    gaps narrower than `pad_gap_px` (a pad cannot go down into them).
    A side that does not end within `max_length_px` counts that length, so an object too wide for the gripper
    reads too wide, and is not `closed`; with `seen`, neither is one whose ends the camera did not see
    (`_confirmed`: within `confirm_px` beyond each end). `pad_half_px` is half the pads' width across the closing line,
    where the slope of the faces they meet is read (`_contact_slope`). None when the centre is not on an object (the
    caller keeps the network's width there).
    """
    rows, cols = height_m.shape
    r0, r1, c0, c1 = max(0, row - 1), min(rows, row + 2), max(0, col - 1), min(cols, col + 2)
    centre = float(np.median(height_m[r0:r1, c0:c1]))
    if centre < MIN_CHORD_RELIEF_M:
        return None
    level = max(centre - jaw_reach_m, MIN_CHORD_RELIEF_M)
    ax, ay = math.cos(angle), -math.sin(angle)
    n_chord = len(np.arange(0.0, max_length_px + CHORD_STEP_PX, CHORD_STEP_PX))  # a chord's samples; then confirmation
    steps = np.arange(0.0, max_length_px + confirm_px + CHORD_STEP_PX, CHORD_STEP_PX)
    along = np.array([1.0, -1.0])[:, None, None] * steps  # [side, line, step]: both sides' lines in one sampling
    across = np.array(CHORD_LINES_PX)[None, :, None]
    xs, ys = col + along * ax - across * ay, row + along * ay + across * ax
    profiles = np.median(_bilinear(height_m, xs, ys), axis=1)
    gap = max(1, int(round(pad_gap_px / CHORD_STEP_PX)))
    found = [_leaves_at(profile[:n_chord], level, gap) for profile in profiles]
    full = (n_chord - 1) * CHORD_STEP_PX
    ends = [full if end is None else end for end in found]
    closed = all(end is not None for end in found)
    if closed and seen is not None:
        centre_line = _bilinear(height_m, xs[:, 1], ys[:, 1])
        closed = all(_confirmed(seen, xs[side, 1], ys[side, 1], centre_line[side], ends[side], level, confirm_px)
                     for side in (0, 1))
    slope = _contact_slope(height_m, row, col, ax, ay, steps[:n_chord], level, gap, pad_half_px) if closed else 0.0
    return Chord(length_px=ends[0] + ends[1], midpoint_px=(ends[0] - ends[1]) / 2, closed=closed,
                 contact_slope=slope)


def _contact_slope(height_m: np.ndarray, row: int, col: int, ax: float, ay: float, steps: np.ndarray, level: float,
                   gap: int, pad_half_px: float) -> float:
    """How slanted the faces are where the pads first touch them: the steeper side's tan of the angle between the
    contact normal and the closing line.

    A flat pad closing along the line meets, of the object under its width, the point that stands out furthest
    towards it: the chord's ends are read on lines CONTACT_STEP_PX apart across the pad (a line that starts off the
    object lies beyond its edge, where the pad passes). Where the furthest end lies inside the pad, between two lines
    that end nearer, the face turns through the closing direction there and is met square on (a round side). Where it
    lies at the pad's end, or at the object's (a corner under the pad, a rim), the face is met at its slope there,
    read from the ends from that line inwards when they lie on one face (`_face_slope`; ends that jump between parts
    say nothing, as a parallel jaw turns such an object into its grip). A side with a line that never leaves the
    object says nothing."""
    along = np.array([1.0, -1.0])[:, None, None] * steps
    offsets = CONTACT_STEP_PX * np.arange(-int(pad_half_px / CONTACT_STEP_PX), int(pad_half_px / CONTACT_STEP_PX) + 1)
    across = (offsets[:, None] + np.array(CHORD_LINES_PX)[None, :]).ravel()[None, :, None]
    xs, ys = col + along * ax - across * ay, row + along * ay + across * ax
    samples = _bilinear(height_m, xs, ys).reshape(2, len(offsets), len(CHORD_LINES_PX), -1)
    profiles = np.median(samples, axis=2)  # [side, offset, step]
    steepest = 0.0
    for side in (0, 1):
        found = [_leaves_at(p, level, gap) if p[0] >= level else -math.inf for p in profiles[side]]
        if any(end is None for end in found):
            continue
        ends = np.array(found, dtype=float)
        k = int(np.argmax(ends))
        lower = k > 0 and math.isfinite(ends[k - 1])
        upper = k < len(ends) - 1 and math.isfinite(ends[k + 1])
        if lower == upper:  # a peak inside the pad (met square on), or a single line on the object (nothing known)
            continue
        inner = -1 if lower else 1
        run = [ends[k]]  # the ends from the furthest one inwards, while the lines lie on the object
        while 0 <= k + len(run) * inner < len(ends) and math.isfinite(ends[k + len(run) * inner]):
            run.append(ends[k + len(run) * inner])
        steepest = max(steepest, _face_slope(np.array(run)))
    return steepest


def _face_slope(run: np.ndarray) -> float:
    """The slope across the pad of the face whose ends `run` lists from the pad's first touch inwards (lines
    CONTACT_STEP_PX apart), 0 when they lie on no one face. Where the first three lie on one line (their second
    difference under PLANAR_TOLERANCE_PX), the 3-point derivative at the touch: a curved face is met at its slope
    there. Where they do not, the first four or more may still lie within FIT_TOLERANCE_PX of one fitted line: a flat
    face whose edge the sensor frays by a pixel or two, met at the line's slope (the steepest such fit)."""
    if len(run) < 3:
        return 0.0
    if abs(run[0] - 2 * run[1] + run[2]) <= PLANAR_TOLERANCE_PX:
        return abs(3 * run[0] - 4 * run[1] + run[2]) / (2 * CONTACT_STEP_PX)
    slopes = [0.0]
    for n in range(4, len(run) + 1):
        x = np.arange(n, dtype=float)
        fit = np.polyfit(x, run[:n], 1)
        if np.abs(np.polyval(fit, x) - run[:n]).max() <= FIT_TOLERANCE_PX:
            slopes.append(abs(float(fit[0])) / CONTACT_STEP_PX)
    return max(slopes)


def _confirmed(seen: np.ndarray, xs: np.ndarray, ys: np.ndarray, heights: np.ndarray, end_px: float, level: float,
               confirm_px: float) -> bool:
    """Whether one side of a chord ends where the camera saw it end: a seen reading below the pads' level lies within
    `confirm_px` beyond the end. Depth is often lost right at an object's edge and in patches on its top (inpainted
    from what was seen around them); the surface beyond the end must still be seen before the view's edge, the
    frame's edge or a wider hole, such as a band of missing depth the line runs along."""
    n_end = int(end_px / CHORD_STEP_PX) + 1
    n_far = min(len(xs), int((end_px + confirm_px) / CHORD_STEP_PX) + 1)
    cols, rows = np.rint(xs[:n_far]).astype(int), np.rint(ys[:n_far]).astype(int)
    inside = (cols >= 0) & (cols < seen.shape[1]) & (rows >= 0) & (rows < seen.shape[0])
    looked = np.zeros(n_far, bool)
    looked[inside] = seen[rows[inside], cols[inside]]
    beyond = looked[n_end:] & (heights[n_end:n_far] < level)
    return bool(beyond.any())
