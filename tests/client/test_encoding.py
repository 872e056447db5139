import io

import cv2
import numpy as np
import pytest

from client.encoding import encode_depth, encode_rgb


def test_float_depth_goes_out_as_16_bit_millimetres_png():
    depth = np.array([[0.4004, 0.45], [np.nan, 1.2]], np.float32)
    enc = encode_depth(depth)
    back = cv2.imdecode(np.frombuffer(enc.data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert enc.encoding == "png" and enc.depth_scale == pytest.approx(0.001)
    assert back.dtype == np.uint16
    assert back.tolist() == [[400, 450], [0, 1200]]


def test_no_reading_values_become_zero_not_garbage():
    depth = np.array([[np.inf, -np.inf, -0.2, 0.3]], np.float32)
    back = np.load(io.BytesIO(encode_depth(depth, "npy").data), allow_pickle=False)
    assert back.tolist() == [[0.0, 0.0, 0.0, pytest.approx(0.3)]]


@pytest.mark.parametrize("encoding", ["npy", "tiff"])
def test_float_encodings_keep_metres_exactly(encoding):
    depth = np.random.default_rng(1).uniform(0.3, 0.6, (8, 9)).astype(np.float32)
    enc = encode_depth(depth, encoding)
    if encoding == "npy":
        back = np.load(io.BytesIO(enc.data), allow_pickle=False)
    else:
        back = cv2.imdecode(np.frombuffer(enc.data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert enc.depth_scale == 1.0
    np.testing.assert_array_equal(back, depth)


def test_uint16_depth_is_sent_unchanged_with_its_scale():
    raw = np.array([[1000, 2000]], np.uint16)
    enc = encode_depth(raw, "png", depth_scale=0.0001)
    assert enc.depth_scale == 0.0001
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(enc.data, np.uint8), cv2.IMREAD_UNCHANGED), raw)


def test_depth_scale_with_float_depth_is_an_error():
    with pytest.raises(ValueError, match="metres"):
        encode_depth(np.ones((2, 2), np.float32), depth_scale=0.001)


def test_rgb_channel_order_survives_opencv():
    rgb = np.zeros((2, 2, 3), np.uint8)
    rgb[..., 0] = 255  # pure red
    bgr = cv2.imdecode(np.frombuffer(encode_rgb(rgb).data, np.uint8), cv2.IMREAD_COLOR)
    assert bgr[0, 0].tolist() == [0, 0, 255]


def test_rgb_must_be_three_channel_uint8():
    with pytest.raises(ValueError):
        encode_rgb(np.zeros((2, 2), np.uint8))
