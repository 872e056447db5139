"""Preprocessing shared by training, evaluation and serving: frame -> network input.

One implementation on purpose: GG-CNN-style code bases drifted because training and deployment normalised depth
differently. Everything here works on decoded numpy arrays (metric depth, R,G,B uint8) and never looks at labels:
the crop comes from the image shape or the request's roi alone.

Order: choose a crop (a square, or the whole view's rectangle) -> resample depth (valid-weighted bilinear average,
so holes do not bleed in) and RGB to the model's pixels -> inpaint remaining holes (OpenCV) -> depth channel ->
RGB / 255 -> stack channels by mode.

Two views of the frame, named by `PreprocessConfig.kind` in the manifest:
- `paper`: a fixed share of the image, depth min-max normalised to [0, 1] (the paper's Eq. 1). Scale-blind: a small
  near object and a big far one give the same input.
- `metric`: the crop's side is `field_of_view_m * f / z_s` frame pixels, with `z_s` the median depth of what
  stands on the table near the crop centre (`z_ref`, a robust depth of the table, when nothing does), so one model
  pixel is `field_of_view_m / input_size` metres at the objects whatever the camera height or focal length; the
  depth channel is the relief `(z_plane - z) / relief_scale_m` clipped to [-1, 1], with `z_plane` the depth of the
  support plane fitted to the crop's readings (`fit_support`: the table, also under a tilted camera; a bin's floor;
  never the floor beyond a table's edge). A crop that leaves the frame is padded, never squeezed: the pad reads as
  the support (relief 0) and black RGB. `View` keeps what the input hides: unclipped heights and which pixels were
  seen, for the validity rules (`service.executable`).
Must not import FastAPI, onnxruntime or torch.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

KINDS = ("paper", "metric")
MIN_CROP_PX = 16  # a metric crop smaller than this holds too little of the frame to find a grasp in
SIZE_STEP_PX = 16  # a whole view's sides are multiples of this (the U-Net pools four times)


class NoValidDepth(ValueError):
    """The depth image holds no usable reading inside the crop (or none near its centre to scale it by)."""


@dataclass(frozen=True)
class PreprocessConfig:
    """Every constant of the frame -> input transform; recorded in the model manifest."""

    input_size: int = 304
    kind: str = "paper"  # "paper" or "metric" (module docstring); manifests without it are paper models
    crop_fraction: float = 1.0  # paper: side of the centred square crop as a fraction of min(H, W)
    field_of_view_m: float = 0.25  # metric: the crop's side in metres at z_ref
    relief_scale_m: float = 0.10  # metric: relief of this height above z_ref reads 1
    reference_percentile: float = 75.0  # metric: z_ref = this percentile of valid depth around the crop centre
    depth_low_percentile: float = 0.5  # robust min-max: percentiles instead of raw min/max (noise spikes)
    depth_high_percentile: float = 99.5
    depth_min_span_m: float = 0.01  # a flat table is not stretched into full-range noise
    inpaint_radius_px: int = 3
    rgb_scale: float = 255.0
    # the support fit (`fit_support`): samples every plane_grid_px model pixels; a sample within support_band_m of
    # a plane lies on it; a plane is the support only when it holds support_min_share of the seen samples
    plane_grid_px: int = 8
    support_band_m: float = 0.004
    support_min_share: float = 0.2
    object_relief_m: float = 0.01  # what stands this far above the support is an object (for the view's scale)
    # models of any input size: the network runs on the window within this many model pixels of relief
    # (`service.occupied`); None: on the whole view
    window_margin_px: int | None = 64

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown preprocessing kind {self.kind!r}; expected one of {list(KINDS)}")

    @property
    def model_px_per_m(self) -> float | None:
        """Model pixels per metre at the reference depth (metric view only)."""
        return self.input_size / self.field_of_view_m if self.kind == "metric" else None

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> PreprocessConfig:
        return cls(**data)


@dataclass(frozen=True)
class Crop:
    """A region of the frame from (x0, y0) resampled at one scale, `out_size / size` model pixels per frame pixel,
    to `out_shape` (rows, cols) model pixels: out_size x out_size when None (a square of `size` frame pixels).

    `size` and `out_size` are the longer side's, so a rectangle (the whole view) keeps the square's scale on both
    axes: its shorter side covers `height` or `width` frame pixels, rounded up. Pixel centres map as OpenCV's resize
    maps them: model = (frame - x0 + 0.5) * scale - 0.5. A metric crop may reach beyond the frame (x0 < 0, ...); it
    carries the reference depth `z_ref` its relief is measured from.
    """

    x0: int
    y0: int
    size: int
    out_size: int = 304
    z_ref: float | None = None
    out_shape: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        if self.out_shape is not None and max(self.out_shape) != self.out_size:
            raise ValueError(f"out_shape {self.out_shape} must have out_size {self.out_size} as its longer side")

    @property
    def scale(self) -> float:
        """Model pixels per frame pixel."""
        return self.out_size / self.size

    @property
    def out_height(self) -> int:
        return self.out_size if self.out_shape is None else self.out_shape[0]

    @property
    def out_width(self) -> int:
        return self.out_size if self.out_shape is None else self.out_shape[1]

    @property
    def height(self) -> int:
        """Frame rows the crop covers: out_height at the crop's scale, rounded up (exact integers: a square's is
        `size`)."""
        return -(-self.out_height * self.size // self.out_size)

    @property
    def width(self) -> int:
        """Frame columns the crop covers (as `height`)."""
        return -(-self.out_width * self.size // self.out_size)

    def frame_to_model(self, u: float, v: float) -> tuple[float, float]:
        s = self.scale
        return (u - self.x0 + 0.5) * s - 0.5, (v - self.y0 + 0.5) * s - 0.5

    def model_to_frame(self, u: float, v: float) -> tuple[float, float]:
        s = self.scale
        return (u + 0.5) / s - 0.5 + self.x0, (v + 0.5) / s - 0.5 + self.y0


def choose_crop(depth_m: np.ndarray, cfg: PreprocessConfig, focal_px: float,
                roi: tuple[int, int, int, int] | None = None, whole: bool = False) -> Crop:
    """The crop fed to the model: centred on the frame by default, or on the request's roi [x, y, w, h].

    A roi must lie inside the frame (ValueError otherwise). Paper view: a non-square roi becomes the square of its
    longer side, shifted to stay inside the frame (a non-uniform resize would distort grasp angles). Metric view:
    the side is metric (`field_of_view_m` at z_ref) unless the roi asks for more; NoValidDepth when no reading near
    the centre gives z_ref, or when the scene is so far that the crop would be a few pixels. With `whole` (a network
    that takes any input size) the metric view keeps its scale and grows instead: it covers the whole frame, or the
    roi (never less than one metric square across or down), as a rectangle (`whole_crop`).
    """
    height, width = depth_m.shape[:2]
    short = min(height, width)
    if roi is not None:
        x, y, w, h = (int(round(float(a))) for a in roi)
        if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > width or y + h > height:
            raise ValueError(f"roi {list(roi)} is not inside the {width}x{height} frame")
    if cfg.kind == "metric":
        centre = (width / 2, height / 2) if roi is None else (x + w / 2, y + h / 2)
        z_ref = reference_depth(depth_m, centre, cfg, focal_px)
        z_scale = scale_depth(depth_m, centre, cfg.field_of_view_m * focal_px / z_ref, z_ref, cfg)
        side = int(round(cfg.field_of_view_m * focal_px / z_scale))
        if whole and side >= MIN_CROP_PX:
            extent = (width, height) if roi is None else (max(w, side), max(h, side))
            return whole_crop(centre, extent, side, z_ref, cfg)
        if roi is not None:
            side = max(side, w, h)
        if side < MIN_CROP_PX:
            raise NoValidDepth(f"the scene is {z_ref:.2f} m away: a {cfg.field_of_view_m} m view would be {side} px")
        return Crop(int(round(centre[0] - side / 2)), int(round(centre[1] - side / 2)), side, cfg.input_size, z_ref)
    if roi is None:
        side = max(1, min(short, int(round(cfg.crop_fraction * short))))
        return Crop((width - side) // 2, (height - side) // 2, side, cfg.input_size)
    side = min(short, max(w, h))
    x0 = min(max(0, x + w // 2 - side // 2), width - side)
    y0 = min(max(0, y + h // 2 - side // 2), height - side)
    return Crop(x0, y0, side, cfg.input_size)


def _step_up(px: float) -> int:
    """`px` rounded up to a multiple of SIZE_STEP_PX."""
    return int(np.ceil(px / SIZE_STEP_PX)) * SIZE_STEP_PX


def whole_crop(centre: tuple[float, float], extent: tuple[int, int], side: int, z_ref: float,
               cfg: PreprocessConfig) -> Crop:
    """The rectangle of `extent` (frame width, height) about `centre` at the metric scale (`side` frame pixels to
    input_size model pixels), each side a multiple of SIZE_STEP_PX: a square of the longer side would spend a
    quarter of a 4:3 frame's work on padding. The longer side sets the scale as a square would; the shorter one
    follows at that scale, so the resize stays uniform and grasp angles undistorted."""
    longer = max(extent)
    out_size = _step_up(longer * cfg.input_size / side)
    size = int(round(out_size * side / cfg.input_size))
    out_width, out_height = (out_size if e == longer else _step_up(e * out_size / size) for e in extent)
    x0 = int(round(centre[0] - out_width * size / out_size / 2))
    y0 = int(round(centre[1] - out_height * size / out_size / 2))
    return Crop(x0, y0, size, out_size, z_ref, (out_height, out_width))


def _window_percentile(depth_m: np.ndarray, centre: tuple[float, float], side: float,
                       percentile: float) -> float | None:
    """A percentile of the valid readings in a square window (every other pixel: the same figure, a quarter of
    the work); None when the window holds none."""
    height, width = depth_m.shape[:2]
    half = max(2.0, side / 2)
    x0, x1 = max(0, int(centre[0] - half)), min(width, int(centre[0] + half) + 1)
    y0, y1 = max(0, int(centre[1] - half)), min(height, int(centre[1] + half) + 1)
    window = depth_m[y0:y1:2, x0:x1:2]
    good = window[valid_depth_mask(window)]
    return float(np.percentile(good, percentile)) if good.size else None


def reference_depth(depth_m: np.ndarray, centre: tuple[float, float], cfg: PreprocessConfig, focal_px: float) -> float:
    """z_ref of the metric view: a high percentile of the depth around the centre, so mostly the surface the
    objects stand on. Taken twice: over half the frame for a first scale, then over the metric window itself."""
    z0 = _window_percentile(depth_m, centre, min(depth_m.shape[:2]) / 2, cfg.reference_percentile)
    if z0 is None:
        raise NoValidDepth("depth has no valid reading near the centre of the crop")
    z_ref = _window_percentile(depth_m, centre, cfg.field_of_view_m * focal_px / z0, cfg.reference_percentile)
    return z0 if z_ref is None else z_ref


def cut(image: np.ndarray, crop: Crop, fill: float = 0) -> np.ndarray:
    """The crop's pixels of an H x W (x C) image; where the crop leaves the frame, `fill`."""
    height, width = image.shape[:2]
    x0, y0, x1, y1 = crop.x0, crop.y0, crop.x0 + crop.width, crop.y0 + crop.height
    if x0 >= 0 and y0 >= 0 and x1 <= width and y1 <= height:
        return image[y0:y1, x0:x1]
    out = np.full((crop.height, crop.width, *image.shape[2:]), fill, image.dtype)
    xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
    if xa < xb and ya < yb:
        out[ya - y0 : yb - y0, xa - x0 : xb - x0] = image[ya:yb, xa:xb]
    return out


def crop_resize(image: np.ndarray, crop: Crop, interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Cut the crop out of an H x W (x C) image and resize it to out_height x out_width.

    Bilinear by default: several times cheaper than INTER_AREA at the 480 -> 304 ratio, and it is what training
    saw too, so the choice cannot make serving drift from training.
    """
    patch = cut(image, crop)
    if crop.size == crop.out_size:
        return np.ascontiguousarray(patch)
    return rescale(patch, crop, interpolation)


def rescale(patch: np.ndarray, crop: Crop, interpolation: int) -> np.ndarray:
    """The crop's cut patch at its one scale on both axes, out_height x out_width model pixels.

    Resized by the scale itself, not to the input's shape: OpenCV would then scale each axis by its own ratio, and
    a rectangle's shorter side (whole frame pixels, rounded up) has not quite the longer side's. The row or column
    of model pixels that the rounding adds is cut off instead.
    """
    out = cv2.resize(patch, None, fx=crop.scale, fy=crop.scale, interpolation=interpolation)
    return np.ascontiguousarray(out[: crop.out_height, : crop.out_width])


def valid_depth_mask(depth_m: np.ndarray) -> np.ndarray:
    """0, NaN and inf mean "no reading" (docs/conventions.md)."""
    return np.isfinite(depth_m) & (depth_m > 0)


def inpaint_depth(depth_m: np.ndarray, radius_px: int = 3) -> np.ndarray:
    """Fill missing readings with OpenCV inpainting (the paper inpaints depth before normalising)."""
    depth = np.asarray(depth_m, dtype=np.float32)
    valid = valid_depth_mask(depth)
    if not valid.any():
        raise NoValidDepth("depth has no valid reading (all zero, NaN or inf)")
    if valid.all():
        return depth.copy()
    scale = float(depth[valid].max())
    work = np.where(valid, depth / scale, 0.0).astype(np.float32)
    mask = (~valid).astype(np.uint8)
    filled = cv2.inpaint(work, mask, radius_px, cv2.INPAINT_NS)
    return filled * scale


def resample_depth(depth_m: np.ndarray, crop: Crop) -> np.ndarray:
    """Crop + resize depth as a valid-weighted average, so that holes shrink instead of smearing zeros.

    Works on the crop's pixels only (masks of the whole frame would cost three times as much), and skips the
    weighting when the crop has no hole. A metric crop's pad beyond the frame reads 0 (no reading), like a hole;
    `depth_view` gives it the support's depth after the fit.
    """
    patch = cut(np.asarray(depth_m, dtype=np.float32), crop, 0.0)
    valid = valid_depth_mask(patch)
    if valid.all():
        return patch.copy() if crop.size == crop.out_size else rescale(patch, crop, cv2.INTER_LINEAR)
    weight = valid.astype(np.float32)
    summed = np.where(valid, patch, np.float32(0.0))
    if crop.size != crop.out_size:
        weight = rescale(weight, crop, cv2.INTER_LINEAR)
        summed = rescale(summed, crop, cv2.INTER_LINEAR)
    out = np.zeros_like(summed)
    ok = weight > 0.5
    out[ok] = summed[ok] / weight[ok]
    return out


def normalise_depth(depth_m: np.ndarray, cfg: PreprocessConfig) -> np.ndarray:
    """Min-max to [0, 1] between robust percentiles (paper's Eq. 1, made robust to sensor spikes)."""
    sample = depth_m[::2, ::2].ravel()  # a quarter of the pixels gives the same percentiles at a quarter of the cost
    n = sample.size - 1
    k_lo, k_hi = int(n * cfg.depth_low_percentile / 100), int(n * cfg.depth_high_percentile / 100)
    part = np.partition(sample, (k_lo, k_hi))
    lo, hi = part[k_lo], part[k_hi]
    span = max(float(hi - lo), cfg.depth_min_span_m, 1e-6)
    return np.clip((depth_m - lo) / span, 0.0, 1.0).astype(np.float32)


MIN_OBJECT_SAMPLES = 4
SUPPORT_HYPOTHESES = 96  # planes proposed from random triples of samples (seeded: the same frame, the same fit)
MIN_SUPPORT_SAMPLES = 10


@dataclass(frozen=True)
class Support:
    """The surface the objects stand on, as inverse depth 1/z = a u + b v + c in the pixels it was fitted in.

    `found` is False when no plane holds `support_min_share` of the seen samples (a view of nothing but clutter,
    a wall, or noise): the flat z_ref then stands in for the model's input, and no grasp on it is valid.
    """

    coeffs: tuple[float, float, float]
    found: bool
    share: float

    def depth_map(self, rows: int, cols: int) -> np.ndarray:
        a, b, c = (np.float32(k) for k in self.coeffs)
        inverse = a * np.arange(cols, dtype=np.float32)[None, :] + (b * np.arange(rows, dtype=np.float32) + c)[:, None]
        return 1.0 / np.maximum(inverse, np.float32(1e-6))

    def depth_at(self, u: float, v: float) -> float:
        a, b, c = self.coeffs
        return 1.0 / max(a * u + b * v + c, 1e-6)


def fit_support(depth_m: np.ndarray, seen: np.ndarray, z_ref: float, cfg: PreprocessConfig,
                grid_px: int | None = None) -> Support:
    """The plane the objects stand on: the plane through most seen samples, then refined on them.

    Two-sided on purpose: the old fit dropped only what stood above it, so a few floor readings beyond a table's
    edge or a bin's outside pulled the plane down. Here a sample belongs to a plane only within
    `support_band_m` of it on either side, and the plane with the most such samples wins (RANSAC over seeded
    triples), so the floor, walls, an arm in view, holes and a crop's padding (not `seen`) are left out. A plane's
    inverse depth is affine in pixel coordinates, so a tilted table is a plane too.
    """
    grid = grid_px or cfg.plane_grid_px
    flat = Support((0.0, 0.0, 1.0 / z_ref), False, 0.0)
    rows, cols = depth_m.shape
    v, u = np.mgrid[0:rows:grid, 0:cols:grid]
    z = depth_m[::grid, ::grid].astype(np.float64).ravel()
    ok = seen[::grid, ::grid].ravel() & (z > 0)
    if ok.sum() < MIN_SUPPORT_SAMPLES:
        return flat
    z = z[ok]
    design = np.stack([u.ravel()[ok], v.ravel()[ok], np.ones(int(ok.sum()))], axis=1).astype(np.float64)
    inverse = 1.0 / z
    triples = np.random.default_rng(0).integers(0, len(z), size=(SUPPORT_HYPOTHESES, 3))
    systems = design[triples]
    solvable = np.abs(np.linalg.det(systems)) > 1e-9
    hypotheses = np.linalg.solve(systems[solvable], inverse[triples[solvable]][..., None])[..., 0]
    hypotheses = np.vstack([hypotheses, [0.0, 0.0, 1.0 / z_ref]])  # the flat reference competes too

    def inliers(coeffs: np.ndarray) -> np.ndarray:
        """[sample] for one plane's coefficients, [sample, plane] for rows of them."""
        depth = 1.0 / np.maximum(design @ coeffs.T, 1e-6)
        return np.abs(depth - (z[:, None] if coeffs.ndim > 1 else z)) < cfg.support_band_m

    counts = inliers(hypotheses).sum(axis=0)
    coeffs = hypotheses[int(np.argmax(counts))]
    keep = inliers(coeffs)
    for _ in range(2):  # refine on the plane's own samples
        if keep.sum() < MIN_SUPPORT_SAMPLES:
            break
        coeffs = np.linalg.lstsq(design[keep], inverse[keep], rcond=None)[0]
        keep = inliers(coeffs)
    share = float(keep.mean())
    return Support(tuple(float(k) for k in coeffs), share >= cfg.support_min_share, share)


def scale_depth(depth_m: np.ndarray, centre: tuple[float, float], side: float, z_ref: float,
                cfg: PreprocessConfig) -> float:
    """The depth the metric view takes its scale at: the median depth of what stands on the support plane in the
    window (so an object's top keeps its size in model pixels at any height), or z_ref when nothing does."""
    height, width = depth_m.shape[:2]
    step = max(1, int(side // 64))
    x0, x1 = max(0, int(centre[0] - side / 2)), min(width, int(centre[0] + side / 2) + 1)
    y0, y1 = max(0, int(centre[1] - side / 2)), min(height, int(centre[1] + side / 2) + 1)
    window = np.asarray(depth_m[y0:y1:step, x0:x1:step], np.float32)
    seen = valid_depth_mask(window)
    window = np.where(seen, window, np.float32(0.0))
    if window.shape[0] < 2 or window.shape[1] < 2:
        return z_ref
    plane = fit_support(window, seen, z_ref, cfg, grid_px=2).depth_map(*window.shape)
    above = seen & (plane - window > cfg.object_relief_m)
    return float(np.median(window[above])) if above.sum() >= MIN_OBJECT_SAMPLES else z_ref


@dataclass(frozen=True)
class View:
    """What the model's input shows, in its pixels, beyond the input itself: the height of every pixel above the
    support (metres, unclipped, holes inpainted), which pixels hold a reading of the frame (`seen`: not a hole,
    not padding beyond the frame), the depth itself (holes inpainted, padding on the support), and the support that
    was found. Validity is judged on it; a chord's ends are placed in space at their own depths."""

    height_m: np.ndarray
    depth_m: np.ndarray
    seen: np.ndarray
    support: Support
    crop: Crop
    in_frame: np.ndarray  # pixels inside the frame (not the crop's padding): the edge of what the camera saw


def pad_mask(crop: Crop, frame_shape: tuple[int, ...]) -> np.ndarray:
    """Model pixels whose centre falls outside the frame (the crop's padding)."""
    u = (np.arange(crop.out_width) + 0.5) / crop.scale - 0.5 + crop.x0
    v = (np.arange(crop.out_height) + 0.5) / crop.scale - 0.5 + crop.y0
    rows, cols = frame_shape[:2]
    outside_u = (u < -0.5) | (u > cols - 0.5)
    outside_v = (v < -0.5) | (v > rows - 0.5)
    return outside_v[:, None] | outside_u[None, :]


def depth_view(depth_m: np.ndarray, crop: Crop, cfg: PreprocessConfig) -> tuple[np.ndarray, View]:
    """The network's depth channel for one frame, and the view it shows.

    The support is fitted to the readings alone; the padding then reads as the support (relief 0) and the holes
    are inpainted, so the network sees what it was trained on while validity knows what was guessed.
    """
    small = resample_depth(depth_m, crop)
    seen = valid_depth_mask(small)
    if not seen.any():
        raise NoValidDepth("depth has no valid reading inside the crop")
    z_ref = crop.z_ref if crop.z_ref is not None else float(np.median(small[seen]))
    support = fit_support(small, seen, z_ref, cfg)
    plane = support.depth_map(*small.shape)
    pad = pad_mask(crop, depth_m.shape)
    small[pad] = plane[pad]
    filled = inpaint_depth(small, cfg.inpaint_radius_px)
    height_m = plane - filled
    view = View(height_m=height_m, depth_m=filled, seen=seen, support=support, crop=crop, in_frame=~pad)
    if cfg.kind == "metric":
        return np.clip(height_m / cfg.relief_scale_m, -1.0, 1.0).astype(np.float32), view
    return normalise_depth(filled, cfg), view


def input_relief_m(x: np.ndarray, cfg: PreprocessConfig) -> np.ndarray | None:
    """The height above the support plane, in metres, that a metric input [C, H, W] holds in its depth channel (the
    last); None for paper inputs, whose depth is min-max normalised. Heights beyond +-relief_scale_m read as clipped.
    Evaluation measures chords in it; serving measures them in the unclipped `View.height_m`."""
    return x[-1] * np.float32(cfg.relief_scale_m) if cfg.kind == "metric" else None


def preprocess_view(
    depth_m: np.ndarray, rgb: np.ndarray | None, mode: str, cfg: PreprocessConfig, crop: Crop
) -> tuple[np.ndarray, View]:
    """Frame -> network input [C, out_height, out_width] float32 (input_size square unless the crop is a whole
    view), channels as the mode names them, and its View.

    RGB in [0, 1]; depth in [0, 1] (paper) or relief in [-1, 1] (metric). `crop` comes from `choose_crop`.
    """
    depth, view = depth_view(depth_m, crop, cfg)
    if mode == "depth":
        return depth[np.newaxis], view
    if mode not in ("grey_depth", "rgbd"):
        raise ValueError(f"unknown mode {mode!r}")
    if rgb is None:
        raise ValueError(f"mode {mode} needs an rgb image")
    colour = crop_resize(rgb, crop)  # resized while still uint8: a third of the bytes to move
    if mode == "grey_depth":
        colour = cv2.cvtColor(colour, cv2.COLOR_RGB2GRAY)[..., np.newaxis]
    out = np.empty((colour.shape[2] + 1, crop.out_height, crop.out_width), np.float32)
    np.multiply(colour.transpose(2, 0, 1), np.float32(1.0 / cfg.rgb_scale), out=out[:-1], casting="unsafe")
    out[-1] = depth
    return out, view


def preprocess(
    depth_m: np.ndarray, rgb: np.ndarray | None, mode: str, cfg: PreprocessConfig, crop: Crop
) -> np.ndarray:
    """The network input alone (training and evaluation need no View)."""
    return preprocess_view(depth_m, rgb, mode, cfg, crop)[0]
