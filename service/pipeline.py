"""One grasp request from raw body bytes to the response: decode -> validate -> preprocess -> ORT ->
postprocess -> frame pixels -> geometry -> validity.

Runs entirely in one worker thread (off the event loop) so the stages add no hand-offs between threads.
Pre- and postprocessing are the shared seam (`service.preprocess`, `service.postprocess`) that training and
evaluation use too; nothing here re-implements them. `timing_ms.total` is the paper's planning time: from the
raw bytes received to the 5D grasp; optional extras (maps, overlay) are made after it.
"""

from __future__ import annotations

import base64
import io
import time
from concurrent.futures import Executor, ThreadPoolExecutor, wait
from dataclasses import dataclass, replace

import cv2
import numpy as np

from service.body import GraspInput, parse_body
from service.decode import decode_depth, decode_rgb
from service.errors import invalid
from service.geometry import Pinhole, centre_depth, rigid_transform, to_robot, validity, with_frame_width
from service.gripper import Gripper
from service.metrics import Metrics
from service.occupied import Window, bounding_window, infer_windows, view_windows
from service.overlay import overlay_png
from service.plausible import check_depth_range, check_principal_point, check_support_height, check_translation
from service.postprocess import PEAK_POOL, PixelGrasp, candidates, smooth_maps
from service.preprocess import Crop, NoValidDepth, View, choose_crop, preprocess_view, valid_depth_mask
from service.registry import LoadedModel, Registry
from service.settings import Settings


class Stopwatch:
    def __init__(self, t0: float) -> None:
        self.t0 = self.last = t0
        self.ms: dict[str, float] = {}

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.ms[stage] = round((now - self.last) * 1000, 3)
        self.last = now

    def total(self) -> None:
        self.ms["total"] = round((time.perf_counter() - self.t0) * 1000, 3)


@dataclass
class Frame:
    """A decoded, validated request: metric depth, optional RGB, camera and options."""

    depth_m: np.ndarray
    rgb: np.ndarray | None
    camera: Pinhole
    T_base_camera: np.ndarray | None
    request: GraspInput


def decode_frame(req: GraspInput, settings: Settings, side: Executor) -> Frame:
    """Decode and validate; the colour image decodes on a side thread meanwhile (OpenCV releases the GIL)."""
    r = req.rgb
    max_pixels = settings.max_pixels
    rgb_job = side.submit(decode_rgb, r.data, r.encoding, r.width, r.height, max_pixels) if r is not None else None
    d = req.depth
    try:
        depth_m = decode_depth(d.data, d.encoding, req.depth_scale, d.width, d.height, max_pixels)
    except Exception:
        if rgb_job is not None:
            wait([rgb_job])  # the depth error is the one reported; the colour job is only waited for
        raise
    rgb = rgb_job.result() if rgb_job is not None else None
    if rgb is not None:
        if rgb.shape[:2] != depth_m.shape:
            raise invalid(f"rgb is {rgb.shape[1]}x{rgb.shape[0]} but depth is {depth_m.shape[1]}x{depth_m.shape[0]}",
                          "rgb", "size_mismatch")
    height, width = depth_m.shape
    k = req.intrinsics
    for name, declared, actual in (("width", k.width, width), ("height", k.height, height)):
        if declared is not None and declared != actual:
            raise invalid(f"intrinsics {name} {declared} but the image has {actual}", f"intrinsics.{name}",
                          "size_mismatch")
    valid = valid_depth_mask(depth_m)
    if not valid.any():
        raise invalid("depth has no valid reading (all zero, NaN or inf)", "depth", "no_valid_depth")
    check_depth_range(depth_m, valid, settings.max_depth_m,
                      req.depth_scale_field if req.depth_scale is not None else None)
    camera = Pinhole(*k.pinhole())
    check_principal_point(camera.cx, camera.cy, width, height, k.K is not None)
    T = None
    if req.extrinsics is not None:
        try:
            T = rigid_transform(req.extrinsics)
        except ValueError as exc:
            raise invalid(str(exc), "extrinsics", "non_rigid") from exc
        check_translation(T, settings.max_translation_m)
    else:
        for name in ("workspace", "table_z"):
            if getattr(req.options, name) is not None:
                raise invalid(f"{name} is in the base frame and needs extrinsics", f"options.{name}")
    return Frame(depth_m, rgb, camera, T, req)


def model_input(frame: Frame, model: LoadedModel) -> tuple[np.ndarray, View]:
    cfg, cam, options = model.manifest.preprocess, frame.camera, frame.request.options
    whole = model.any_size and options.view == "whole"
    try:
        crop = choose_crop(frame.depth_m, cfg, (cam.fx + cam.fy) / 2, options.roi, whole)
    except NoValidDepth as exc:
        raise invalid(str(exc), "depth", "no_valid_depth") from exc
    except ValueError as exc:
        raise invalid(str(exc), "options.roi", "roi_outside_frame") from exc
    try:
        x, view = preprocess_view(frame.depth_m, frame.rgb, model.manifest.mode, cfg, crop)
    except NoValidDepth as exc:
        raise invalid(str(exc), "depth", "no_valid_depth") from exc
    if frame.T_base_camera is not None and view.support.found:
        cu, cv = (crop.out_width - 1) / 2, (crop.out_height - 1) / 2
        u, v = crop.model_to_frame(cu, cv)
        support_camera = frame.camera.deproject(u, v, view.support.depth_at(cu, cv))
        check_support_height(frame.T_base_camera, support_camera, frame.request.depth_scale,
                             frame.request.depth_scale_field)
    return x, view


def infer_view(model: LoadedModel, x: np.ndarray, view: View) -> tuple[dict[str, np.ndarray], list[Window] | None]:
    """The network's maps of the view, and the windows it ran on (`service.occupied.view_windows`; None: all of
    it)."""
    windows = view_windows(model.manifest.preprocess, model.any_size, view)
    return infer_windows(model.infer, x, windows), windows


def to_frame_pixels(g: PixelGrasp, crop: Crop) -> PixelGrasp:
    """Map-pixel grasp -> frame pixels; the crop has one scale on both axes, so the angle is unchanged and widths
    scale."""
    u, v = crop.model_to_frame(g.u, g.v)
    return replace(g, u=u, v=v, width_px=g.width_px / crop.scale)


def frame_grasps(outputs: dict[str, np.ndarray], model: LoadedModel, view: View, frame: Frame,
                 gripper: Gripper, window_px: int) -> tuple[list[PixelGrasp], list[dict]]:
    """The network's maps -> the response's grasps and their frame-pixel grasps: the best valid ones first (up to
    top_k), then, unless invalid ones are dropped, the best invalid ones to fill top_k. Candidates are decoded in
    ranking order until top_k valid ones are found or the pool is spent, the relief's own peaks only while none is
    valid (`service.postprocess.candidates`); non-finite ones are skipped."""
    m, options = model.manifest, frame.request.options
    valid: list[tuple[PixelGrasp, dict]] = []
    invalid: list[tuple[PixelGrasp, dict]] = []
    found = candidates(outputs["q"][0, 0], outputs["cos2"][0, 0], outputs["sin2"][0, 0], outputs["width"][0, 0],
                       m.postprocess, max(options.top_k, PEAK_POOL), options.min_quality,
                       m.preprocess.model_px_per_m, view=view, gripper=gripper, look_further=lambda: not valid)
    for g in found:
        if not np.isfinite([g.u, g.v, g.angle, g.width_px]).all():
            continue
        pixel = to_frame_pixels(g, view.crop)
        out = grasp_json(pixel, frame, window_px, gripper)
        (valid if out["valid"] else invalid).append((pixel, out))
        if len(valid) == options.top_k:
            break
    chosen = valid if options.drop_invalid else valid + invalid[: options.top_k - len(valid)]
    return [p for p, _ in chosen], [g for _, g in chosen]


def grasp_json(g: PixelGrasp, frame: Frame, window_px: int, gripper: Gripper) -> dict:
    """One grasp of the response; its reason is the view's (`service.executable`) or else the base frame's."""
    options = frame.request.options
    z = centre_depth(frame.depth_m, g.u, g.v, window_px)
    reason = g.reason
    if z is None:  # a hole wider than the widened window: answer with the scene's median and flag it
        reason, z = reason or "no_depth", float(np.median(frame.depth_m[valid_depth_mask(frame.depth_m)]))
    T = frame.T_base_camera if frame.T_base_camera is not None else np.eye(4)
    g = with_frame_width(g, z, frame.camera)
    r = to_robot(g, z, frame.camera, T)
    if reason is None and options.roi is not None:
        x, y, w, h = options.roi
        if not (x <= g.u < x + w and y <= g.v < y + h):
            reason = "outside_roi"
    if reason is None:
        box = (options.workspace.min, options.workspace.max) if options.workspace is not None else None
        widest = options.max_width_m
        if options.gripper is not None:
            widest = min(gripper.max_width_m, widest or np.inf)
        reason = validity(r.position, box, options.table_z, r.width_m, widest)
    return {
        "quality": round(g.quality, 6),
        "ranking": round(g.ranking, 6) if g.ranking is not None else None,
        "valid": reason is None,
        "reason": reason,
        "pixel": {"u": g.u, "v": g.v, "angle": g.angle, "width_px": g.width_px},
        "camera": dict(zip("xyz", map(float, r.camera), strict=True)),
        "robot": {
            **dict(zip("xyz", map(float, r.position), strict=True)),
            "yaw": r.yaw,
            "width_m": r.width_m,
            "quaternion": [float(q) for q in r.quaternion],
            "approach": [float(a) for a in r.approach],
        },
    }


def crop_json(crop: Crop) -> dict:
    """The response's crop: size and out_size are the longer side's (a square crop's side), so a client that maps
    model pixels by size / out_size keeps the right scale; width and height say what a rectangle covers."""
    return {"x0": crop.x0, "y0": crop.y0, "size": crop.size, "out_size": crop.out_size, "width": crop.width,
            "height": crop.height, "out_width": crop.out_width, "out_height": crop.out_height}


def encode_maps(outputs: dict[str, np.ndarray], model: LoadedModel, crop: Crop, fmt: str,
                windows: list[Window] | None) -> dict:
    """The smoothed maps in model pixels; `windows` ([top, bottom, left, right] each, model pixels) are where the
    network ran, the maps being 0 outside them (None: everywhere); `window` is the rectangle around them all."""
    q, angle, width_px = smooth_maps(
        outputs["q"][0, 0], outputs["cos2"][0, 0], outputs["sin2"][0, 0], outputs["width"][0, 0],
        model.manifest.postprocess, model.manifest.preprocess.model_px_per_m,
    )
    ranges = {"q": (q, 0.0, 1.0), "angle": (angle, -np.pi / 2, np.pi / 2), "width_px": (width_px, 0.0, None)}
    window = bounding_window(windows)
    maps: dict = {"format": fmt, "crop": crop_json(crop), "window": None if window is None else list(window),
                  "windows": None if windows is None else [list(w) for w in windows]}
    for name, (values, low, high) in ranges.items():
        if fmt == "npy":
            buf = io.BytesIO()
            np.save(buf, values.astype(np.float32), allow_pickle=False)
            maps[name] = {"data": base64.b64encode(buf.getvalue()).decode(), "offset": 0.0, "scale": 1.0}
            continue
        top = float(values.max()) if high is None else high
        scale = max(top - low, 1e-9) / 65535.0
        stored = np.clip(np.round((values - low) / scale), 0, 65535).astype(np.uint16)
        ok, buf = cv2.imencode(".png", stored)
        maps[name] = {"data": base64.b64encode(buf.tobytes()).decode(), "offset": float(low), "scale": scale}
    return maps


class GraspPipeline:
    def __init__(self, registry: Registry, settings: Settings, metrics: Metrics) -> None:
        self.registry, self.settings, self.metrics = registry, settings, metrics
        self.side = ThreadPoolExecutor(settings.max_in_flight, thread_name_prefix="grasp-decode")

    def close(self) -> None:
        self.side.shutdown(wait=True)

    def run(self, body: bytes, content_type: bytes, t0: float) -> dict:
        """Raw body -> response dict; t0 is when the last body byte arrived."""
        with self.registry.cores.request():  # while it lasts, other requests' inferences get one core each
            return self._run(body, content_type, t0)

    def _run(self, body: bytes, content_type: bytes, t0: float) -> dict:
        clock = Stopwatch(t0)
        req = parse_body(body, content_type)
        frame = decode_frame(req, self.settings, self.side)
        model = self.registry.choose(req.options.mode, frame.rgb is not None, req.options.model)
        clock.lap("decode")
        x, view = model_input(frame, model)
        clock.lap("preprocess")
        outputs, windows = infer_view(model, x, view)
        clock.lap("inference")
        m = model.manifest
        pixel, grasps = frame_grasps(outputs, model, view, frame, req.options.gripper_geometry(),
                                     self.settings.depth_window_px)
        drawn = list(zip(pixel, (g["valid"] for g in grasps), strict=True))
        clock.lap("postprocess")
        clock.total()
        self.metrics.observe_stages(m.name, clock.ms)
        response: dict = {
            "grasps": grasps,
            "frame": "base" if frame.T_base_camera is not None else "camera",
            "model": {"name": m.name, "mode": m.mode, "version": m.version, "sha256": m.sha256},
            "timing_ms": clock.ms,
        }
        if req.options.return_maps:
            response["maps"] = encode_maps(outputs, model, view.crop, req.options.maps_format, windows)
        if req.options.return_overlay:
            response["overlay"] = base64.b64encode(overlay_png(frame.depth_m, frame.rgb, drawn)).decode()
        return response
