"""Height-dependent depth noise of a short-range structured-light / active-stereo sensor (SR300, D400).

The paper's observation is that real depth gets noisier and sparser as the camera rises; this module
is where the simulated data gets that property. Applied to a clean metric depth image it adds, in order:

1. Lateral jitter: each pixel reads the depth of a neighbour displaced by N(0, s_l) pixels, with
   s_l = `lateral_px_at_ref` * z / z_ref (Handa et al. 2014, ICL-NUIM, shift the depth map by Gaussian
   pixel offsets; Nguyen et al. 2012 measure s_l ~ 0.8 px for a Kinect).
2. Axial noise: N(0, s_z) with s_z = k z^2 + c theta^2 / (pi/2 - theta)^2 / sqrt(z), theta the angle between
   surface normal and viewing ray. The z^2 law is Intel's D400 depth RMS formula
   RMS = z^2 * subpixel / (f * baseline); k = 0.004 /m gives 1.0 mm at 0.5 m, the figure for this sensor
   class. The angle term is the one of Nguyen, Izadi and Lovell (2012, "Modeling Kinect sensor noise
   for improved 3D reconstruction and tracking"), c = 0.0001 m.
3. Quantisation in disparity space (Handa et al. 2014): d = f b / z rounded to 1/8 pixel, with
   f b = 474 px * 0.05 m, so depth steps are z^2 / (8 f b) (1.3 mm at 0.5 m).
4. Missing pixels (0): projector shadows beside depth discontinuities (a pixel is dropped when a nearer
   pixel to its right covers it from a projector 5 cm to the side), random loss along discontinuities,
   steep surfaces (theta beyond 70 deg) and dark surfaces (low IR return), blob-shaped random dropouts,
   glare (when `glare_at_ref` > 0: holes seeded on bright surfaces facing the camera, where a shiny
   object saturates a stereo camera's IR image), and readings outside 0.2-1.5 m. Every random term is
   scaled by (z / z_ref)^2, so sparsity grows with height as it did on the paper's SR300.

It works on arrays only; it does not render and does not know about datasets.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from service.camera import Pinhole


@dataclass(frozen=True)
class NoiseConfig:
    """The sensor model's constants; the numbered terms are the module docstring's."""

    ref_height_m: float = 0.5  # z_ref: the depth the `*_at_ref` rates and the lateral jitter are given at
    axial_coeff_per_m: float = 0.004  # 2. k of the z^2 law (1.0 mm at 0.5 m)
    angle_coeff_m: float = 0.0001  # 2. c of the grazing-angle term
    lateral_px_at_ref: float = 0.5  # 1. s_l at z_ref, pixels
    focal_baseline_px_m: float = 23.7  # 3. f b of the disparity (474 px * 0.05 m); also casts the shadows
    subpixel: float = 0.125  # 3. the disparity step, pixels
    edge_jump_m: float = 0.008  # 4. a depth step this large across 3 x 3 pixels is a discontinuity
    edge_drop_at_ref: float = 0.35  # 4. chance that a discontinuity pixel reads nothing at z_ref
    steep_angle_deg: float = 70.0  # 4. surfaces steeper than this start to lose readings
    steep_drop_at_ref: float = 0.6  # 4. ... and lose this fraction at 90 deg, at z_ref
    dark_luminance: float = 0.12  # 4. luminance (0-1) below which the IR return fades
    dark_drop_at_ref: float = 0.5  # 4. chance that a black pixel reads nothing at z_ref
    dropout_at_ref: float = 0.0015  # 4. random dropout seeds per pixel at z_ref
    dropout_blob_px: int = 7  # 4. ... each grown to a disc this wide
    glare_at_ref: float = 0.0  # 4. seeds of glare holes per bright pixel facing the camera (0: none)
    glare_blob_px: int = 15  # 4. ... each grown to a disc this wide
    glare_luminance: float = 0.8  # 4. what counts as bright
    glare_angle_deg: float = 25.0  # 4. facing: the surface normal within this of the viewing ray
    height_exponent: float = 2.0  # every random loss scales as (z / z_ref) to this power
    min_range_m: float = 0.2  # 4. readings outside the sensor's range are missing
    max_range_m: float = 1.5
    projector_shadow: bool = True  # 4. drop what the projector, 5 cm to the side, cannot light

    def to_dict(self) -> dict:
        return asdict(self)


def axial_sigma_m(z_m: np.ndarray | float, cfg: NoiseConfig = NoiseConfig()) -> np.ndarray:
    """Axial noise sigma of a surface facing the camera at depth z (the z^2 law)."""
    return cfg.axial_coeff_per_m * np.square(z_m)


def surface_angle(depth_m: np.ndarray, intr: Pinhole) -> np.ndarray:
    """Angle (rad) between each pixel's surface normal and its viewing ray, from the depth image."""
    h, w = depth_m.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    pts = intr.deproject(u, v, depth_m)
    du = np.gradient(pts, axis=1)
    dv = np.gradient(pts, axis=0)
    n = np.cross(du, dv)
    n /= np.linalg.norm(n, axis=2, keepdims=True) + 1e-12
    ray = pts / (np.linalg.norm(pts, axis=2, keepdims=True) + 1e-12)
    return np.arccos(np.clip(np.abs(np.sum(n * ray, axis=2)), 0.0, 1.0))


def _projector_shadow(depth_m: np.ndarray, cfg: NoiseConfig, max_px: int = 24) -> np.ndarray:
    """Pixels the projector (offset along +u) cannot light: a nearer pixel k to the right has d' >= d + k."""
    disparity = cfg.focal_baseline_px_m / np.maximum(depth_m, 1e-6)
    shadow = np.zeros(depth_m.shape, bool)
    for k in range(1, max_px + 1):
        shadow[:, :-k] |= disparity[:, k:] >= disparity[:, :-k] + k
    return shadow


def add_depth_noise(depth_m: np.ndarray, rgb: np.ndarray | None, intr: Pinhole, rng: np.random.Generator,
                    cfg: NoiseConfig = NoiseConfig()) -> np.ndarray:
    """Noisy float32 depth in metres with 0 where the sensor gives no reading."""
    depth = depth_m.astype(np.float32)
    h, w = depth.shape
    height_factor = (depth / cfg.ref_height_m) ** cfg.height_exponent
    theta = surface_angle(depth, intr)

    sigma_px = cfg.lateral_px_at_ref * depth / cfg.ref_height_m
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    map_u = u + rng.normal(0.0, 1.0, (h, w)).astype(np.float32) * sigma_px
    map_v = v + rng.normal(0.0, 1.0, (h, w)).astype(np.float32) * sigma_px
    noisy = cv2.remap(depth, map_u, map_v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    theta = cv2.remap(theta.astype(np.float32), map_u, map_v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)

    grazing = np.minimum(theta, np.pi / 2 - 1e-3)
    sigma = axial_sigma_m(noisy, cfg) + cfg.angle_coeff_m * grazing**2 / (np.pi / 2 - grazing) ** 2 / np.sqrt(noisy)
    noisy = noisy + rng.normal(0.0, 1.0, (h, w)).astype(np.float32) * sigma.astype(np.float32)
    disparity = cfg.focal_baseline_px_m / np.maximum(noisy, 1e-6)
    steps = np.maximum(np.round(disparity / cfg.subpixel), 1.0)
    noisy = (cfg.focal_baseline_px_m / (steps * cfg.subpixel)).astype(np.float32)

    missing = np.zeros((h, w), bool)
    if cfg.projector_shadow:
        missing |= _projector_shadow(depth, cfg)
    kernel = np.ones((3, 3), np.uint8)
    jump = cv2.dilate(depth, kernel) - cv2.erode(depth, kernel) > cfg.edge_jump_m
    missing |= jump & (rng.random((h, w)) < cfg.edge_drop_at_ref * height_factor)
    steep = np.clip((theta - np.deg2rad(cfg.steep_angle_deg)) / np.deg2rad(90.0 - cfg.steep_angle_deg), 0.0, 1.0)
    missing |= rng.random((h, w)) < steep * cfg.steep_drop_at_ref * height_factor
    if rgb is not None:
        luminance = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
        darkness = np.clip(1.0 - luminance / cfg.dark_luminance, 0.0, 1.0)
        missing |= rng.random((h, w)) < darkness * cfg.dark_drop_at_ref * height_factor
        if cfg.glare_at_ref > 0:
            facing = (luminance > cfg.glare_luminance) & (theta < np.deg2rad(cfg.glare_angle_deg))
            glare = (facing & (rng.random((h, w)) < cfg.glare_at_ref * height_factor)).astype(np.uint8)
            spot = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cfg.glare_blob_px, cfg.glare_blob_px))
            missing |= cv2.dilate(glare, spot).astype(bool) & (luminance > cfg.glare_luminance * 0.8)
    seeds = (rng.random((h, w)) < cfg.dropout_at_ref * height_factor).astype(np.uint8)
    blob = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cfg.dropout_blob_px, cfg.dropout_blob_px))
    missing |= cv2.dilate(seeds, blob).astype(bool)
    missing |= (noisy < cfg.min_range_m) | (noisy > cfg.max_range_m)
    noisy[missing] = 0.0
    return noisy


def synthetic_scene(height_m: float, intr: Pinhole) -> tuple[np.ndarray, np.ndarray]:
    """A table `height_m` below a top-down camera with a 4 x 10 x 3 cm box and a dark patch on it."""
    depth = np.full((intr.height, intr.width), height_m, np.float32)
    rgb = np.full((intr.height, intr.width, 3), 170, np.uint8)
    bw, bl = int(0.04 * intr.fx / height_m), int(0.10 * intr.fy / height_m)
    u0, v0 = int(intr.cx), int(intr.cy)
    depth[v0 - bl // 2: v0 + bl // 2, u0 - bw // 2: u0 + bw // 2] = height_m - 0.03
    pw = int(0.05 * intr.fx / height_m)
    rgb[v0 - pw: v0 + pw, u0 + 2 * bw: u0 + 2 * bw + 2 * pw] = 10
    return depth, rgb


def noise_curve(heights_m: np.ndarray, intr: Pinhole, seed: int = 0,
                cfg: NoiseConfig = NoiseConfig()) -> dict:
    """Measured sigma (on valid flat pixels) and missing fraction of `synthetic_scene` per height."""
    rng = np.random.default_rng(seed)
    sigmas, missing = [], []
    for height in heights_m:
        depth, rgb = synthetic_scene(float(height), intr)
        noisy = add_depth_noise(depth, rgb, intr, rng, cfg)
        flat = cv2.erode((np.abs(depth - height) < 1e-6).astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
        valid = flat & (noisy > 0)
        sigmas.append(float(np.std(noisy[valid] - depth[valid])))
        missing.append(float(np.mean(noisy == 0)))
    return {"height_m": [float(h) for h in heights_m], "sigma_m": sigmas, "missing_fraction": missing,
            "model_sigma_m": [float(axial_sigma_m(h, cfg)) for h in heights_m], "config": cfg.to_dict()}


def plot_noise_curve(curve: dict, path: str) -> None:
    """Plot of sigma and missing-pixel fraction against camera height."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    hs = np.array(curve["height_m"]) * 100
    ax[0].plot(hs, np.array(curve["sigma_m"]) * 1000, "o-", label="measured (flat table)")
    ax[0].plot(hs, np.array(curve["model_sigma_m"]) * 1000, "--", label="k z^2")
    ax[0].set(xlabel="camera height (cm)", ylabel="depth sigma (mm)", title="Axial noise")
    ax[0].legend()
    ax[1].plot(hs, np.array(curve["missing_fraction"]) * 100, "o-")
    ax[1].set(xlabel="camera height (cm)", ylabel="missing pixels (%)", title="Missing depth")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
