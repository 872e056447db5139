"""Image decoding: sizes come from headers before any decompression; dtypes, channel order and scale."""

from __future__ import annotations

import io

import cv2
import numpy as np
import pytest

from service import decode
from service.errors import ApiError


def _encode(ext: str, image: np.ndarray) -> bytes:
    return cv2.imencode(ext, image)[1].tobytes()


@pytest.mark.parametrize(
    ("kind", "data"),
    [
        ("png", _encode(".png", np.zeros((37, 53), np.uint16))),
        ("jpeg", _encode(".jpg", np.zeros((37, 53, 3), np.uint8))),
        ("tiff", _encode(".tiff", np.zeros((37, 53), np.float32))),
    ],
)
def test_header_size_matches_image(kind, data):
    assert decode.sniff(data) == kind
    assert decode._header_size(data, kind, "depth") == (53, 37)


def test_npy_header_is_read_without_the_data():
    buf = io.BytesIO()
    np.save(buf, np.zeros((37, 53), np.float32))
    assert decode._header_size(buf.getvalue()[:128], "npy", "depth") == (53, 37)


def test_pixel_limit_refuses_before_decoding(monkeypatch):
    data = _encode(".png", np.zeros((100, 100), np.uint16))

    def never(*_):
        raise AssertionError("decoded despite the pixel limit")

    monkeypatch.setattr(decode.cv2, "imdecode", never)
    with pytest.raises(ApiError) as err:
        decode.decode_depth(data, "png", 0.001, None, None, max_pixels=9_999)
    assert err.value.status == 413


def test_depth_scale_defaults_by_dtype():
    mm = np.full((4, 5), 450, np.uint16)
    assert decode.decode_depth(_encode(".png", mm), None, None, None, None, 100).max() == pytest.approx(0.45)
    metres = np.full((4, 5), 0.45, np.float32)
    assert decode.decode_depth(metres.tobytes(), "32FC1", None, 5, 4, 100).max() == pytest.approx(0.45)
    assert decode.decode_depth(mm.tobytes(), "16UC1", 0.0001, 5, 4, 100).max() == pytest.approx(0.045)


def test_rgb_comes_back_in_rgb_order():
    rgb = np.zeros((4, 5, 3), np.uint8)
    rgb[..., 0] = 200  # red
    from_png = decode.decode_rgb(_encode(".png", rgb[:, :, ::-1]), None, None, None, 100)
    from_raw = decode.decode_rgb(rgb.tobytes(), "rgb8", 5, 4, 100)
    assert (from_png == rgb).all() and (from_raw == rgb).all()
    grey = decode.decode_rgb(_encode(".png", np.full((4, 5), 7, np.uint8)), "png", None, None, 100)
    assert grey.shape == (4, 5, 3)


def test_rgb_encoding_refused_for_depth():
    with pytest.raises(ApiError) as err:
        decode.decode_depth(bytes(60), "rgb8", None, 5, 4, 100)
    assert err.value.status == 415
