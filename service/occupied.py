"""Where the network needs to look: the parts of a whole view that hold relief, each with a margin around it.

A grasp is only ever valid with its centre on relief — 4 mm above the support, what a chord is measured on
(`service.executable`) — so the network's maps matter within
reach of it alone. A table with one object fills a few percent of a 640 x 480 frame; running the network on
windows around what stands on the support, rather than on the whole view, costs what the windows' pixels cost. Each
piece of relief gets its window, its margin beyond it; windows that overlap, or whose joint rectangle costs no more
than the two apart, become one, so objects lying together share a window and objects at the table's corners get one
each rather than the whole view between them. The windows' corners lie on the network's 16 px grid, so every feature
inside one is computed on the same pixels as in the whole view; only what is within reach of a window's edge can
differ (the network's context there is padding instead of bare support), and the margin keeps the relief well
inside it. Outside the windows the maps are zero.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from service.chord import MIN_CHORD_RELIEF_M
from service.preprocess import PreprocessConfig, View

GRID_PX = 16  # the network's coarsest stride: window corners on its grid
MIN_PART_PX = 40  # smaller pieces of relief are noise (a flying pixel at an edge), not something to grasp
WHOLE_SHARE = 0.6  # windows holding more of the view than this together run as the whole view
Window = tuple[int, int, int, int]  # (top, bottom, left, right) in model pixels


def _area(w: Window) -> int:
    return (w[1] - w[0]) * (w[3] - w[2])


def _union(a: Window, b: Window) -> Window:
    return min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3])


def _join(a: Window, b: Window) -> bool:
    """Whether two windows run as one: they overlap (a pixel runs once, with one context), or their joint rectangle
    has no more pixels than the two apart."""
    overlap = a[0] < b[1] and b[0] < a[1] and a[2] < b[3] and b[2] < a[3]
    return overlap or _area(_union(a, b)) <= _area(a) + _area(b)


def merge_windows(windows: list[Window]) -> list[Window]:
    """The windows with every pair that `_join`s replaced by their joint rectangle, until no pair joins; ordered top
    to bottom, left to right."""
    merged = list(windows)
    while True:
        pair = next(((i, j) for i in range(len(merged)) for j in range(i + 1, len(merged))
                     if _join(merged[i], merged[j])), None)
        if pair is None:
            return sorted(merged)
        i, j = pair
        merged[i] = _union(merged[i], merged.pop(j))


def occupied_windows(height_m: np.ndarray, relief_m: float, margin_px: int) -> list[Window] | None:
    """The windows around the pieces of relief above `relief_m`, `margin_px` beyond each, on the 16 px grid
    (`merge_windows`); None where the whole view should run (no relief, or windows not much smaller)."""
    rows, cols = height_m.shape
    parts = (height_m > relief_m).astype(np.uint8)
    _, _, stats, _ = cv2.connectedComponentsWithStats(parts, connectivity=8)
    stats = stats[1:][stats[1:, cv2.CC_STAT_AREA] >= MIN_PART_PX]
    if len(stats) == 0:
        return None
    windows = []
    for left, top, width, height in stats[:, :4].tolist():
        windows.append((max(0, (top - margin_px) // GRID_PX * GRID_PX),
                        min(rows, -(-(top + height + margin_px) // GRID_PX) * GRID_PX),
                        max(0, (left - margin_px) // GRID_PX * GRID_PX),
                        min(cols, -(-(left + width + margin_px) // GRID_PX) * GRID_PX)))
    windows = merge_windows(windows)
    if sum(_area(w) for w in windows) > WHOLE_SHARE * rows * cols:
        return None
    return windows


def view_windows(cfg: PreprocessConfig, any_size: bool, view: View) -> list[Window] | None:
    """The windows the network runs on for this view: around its relief where the model takes any size and the
    manifest sets a margin; None: the whole view."""
    if not any_size or cfg.window_margin_px is None or not view.support.found:
        return None
    return occupied_windows(view.height_m, MIN_CHORD_RELIEF_M, cfg.window_margin_px)


def window_input(x: np.ndarray, window: Window | None) -> np.ndarray:
    """The network's [1, C, h, w] input for `window` of the view's [C, H, W] input (None: all of it)."""
    if window is None:
        return x[None]
    top, bottom, left, right = window
    return np.ascontiguousarray(x[None, :, top:bottom, left:right])


def infer_windows(infer: Callable[[np.ndarray], dict[str, np.ndarray]], x: np.ndarray,
                  windows: list[Window] | None) -> dict[str, np.ndarray]:
    """The whole view's maps [1, 1, H, W] from the network run on each of `windows` alone (None: on all of it);
    zero outside them."""
    if windows is None:
        return infer(x[None])
    whole: dict[str, np.ndarray] = {}
    for window in windows:
        top, bottom, left, right = window
        for name, values in infer(window_input(x, window)).items():
            if name not in whole:
                whole[name] = np.zeros((*values.shape[:2], *x.shape[1:]), values.dtype)
            whole[name][..., top:bottom, left:right] = values
    return whole


def bounding_window(windows: list[Window] | None) -> Window | None:
    """The rectangle around all the windows (None: the whole view ran)."""
    if windows is None:
        return None
    return (min(w[0] for w in windows), max(w[1] for w in windows), min(w[2] for w in windows),
            max(w[3] for w in windows))
