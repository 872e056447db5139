"""Where the network needs to look: the part of a whole view that holds relief, with a margin around it.

A grasp is only ever valid with its centre on relief — 4 mm above the support, what a chord is measured on
(`service.executable`) — so the network's maps matter within
reach of it alone. A table with one object fills a few percent of a 640 x 480 frame; running the network on the
window around what stands on the support, rather than on the whole view, costs what the window's pixels cost. The
window's corners lie on the network's 16 px grid, so every feature inside it is computed on the same pixels as in
the whole view; only what is within reach of the window's edge can differ (the network's context there is padding
instead of bare support), and the margin keeps the relief well inside it. Outside the window the maps are zero.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from service.chord import MIN_CHORD_RELIEF_M
from service.preprocess import PreprocessConfig, View

GRID_PX = 16  # the network's coarsest stride: window corners on its grid
MIN_PART_PX = 40  # smaller pieces of relief are noise (a flying pixel at an edge), not something to grasp
WHOLE_SHARE = 0.6  # a window holding more of the view than this runs as the whole view


def occupied_window(height_m: np.ndarray, relief_m: float, margin_px: int) -> tuple[int, int, int, int] | None:
    """(top, bottom, left, right) of the window around every piece of relief above `relief_m`, `margin_px` beyond
    it, on the 16 px grid; None where the whole view should run (no relief, or a window not much smaller)."""
    rows, cols = height_m.shape
    parts = (height_m > relief_m).astype(np.uint8)
    _, _, stats, _ = cv2.connectedComponentsWithStats(parts, connectivity=8)
    stats = stats[1:][stats[1:, cv2.CC_STAT_AREA] >= MIN_PART_PX]
    if len(stats) == 0:
        return None
    left, top = stats[:, cv2.CC_STAT_LEFT].min(), stats[:, cv2.CC_STAT_TOP].min()
    right = (stats[:, cv2.CC_STAT_LEFT] + stats[:, cv2.CC_STAT_WIDTH]).max()
    bottom = (stats[:, cv2.CC_STAT_TOP] + stats[:, cv2.CC_STAT_HEIGHT]).max()
    top, left = (max(0, (int(a) - margin_px) // GRID_PX * GRID_PX) for a in (top, left))
    bottom = min(rows, -(-(int(bottom) + margin_px) // GRID_PX) * GRID_PX)
    right = min(cols, -(-(int(right) + margin_px) // GRID_PX) * GRID_PX)
    if (bottom - top) * (right - left) > WHOLE_SHARE * rows * cols:
        return None
    return top, bottom, left, right


def view_window(cfg: PreprocessConfig, any_size: bool, view: View) -> tuple[int, int, int, int] | None:
    """The window the network runs on for this view: around its relief where the model takes any size and the
    manifest sets a margin; None: the whole view."""
    if not any_size or cfg.window_margin_px is None or not view.support.found:
        return None
    return occupied_window(view.height_m, MIN_CHORD_RELIEF_M, cfg.window_margin_px)


def window_input(x: np.ndarray, window: tuple[int, int, int, int] | None) -> np.ndarray:
    """The network's [1, C, h, w] input for `window` of the view's [C, H, W] input (None: all of it)."""
    if window is None:
        return x[None]
    top, bottom, left, right = window
    return np.ascontiguousarray(x[None, :, top:bottom, left:right])


def infer_window(infer: Callable[[np.ndarray], dict[str, np.ndarray]], x: np.ndarray,
                 window: tuple[int, int, int, int] | None) -> dict[str, np.ndarray]:
    """The whole view's maps [1, 1, H, W] from the network run on `window` alone (None: on all of it); zero outside
    the window."""
    outputs = infer(window_input(x, window))
    if window is None:
        return outputs
    top, bottom, left, right = window
    whole = {}
    for name, values in outputs.items():
        full = np.zeros((*values.shape[:2], *x.shape[1:]), values.dtype)
        full[..., top:bottom, left:right] = values
        whole[name] = full
    return whole
