"""Postprocessing shared by evaluation and serving: network maps -> ranked pixel grasps.

Q is smoothed with a Gaussian (GG-CNN's post-processing), grasps are local maxima of the smoothed Q, ranked,
thinned by non-maximum suppression, and decoded: angle = 0.5 * atan2(sin 2phi, cos 2phi) wrapped to
[-pi/2, pi/2). The width map means what the manifest says: `width_px / width_scale_px` in model pixels (paper),
or, when `width_max_m` is set (metric models), the jaw opening at contact in metres over `width_max_m`; a metric
grasp carries `width_m` and a `width_px` at the reference depth, which the service redoes at the grasp's own depth.
With `measure_width` (metric models) the opening is measured instead of read from the width map: the closing line
through the peak is followed in the input's relief to where it leaves the object (`measure_chord`), the grasp moves to
the chord's midpoint and carries the chord as `width_px` in map pixels, which the service turns into metres at the
grasp's depth, as for paper models. The network's width map stays the answer where no object is under the centre.
Coordinates stay in the pixel space of the maps (model input pixels); mapping back to the frame is the caller's
job (`Crop.model_to_frame`). No FastAPI, onnxruntime or torch here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class PostprocessConfig:
    """Every constant of the maps -> grasps decoding; recorded in the model manifest."""

    q_sigma: float = 2.0
    select_sigma: float | None = None  # grasps are the peaks of Q smoothed with this (None: q_sigma)
    angle_sigma: float = 2.0
    width_sigma: float = 1.0
    nms_radius_px: int = 10  # in map pixels: two grasps closer than this are one grasp
    width_scale_px: float = 150.0  # paper models: the width map is width_px / 150
    width_max_m: float | None = None  # metric models: the width map is the chord in metres / width_max_m
    measure_width: bool = False  # metric models: the chord measured in the input's relief (module docstring)
    jaw_reach_m: float = 0.025  # the pads reach this far below the surface at the centre (Algorithm 1's descent)
    pad_gap_m: float = 0.01  # a pad goes down into gaps at least this wide (thinner grooves are bridged)
    # Calibration: (smoothed Q, probability that the grasp holds) knots, increasing in both, fitted on grasps
    # executed in simulation (`sim_harness calibrate`); the reported quality is Q read through them. None: Q as is.
    quality_knots: tuple[tuple[float, float], ...] | None = None

    def to_dict(self) -> dict:
        data = asdict(self)
        if self.quality_knots is not None:
            data["quality_knots"] = [list(k) for k in self.quality_knots]
        return data

    @classmethod
    def from_dict(cls, data: dict) -> PostprocessConfig:
        knots = data.get("quality_knots")
        if knots is not None:
            data = {**data, "quality_knots": tuple((float(q), float(p)) for q, p in knots)}
        return cls(**data)

    def quality(self, q: float) -> float:
        """The quality a grasp reports: smoothed Q through the calibration where there is one, in [0, 1]."""
        return float(calibrated_quality(q, self.quality_knots))


def calibrated_quality(q: float | np.ndarray, knots: Sequence[tuple[float, float]] | None) -> np.ndarray:
    """Q read through (Q, probability) knots (held at the end values outside them; Q as is without knots),
    clipped to [0, 1]; elementwise on arrays."""
    if knots is not None:
        raw, calibrated = zip(*knots, strict=True)
        q = np.interp(q, raw, calibrated)
    return np.clip(q, 0.0, 1.0)


@dataclass(frozen=True)
class PixelGrasp:
    """A grasp in the pixel space of the maps: centre (u, v), closing-axis angle, opening, quality."""

    u: float
    v: float
    angle: float
    width_px: float
    quality: float
    width_m: float | None = None  # metric models: the predicted jaw opening at contact (None where it was
    # measured: then width_px holds the chord, a length in the image like a paper model's width)


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Wrap to [-pi/2, pi/2): a grasp and the same grasp turned by pi are one grasp."""
    return (angle + math.pi / 2) % math.pi - math.pi / 2


def _blur(image: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0:
        return image
    return cv2.GaussianBlur(image, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)


def smooth_maps(
    q: np.ndarray, cos2: np.ndarray, sin2: np.ndarray, width: np.ndarray, cfg: PostprocessConfig,
    px_per_m: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smoothed Q, angle map in radians and width map in model pixels, from the raw H x W network maps."""
    q_s = _blur(np.asarray(q, dtype=np.float32), cfg.q_sigma)
    c = _blur(np.asarray(cos2, dtype=np.float32), cfg.angle_sigma)
    s = _blur(np.asarray(sin2, dtype=np.float32), cfg.angle_sigma)
    angle = wrap_angle(0.5 * np.arctan2(s, c))
    width_map = _blur(np.asarray(width, dtype=np.float32), cfg.width_sigma)
    return q_s, angle.astype(np.float32), width_map * width_unit(cfg, px_per_m)


def width_unit(cfg: PostprocessConfig, px_per_m: float | None = None) -> float:
    """Model pixels per unit of the width map: width_scale_px, or width_max_m at `px_per_m` (metric models)."""
    if cfg.width_max_m is None:
        return cfg.width_scale_px
    if px_per_m is None:
        raise ValueError("a metric width map needs the model's pixels per metre")
    return cfg.width_max_m * px_per_m


def _smoothed_at(image: np.ndarray, r: int, c: int, sigma: float) -> float:
    """What `_blur(image, sigma)` holds at one pixel (the same kernel radius and reflected border), without
    blurring the whole map."""
    if sigma <= 0:
        return float(image[r, c])
    k = int(round(4 * sigma))  # the radius OpenCV uses for float images
    offsets = np.arange(-k, k + 1)
    weights = np.exp(-(offsets**2) / (2 * sigma**2))
    weights /= weights.sum()
    rows, cols = _reflect(r + offsets, image.shape[0]), _reflect(c + offsets, image.shape[1])
    return float(weights @ image[np.ix_(rows, cols)].astype(np.float64) @ weights)


def _reflect(index: np.ndarray, size: int) -> np.ndarray:
    """Indices folded back into [0, size) as cv2.BORDER_REFLECT does (the edge pixel repeated: fedcba|abcdef)."""
    period = 2 * size
    folded = np.mod(index, period)
    return np.where(folded < size, folded, period - 1 - folded)


def find_peaks(q: np.ndarray, top_k: int, min_quality: float, nms_radius_px: int) -> list[tuple[int, int]]:
    """(row, col) of up to top_k local maxima of q, best first, no two closer than nms_radius_px."""
    if top_k == 1:
        row, col = np.unravel_index(int(np.argmax(q)), q.shape)
        return [(int(row), int(col))] if q[row, col] >= min_quality else []
    size = 2 * max(1, nms_radius_px) + 1
    kernel = np.ones((size, size), np.uint8)
    local_max = (q >= cv2.dilate(q, kernel)) & (q > cv2.erode(q, kernel))  # a flat plateau is no peak
    rows, cols = np.nonzero(local_max & (q >= min_quality))
    order = np.argsort(-q[rows, cols], kind="stable")
    kept: list[tuple[int, int]] = []
    r2 = nms_radius_px**2
    for i in order:
        r, c = int(rows[i]), int(cols[i])
        if all((r - kr) ** 2 + (c - kc) ** 2 > r2 for kr, kc in kept):
            kept.append((r, c))
            if len(kept) == top_k:
                break
    return kept


PEAK_POOL = 64  # with a quality floor, the peaks the floor is applied to
CHORD_STEP_PX = 0.5  # the closing line is sampled every half map pixel
MIN_CHORD_RELIEF_M = 0.004  # below this height the line is on the table: the pads pass over it
WALL_LOOKBACK_PX = 3.0  # a wall's top is read this far inside the crossing (wider than the relief's edge blur)
CHORD_LINES_PX = (-1.0, 0.0, 1.0)  # the profile is the median of three parallel lines (one noisy reading is no edge)


@dataclass(frozen=True)
class Chord:
    """Where the closing line through a grasp centre leaves the object, in map pixels along the closing axis."""

    length_px: float
    midpoint_px: float  # signed offset of the chord's midpoint from the centre, along (cos a, -sin a)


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


def _leaves_at(profile: np.ndarray, level: float, gap: int) -> float:
    """Distance (px) from the centre at which a profile sampled every CHORD_STEP_PX leaves the object; its whole
    length when it never does.

    The line leaves where the height drops below the pads' `level` for at least `gap` samples: a pad cannot enter a
    narrower groove or a crease between two parts, so the jaw meets what lies beyond it. Where the line drops off a
    wall, that crossing lies outside the wall by part of the blur the resampled relief gives every edge, so the
    wall is placed where the profile falls to half the height it had just before (`WALL_LOOKBACK_PX`) — never
    above the pads' level, which is where a sloped side is met. Where that look-back lands below the pads (in a
    bridged groove before a narrow rim) there is no wall top to read and the crossing itself is the wall.
    """
    end = _first_below(profile, level, gap=gap)
    if end is None:
        return (len(profile) - 1) * CHORD_STEP_PX
    before = max(0, int(end) - int(WALL_LOOKBACK_PX / CHORD_STEP_PX))
    if profile[before] < level:  # a rim narrower than the look-back, beyond a bridged groove: its wall is the end
        return end * CHORD_STEP_PX
    wall = _first_below(profile, max(level, float(profile[before]) / 2), before)
    return (end if wall is None else min(end, wall)) * CHORD_STEP_PX


def measure_chord(height_m: np.ndarray, row: int, col: int, angle: float, max_length_px: float,
                  jaw_reach_m: float, pad_gap_px: float) -> Chord | None:
    """The jaw opening at contact of a top-down grasp, measured in the relief (metres above the support plane).

    Closing pads that reach `jaw_reach_m` below the surface at the centre (never lower than the table) meet whatever
    stands above that level along the closing line: the chord is the run of such points through the centre, across
    gaps narrower than `pad_gap_px` (a pad cannot go down into them).
    A side that does not end within `max_length_px` counts that length, so an object too wide for the gripper
    reads too wide. None when the centre is not on an object (the caller keeps the network's width there).
    """
    rows, cols = height_m.shape
    r0, r1, c0, c1 = max(0, row - 1), min(rows, row + 2), max(0, col - 1), min(cols, col + 2)
    centre = float(np.median(height_m[r0:r1, c0:c1]))
    if centre < MIN_CHORD_RELIEF_M:
        return None
    level = max(centre - jaw_reach_m, MIN_CHORD_RELIEF_M)
    ax, ay = math.cos(angle), -math.sin(angle)
    steps = np.arange(0.0, max_length_px + CHORD_STEP_PX, CHORD_STEP_PX)
    along = np.array([1.0, -1.0])[:, None, None] * steps  # [side, line, step]: both sides' lines in one sampling
    across = np.array(CHORD_LINES_PX)[None, :, None]
    profiles = np.median(_bilinear(height_m, col + along * ax - across * ay, row + along * ay + across * ax), axis=1)
    gap = max(1, int(round(pad_gap_px / CHORD_STEP_PX)))
    ends = [_leaves_at(profile, level, gap) for profile in profiles]
    return Chord(length_px=ends[0] + ends[1], midpoint_px=(ends[0] - ends[1]) / 2)


def decode_grasps(
    q: np.ndarray,
    cos2: np.ndarray,
    sin2: np.ndarray,
    width: np.ndarray,
    cfg: PostprocessConfig,
    top_k: int = 1,
    min_quality: float = 0.0,
    px_per_m: float | None = None,
    height_m: np.ndarray | None = None,
) -> list[PixelGrasp]:
    """Best grasps first. Grasps are the peaks of Q smoothed with `select_sigma` (where set; else `q_sigma`): a wider
    Gaussian prefers the middle of a region of good grasps, which tolerates the robot's position error, to a lone
    spike at an object's corner. Quality is Q smoothed with `q_sigma` there, read through the calibration where the
    manifest has one (`PostprocessConfig.quality`), in [0, 1]; `min_quality` applies to it. Metric models need
    `px_per_m` (`PreprocessConfig.model_px_per_m`) for the width in model pixels at the reference depth;
    with `cfg.measure_width` they also need `height_m`, the input's relief in metres, to measure the chord in.

    Only the map the peaks are found on is smoothed as a whole; quality (with select_sigma), angle and width are
    smoothed at the peaks alone, which gives the values `smooth_maps` would hold there at a fraction of the cost.
    """
    q = np.asarray(q, dtype=np.float32)
    pool_size = top_k if min_quality <= 0 else PEAK_POOL
    if cfg.select_sigma is None:
        q_s = _blur(q, cfg.q_sigma)
        rated = [(r, c, cfg.quality(q_s[r, c])) for r, c in find_peaks(q_s, pool_size, -np.inf, cfg.nms_radius_px)]
    else:  # peaks of the wider smoothing, rated by Q smoothed with q_sigma
        pool = find_peaks(_blur(q, cfg.select_sigma), pool_size, -np.inf, cfg.nms_radius_px)
        rated = [(r, c, cfg.quality(_smoothed_at(q, r, c, cfg.q_sigma))) for r, c in pool]
    peaks = [peak for peak in rated if peak[2] >= min_quality][:top_k]  # the floor applies to the reported quality
    unit = width_unit(cfg, px_per_m)
    grasps = []
    for r, c, quality in peaks:
        angle = wrap_angle(0.5 * math.atan2(_smoothed_at(sin2, r, c, cfg.angle_sigma),
                                            _smoothed_at(cos2, r, c, cfg.angle_sigma)))
        value = max(_smoothed_at(width, r, c, cfg.width_sigma), 0.0)
        width_m = None if cfg.width_max_m is None else value * cfg.width_max_m
        u, v, width_px = float(c), float(r), value * unit
        chord = None
        if cfg.measure_width and cfg.width_max_m is not None:
            if height_m is None:
                raise ValueError("measure_width needs the input's relief (height_m)")
            chord = measure_chord(height_m, r, c, angle, unit, cfg.jaw_reach_m, cfg.pad_gap_m * px_per_m)
        if chord is not None:
            u += chord.midpoint_px * math.cos(angle)
            v -= chord.midpoint_px * math.sin(angle)
            width_px, width_m = chord.length_px, None
        grasps.append(PixelGrasp(u=u, v=v, angle=float(angle), width_px=width_px,
                                 quality=quality, width_m=width_m))
    return grasps
