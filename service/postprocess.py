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

import itertools
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from service.chord import MIN_CHORD_RELIEF_M, measure_chord
from service.executable import view_reason
from service.gripper import DEFAULT as DEFAULT_GRIPPER
from service.gripper import Gripper
from service.preprocess import View
from service.walls import wall_mask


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
    # Calibration: (smoothed Q, probability that the grasp holds) knots, increasing in both, fitted on grasps
    # executed in simulation (`sim_harness calibrate`); the reported quality is Q read through them. None: Q as is.
    quality_knots: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self) -> None:
        knots = self.quality_knots
        if knots is not None:
            raw, calibrated = np.array(knots, float).reshape(-1, 2).T
            in_range = ((raw >= 0) & (raw <= 1) & (calibrated >= 0) & (calibrated <= 1)).all()
            if len(raw) < 1 or not in_range or (np.diff(raw) < 0).any() or (np.diff(calibrated) < 0).any():
                raise ValueError("quality_knots must be (Q, probability) pairs in [0, 1], neither ever decreasing")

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
    angle: float  # radians counter-clockwise from +u, in [-pi/2, pi/2) (`wrap_angle`)
    width_px: float
    quality: float
    width_m: float | None = None  # metric models: the predicted jaw opening at contact (None where it was
    # measured: then width_px holds the chord, a length in the image like a paper model's width)
    ranking: float | None = None  # what grasps are ordered by: Q smoothed with select_sigma (`candidates`)
    reason: str | None = None  # why the view says it cannot be executed (`service.executable`); None: it can
    end_depths_m: tuple[float, float] | None = None  # a measured chord's ends: the depth where each pad meets the
    # object, so the opening is measured between points in space (a side face seen obliquely adds no width)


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


WALL_EDGE = np.ones((7, 7), np.uint8)  # a wall's mask, grown 3 px over its ragged edge, is left out of peak picking
PEAK_POOL = 64  # the peaks a request's grasps are drawn from, best first (invalid ones and a quality floor skip some)


def candidates(
    q: np.ndarray,
    cos2: np.ndarray,
    sin2: np.ndarray,
    width: np.ndarray,
    cfg: PostprocessConfig,
    pool: int = PEAK_POOL,
    min_quality: float = 0.0,
    px_per_m: float | None = None,
    height_m: np.ndarray | None = None,
    view: View | None = None,
    gripper: Gripper = DEFAULT_GRIPPER,
    look_further: Callable[[], bool] = lambda: False,
) -> Iterator[PixelGrasp]:
    """Grasps, best first, decoded one at a time as the caller asks (so a caller that wants one valid grasp pays
    for the few it looks at, not the whole pool).

    Grasps are the peaks of Q smoothed with `select_sigma` (where set; else `q_sigma`): a wider Gaussian prefers the
    middle of a region of good grasps, which tolerates the robot's position error, to a lone spike at an object's
    corner; `ranking` is that smoothed Q and orders them. Once those peaks are spent, the peaks of Q itself on the
    relief follow (`_peaks_on_relief`), in their own order, where there is a view and `look_further()` says so:
    serving asks for them while it has no valid grasp, which only the caller can tell (the opening a request allows
    and its workspace are judged in the base frame). Quality is Q smoothed with `q_sigma` at the grasp's peak, read
    through the calibration where the manifest has one (`PostprocessConfig.quality`), in [0, 1];
    `min_quality` applies to it. Metric models need `px_per_m` (`PreprocessConfig.model_px_per_m`) for the width in
    model pixels at the reference depth; with `cfg.measure_width` they also need the heights above the support to
    measure the chord in: the `view` (serving: unclipped, with what was seen, and each grasp's `reason` from
    `service.executable`) or `height_m` (evaluation: the input's relief).

    Only the map the peaks are found on is smoothed as a whole; quality, angle and width are smoothed at the peaks
    alone, which gives the values `smooth_maps` would hold there at a fraction of the cost.
    """
    q = np.asarray(q, dtype=np.float32)
    sigma = cfg.q_sigma if cfg.select_sigma is None else cfg.select_sigma
    unit = width_unit(cfg, px_per_m)
    walls = None
    if view is not None:
        height_m = view.height_m
        if cfg.measure_width and view.support.found and px_per_m is not None:
            walls = wall_mask(view.height_m, view.in_frame, gripper.max_opening_m * px_per_m)
    # a wall is never graspable: the long rims of a bin would otherwise fill the pool with peaks ahead of the
    # objects in it, so their Q is left out of what peaks are picked on (quality is still read on q)
    picked = q
    if walls is not None and walls.any():
        picked = np.where(cv2.dilate(walls.astype(np.uint8), WALL_EDGE) > 0, np.float32(0), q)
    ranked = _blur(picked, sigma)
    primary = find_peaks(ranked, pool, -np.inf, cfg.nms_radius_px)

    def more_when_asked() -> Iterator[tuple[int, int]]:
        if view is not None and look_further():  # evaluation scores the network's own peaks alone
            yield from _peaks_on_relief(picked, view.height_m, primary, cfg, pool)

    for r, c in itertools.chain(primary, more_when_asked()):
        quality = cfg.quality(ranked[r, c] if cfg.select_sigma is None else _smoothed_at(q, r, c, cfg.q_sigma))
        if quality < min_quality:
            continue
        angle = wrap_angle(0.5 * math.atan2(_smoothed_at(sin2, r, c, cfg.angle_sigma),
                                            _smoothed_at(cos2, r, c, cfg.angle_sigma)))
        value = max(_smoothed_at(width, r, c, cfg.width_sigma), 0.0)
        width_m = None if cfg.width_max_m is None else value * cfg.width_max_m
        u, v, width_px = float(c), float(r), value * unit
        chord, measured = None, cfg.measure_width and cfg.width_max_m is not None
        if measured:
            if height_m is None:
                raise ValueError("measure_width needs the relief: the heights above the support (view or height_m)")
            chord = measure_chord(height_m, r, c, angle, unit, gripper.jaw_reach_m, gripper.pad_gap_m * px_per_m,
                                  None if view is None else view.seen,
                                  (gripper.opening_margin_m / 2 + gripper.finger_thickness_m) * px_per_m,
                                  gripper.pad_width_m / 2 * px_per_m)
        end_depths = None
        if chord is not None:
            u += chord.midpoint_px * math.cos(angle)
            v -= chord.midpoint_px * math.sin(angle)
            width_px, width_m = chord.length_px, None
            if view is not None:
                end_depths = chord_end_depths(view.depth_m, u, v, float(angle), width_px)
        reason = None
        if walls is not None and measured:
            reason = view_reason(view, u, v, float(angle), chord, gripper, px_per_m, walls)
        elif view is not None and not view.support.found:
            reason = "no_support"
        yield PixelGrasp(u=u, v=v, angle=float(angle), width_px=width_px, quality=quality, width_m=width_m,
                         ranking=float(ranked[r, c]), reason=reason, end_depths_m=end_depths)


def _peaks_on_relief(q: np.ndarray, height_m: np.ndarray, primary: list[tuple[int, int]],
                     cfg: PostprocessConfig, pool: int) -> Iterator[tuple[int, int]]:
    """More candidates, for when no peak of the selection map gave a valid grasp: the peaks of Q at the quality's
    own smoothing (`q_sigma`) on relief above MIN_CHORD_RELIEF_M (nowhere else can a grasp be valid), best first,
    none within `nms_radius_px` of a peak already tried. A heap seen from afar holds only a few peaks of the widely
    smoothed map, and where the fingers of every one of them would land on a neighbour, the heap's other grasps lie
    between them. Where a valid grasp was found they are not looked for: their sharper peaks sit on edges and
    corners more often, which only a heap with nothing better should pay for."""
    fine = np.where(height_m > MIN_CHORD_RELIEF_M, _blur(q, cfg.q_sigma), np.float32(-1))
    r2 = cfg.nms_radius_px**2
    for r, c in find_peaks(fine, pool, 0.0, cfg.nms_radius_px):
        if all((r - pr) ** 2 + (c - pc) ** 2 > r2 for pr, pc in primary):
            yield r, c


def chord_end_depths(depth_m: np.ndarray, u: float, v: float, angle: float, width_px: float) -> tuple[float, float]:
    """The depth at each end of a chord centred at map point (u, v), read one pixel inside the end: the top edge
    of a vertical side, or the point of a sloped or obliquely seen side where the pads meet it."""
    rows, cols = depth_m.shape
    reach = max(width_px / 2 - 1.0, 0.0)
    ends = []
    for side in (1.0, -1.0):
        col = int(np.clip(round(u + side * reach * math.cos(angle)), 0, cols - 1))
        row = int(np.clip(round(v - side * reach * math.sin(angle)), 0, rows - 1))
        ends.append(float(depth_m[row, col]))
    return ends[0], ends[1]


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
    """The best top_k grasps of `candidates`, valid or not (evaluation scores the network's own ranking)."""
    pool = top_k if min_quality <= 0 else max(top_k, PEAK_POOL)
    found = candidates(q, cos2, sin2, width, cfg, pool, min_quality, px_per_m, height_m)
    return list(itertools.islice(found, top_k))
