"""One /grasp request, encoded once so that retries resend the same bytes.

Two encodings of the same request, as the contract defines: multipart (raw image parts plus a
`request` JSON part, the fast path) and JSON (images base64-encoded inside the body).
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from client.camera import Intrinsics, parse_extrinsics, parse_intrinsics
from client.encoding import EncodedImage, encode_depth, encode_rgb

WIRE_FORMATS = ("multipart", "json")


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _dumps(obj: Any) -> str:
    return json.dumps(obj, default=_jsonable, allow_nan=False)


@dataclass(frozen=True)
class GraspRequest:
    depth: EncodedImage
    rgb: EncodedImage | None
    intrinsics: Intrinsics
    extrinsics: list[list[float]] | None
    options: dict[str, Any]

    def _meta(self) -> dict[str, Any]:
        meta: dict[str, Any] = {"intrinsics": self.intrinsics.to_wire(), "options": self.options}
        if self.extrinsics is not None:
            meta["extrinsics"] = self.extrinsics
        return meta

    def http_kwargs(self, wire: str) -> dict[str, Any]:
        """Keyword arguments for `httpx.Client.post` in the chosen wire format."""
        if wire == "multipart":
            files = {"depth": (self.depth.filename("depth"), self.depth.data, self.depth.content_type)}
            if self.rgb is not None:
                files["rgb"] = (self.rgb.filename("rgb"), self.rgb.data, self.rgb.content_type)
            meta: dict[str, Any] = {"depth_scale": self.depth.depth_scale, "encoding": self.depth.encoding}
            if self.rgb is not None:
                meta["rgb_encoding"] = self.rgb.encoding
            meta.update(self._meta())
            return {"files": files, "data": {"request": _dumps(meta)}}
        if wire == "json":
            body: dict[str, Any] = {"depth": {"data": base64.b64encode(self.depth.data).decode("ascii"),
                                              "encoding": self.depth.encoding,
                                              "depth_scale": self.depth.depth_scale}}
            if self.rgb is not None:
                body["rgb"] = {"data": base64.b64encode(self.rgb.data).decode("ascii"), "encoding": self.rgb.encoding}
            body.update(self._meta())
            return {"content": _dumps(body).encode(), "headers": {"content-type": "application/json"}}
        raise ValueError(f"wire format must be one of {WIRE_FORMATS}, got {wire!r}")


def build_request(depth: np.ndarray, intrinsics: Any, extrinsics: Any = None, rgb: np.ndarray | None = None,
                  depth_scale: float | None = None, depth_encoding: str = "png", rgb_encoding: str = "png",
                  options: dict[str, Any] | None = None) -> GraspRequest:
    """Validate shapes locally (a wrong upload costs a round trip) and encode the images."""
    k = parse_intrinsics(intrinsics)
    shape = np.shape(depth)[:2]
    if rgb is not None and np.shape(rgb)[:2] != shape:
        raise ValueError(f"rgb {np.shape(rgb)[:2]} and depth {shape} must have the same size (registered)")
    if k.width is not None and (k.height, k.width) != shape:
        raise ValueError(f"intrinsics are for {k.width}x{k.height} but depth is {shape[1]}x{shape[0]}")
    return GraspRequest(
        depth=encode_depth(depth, depth_encoding, depth_scale),
        rgb=None if rgb is None else encode_rgb(rgb, rgb_encoding),
        intrinsics=k,
        extrinsics=parse_extrinsics(extrinsics),
        options={key: v for key, v in (options or {}).items() if v is not None},
    )
