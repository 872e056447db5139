"""Request and response models of the v1 HTTP API (`/grasp`, `/v1/...`), with the exact field names of its contract.
The Open Inference Protocol's models for the bare network under `/v2` are `schemas_v2.py`'s.

Only shape and value checks that need no image live here (finite, positive, lengths); checks that need the
decoded frame (sizes, roi inside the frame, rigid extrinsics) run in the pipeline. Units are in the names or the
field descriptions; frames follow the project conventions (camera = optical frame, base = REP-103).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from service.gripper import DEFAULT as DEFAULT_GRIPPER
from service.gripper import Gripper, gripper

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
# Bounds wide enough for any real camera, narrow enough that the geometry cannot overflow or underflow.
MIN_FOCAL_PX, MAX_FOCAL_PX = 50.0, 20_000.0  # beyond these no real camera: a typo, or the wrong units
Focal = Annotated[float, Field(ge=MIN_FOCAL_PX, le=MAX_FOCAL_PX, allow_inf_nan=False)]
Principal = Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Row4 = Annotated[list[Finite], Field(min_length=4, max_length=4)]
Mode = Literal["depth", "grey_depth", "rgbd"]
Side = Annotated[int, Field(ge=1, le=1 << 16)]

ENCODING_HELP = (
    "png | tiff | npy | jpeg (rgb only), or a ROS encoding for raw row-major bytes: 16UC1 / 32FC1 (depth), "
    "rgb8 (rgb), which need width and height. Omitted: sniffed from the file's magic bytes."
)


class DepthImage(BaseModel):
    data: str = Field(description="base64 of the image file (PNG 16-bit, TIFF float32, NPY) or of raw bytes")
    encoding: str | None = Field(None, description=ENCODING_HELP, examples=["png"])
    depth_scale: Positive | None = Field(
        None, description="metres per stored unit; default 0.001 for 16-bit, 1.0 for float32"
    )
    width: Side | None = None
    height: Side | None = None


class RgbImage(BaseModel):
    data: str = Field(description="base64 of an 8-bit PNG / JPEG, or raw rgb8 bytes; registered to depth")
    encoding: str | None = Field(None, description=ENCODING_HELP, examples=["png"])
    width: Side | None = None
    height: Side | None = None


class Intrinsics(BaseModel):
    """Pinhole intrinsics in pixels of the frame as sent: {fx, fy, cx, cy} or ROS CameraInfo.K (row-major 3x3)."""

    fx: Focal | None = None
    fy: Focal | None = None
    cx: Principal | None = None
    cy: Principal | None = None
    K: Annotated[list[Finite], Field(min_length=9, max_length=9)] | None = None
    width: Side | None = Field(None, description="checked against the image when given")
    height: Side | None = Field(None, description="checked against the image when given")

    @model_validator(mode="after")
    def _complete(self) -> Intrinsics:
        if self.K is not None:
            k = self.K
            if not (MIN_FOCAL_PX <= k[0] <= MAX_FOCAL_PX and MIN_FOCAL_PX <= k[4] <= MAX_FOCAL_PX):
                raise ValueError(f"K[0] (fx) and K[4] (fy) must be focal lengths of {MIN_FOCAL_PX:g} to "
                                 f"{MAX_FOCAL_PX:g} px")
            if abs(k[2]) > 1e6 or abs(k[5]) > 1e6:
                raise ValueError("K[2] (cx) and K[5] (cy) must lie within 1e6 px")
            if abs(k[6]) > 1e-9 or abs(k[7]) > 1e-9 or abs(k[8] - 1) > 1e-9:
                raise ValueError("K's last row must be [0, 0, 1]")
        elif None in (self.fx, self.fy, self.cx, self.cy):
            raise ValueError("give fx, fy, cx and cy, or K")
        return self

    def pinhole(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) whichever way they were sent."""
        if self.K is not None:
            return self.K[0], self.K[4], self.K[2], self.K[5]
        return self.fx, self.fy, self.cx, self.cy  # type: ignore[return-value]


class Workspace(BaseModel):
    """Axis-aligned box in the base frame, metres; grasps outside are invalid (paper's Algorithm 1)."""

    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> Workspace:
        if any(lo > hi for lo, hi in zip(self.min, self.max, strict=True)):
            raise ValueError("workspace min must not exceed max")
        return self


Metres = Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)]


class GripperOptions(BaseModel):
    """The robot's parallel-jaw gripper: a preset, with any of its figures overridden (metres)."""

    model_config = ConfigDict(extra="forbid")

    preset: Literal["panda", "robotiq_2f85"] = Field("panda", description="Franka's hand or Robotiq's 2F-85")
    max_opening_m: Metres | None = Field(None, description="widest opening; wider chords (plus margin) are too_wide")
    jaw_reach_m: Metres | None = Field(None, description="how far the pads go below the surface at the centre")
    pad_gap_m: Metres | None = Field(None, description="narrowest gap a pad goes down into")
    pad_width_m: Metres | None = Field(None, description="a finger's extent across the closing line")
    finger_thickness_m: Metres | None = Field(None, description="a finger's extent along the closing line")
    opening_margin_m: Annotated[float, Field(ge=0.0, le=1.0)] | None = Field(
        None, description="opened to the chord plus this before closing")
    friction: Annotated[float, Field(gt=0.0, le=5.0)] | None = Field(
        None, description="pad-object friction coefficient: faces more oblique than atan(friction) are `oblique`")

    def geometry(self) -> Gripper:
        return gripper(self.preset, **self.model_dump(exclude={"preset"}))


class Options(BaseModel):
    model_config = ConfigDict(extra="forbid")  # a misspelt option must not be ignored silently

    mode: Mode | None = Field(None, description="which model; default: best loaded model for the channels sent")
    model: Annotated[str, Field(min_length=1, max_length=128, pattern=r"^[A-Za-z0-9_.-]+$")] | None = Field(
        None, description="a loaded model by name (see /v1/models), e.g. the int8 variant ugnet_rgbd_int8; "
        "takes precedence over mode"
    )
    roi: Annotated[list[int], Field(min_length=4, max_length=4)] | None = Field(
        None, description="[x, y, w, h] in frame pixels: the view narrows to the square around it (never rescaled) "
        "and grasps outside it are invalid (outside_roi)"
    )
    view: Literal["whole", "square"] = Field(
        "whole", description="whole: the network sees the whole frame (or roi) at its trained scale; square: one "
        "trained-size square at the frame's (or roi's) centre, several times cheaper")
    top_k: int = Field(1, ge=1, le=100, description="grasps returned, best first, after non-maximum suppression")
    min_quality: float = Field(0.0, ge=0.0, le=1.0)
    workspace: Workspace | None = None
    table_z: Finite | None = Field(None, description="base-frame z of the table; grasps not above it are invalid")
    max_width_m: Annotated[float, Field(gt=0.0, le=10.0)] | None = Field(
        None, description="the gripper's largest opening; wider grasps are invalid (too_wide)"
    )
    gripper: GripperOptions | None = Field(
        None, description="the gripper planned for (finger clearance, descent, opening); omitted: a Panda hand's "
        "geometry, with no opening limit but max_width_m")
    drop_invalid: bool = Field(False, description="drop invalid grasps instead of flagging them")
    return_maps: bool = Field(False, description="return the Q / angle / width maps (model-input pixels)")
    maps_format: Literal["png", "npy"] = Field("png", description="png: 16-bit with offset/scale; npy: float32")
    return_overlay: bool = Field(False, description="return a PNG of the frame with the grasps drawn")

    def gripper_geometry(self) -> Gripper:
        return DEFAULT_GRIPPER if self.gripper is None else self.gripper.geometry()


Extrinsics = Annotated[list[Row4], Field(min_length=4, max_length=4, description="T_base_camera, 4x4 row-major")]


class GraspRequest(BaseModel):
    """The application/json request: images base64-encoded inside."""

    depth: DepthImage
    rgb: RgbImage | None = None
    intrinsics: Intrinsics
    extrinsics: Extrinsics | None = None
    options: Options = Field(default_factory=Options)


class GraspMeta(BaseModel):
    """The multipart `request` part: the JSON request minus the images, depth fields at the top level."""

    depth_scale: Positive | None = Field(None, description="as depth.depth_scale")
    encoding: str | None = Field(None, description="depth encoding; " + ENCODING_HELP)
    width: Side | None = Field(None, description="frame width, needed by raw encodings")
    height: Side | None = Field(None, description="frame height, needed by raw encodings")
    rgb_encoding: str | None = Field(None, description="rgb encoding; sniffed when omitted")
    intrinsics: Intrinsics
    extrinsics: Extrinsics | None = None
    options: Options = Field(default_factory=Options)


class PixelOut(BaseModel):
    u: float = Field(description="column of the grasp centre, frame pixels")
    v: float = Field(description="row of the grasp centre, frame pixels")
    angle: float = Field(description="closing axis, rad in [-pi/2, pi/2), from +u towards -v")
    width_px: float = Field(description="finger opening, frame pixels")


class CameraOut(BaseModel):
    x: float
    y: float
    z: float


class RobotOut(BaseModel):
    x: float
    y: float
    z: float
    yaw: float = Field(description="closing axis in the x-y plane from +x towards +y, rad in [-pi/2, pi/2)")
    width_m: float
    quaternion: list[float] = Field(description="gripper orientation (x, y, z, w): z = approach, x = closing axis")
    approach: list[float] = Field(description="unit approach direction (the optical axis)")


class GraspOut(BaseModel):
    quality: float = Field(description="probability that the grasp holds (calibrated Q at the grasp)")
    ranking: float | None = Field(
        None, description="what the grasps are ordered by (valid ones first): Q smoothed over the neighbourhood, "
        "which prefers the middle of a region of good grasps; where no peak of it is valid (a heap seen from afar), "
        "grasps found on the peaks of Q itself follow those peaks")
    valid: bool = Field(description="a robot can execute it (see reason when not)")
    reason: str | None = Field(
        None, description="why the grasp is invalid: no_support (no surface found under the scene), no_object (bare "
        "support, floor or padding under the centre), edge (the chord or a finger runs into the view's edge or "
        "missing depth), collision (a finger would land on other relief), oblique (a pad would meet a corner or a "
        "slanted face, outside its friction cone), no_depth, too_wide, outside_roi, "
        "outside_workspace, below_table"
    )
    pixel: PixelOut
    camera: CameraOut
    robot: RobotOut


class ModelRef(BaseModel):
    name: str
    mode: str
    version: str
    sha256: str


class Timing(BaseModel):
    """Milliseconds per stage; total is the paper's planning time, raw bytes received to 5D grasp."""

    decode: float
    preprocess: float
    inference: float
    postprocess: float
    total: float


class EncodedMap(BaseModel):
    data: str = Field(description="base64 PNG (16-bit) or NPY (float32)")
    offset: float = Field(description="value = offset + scale * stored")
    scale: float


class CropOut(BaseModel):
    """The frame region the maps cover. size / out_size is the one scale (frame pixels along the longer side, and
    model pixels); a whole view is a rectangle of width x height frame pixels, out_width x out_height model pixels."""

    x0: int
    y0: int
    size: int = Field(description="frame pixels along the crop's longer side (a square crop's side)")
    out_size: int = Field(description="model pixels along the maps' longer side")
    width: int = Field(description="frame columns the crop covers (rounded up; may reach beyond the frame)")
    height: int = Field(description="frame rows the crop covers (rounded up; may reach beyond the frame)")
    out_width: int = Field(description="columns of the maps")
    out_height: int = Field(description="rows of the maps")


class MapsOut(BaseModel):
    """Smoothed maps in model-input pixels; frame pixel = (model + 0.5) * size / out_size - 0.5 + (x0, y0)."""

    format: Literal["png", "npy"]
    crop: CropOut
    window: list[int] | None = Field(None, description="[top, bottom, left, right] in model pixels: where the "
                                     "network ran (around the relief, with a margin); the maps are 0 outside it. "
                                     "null: it ran on all of them")
    q: EncodedMap
    angle: EncodedMap
    width_px: EncodedMap


class GraspResponse(BaseModel):
    grasps: list[GraspOut]
    frame: Literal["base", "camera"] = Field(description="frame of `robot`: camera when no extrinsics were sent")
    model: ModelRef
    timing_ms: Timing
    maps: MapsOut | None = None
    overlay: str | None = Field(None, description="base64 PNG of the frame with the grasps drawn")


class ErrorBody(BaseModel):
    code: str
    message: str
    field: str | None = None


class ErrorResponse(BaseModel):
    error: ErrorBody


class Health(BaseModel):
    status: Literal["ok"]


class Readiness(BaseModel):
    ready: bool
    models: list[str]
    reason: str | None = None


class ModelInfo(BaseModel):
    model_config = ConfigDict(protected_namespaces=())

    name: str
    mode: str
    version: str
    sha256: str
    channels: list[str]
    input_size: int
    arch: str
    parameters: int
    provider: str = Field(description="onnxruntime execution provider in use: CPUExecutionProvider or CUDA...")
    speedup_vs_source: float | None = Field(
        None, description="a variant's throughput over its float32 source's on this CPU with every core busy, timed "
        "at start-up (>= 1.5, and lone_speedup_vs_source >= 1: it serves its mode)"
    )
    lone_speedup_vs_source: float | None = Field(
        None, description="the same for one request alone on all cores"
    )
    default_for: list[str] = Field(description="channel sets for which this model is the default")
    manifest: dict = Field(description="the full manifest: preprocessing, training data, measured accuracy")


class RefusedModel(BaseModel):
    name: str
    reason: str = Field(description="why it is not served, e.g. its outputs deviate from its reference on this CPU")


class ModelList(BaseModel):
    models: list[ModelInfo]
    refused: list[RefusedModel] = Field(default_factory=list, description="models found but not served")
