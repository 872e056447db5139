"""A corpus of hostile requests against the live server, each with the status it must get.

Broken and lying images, decompression bombs, polyglots, pickles, absurd numbers, degenerate geometry: every
one must be answered with its documented 4xx (or a 200 where the input is odd but harmless), never a 5xx and
never a dead or bloated process. The whole corpus is also replayed several times to bound memory growth.
"""

from __future__ import annotations

import io
import json
import os
import struct
import time
import zlib
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest

JSON = "application/json"
BOMB_SIDE = 30_000
HANG_FACTOR = 100  # no case may take longer than this many ordinary requests


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def crafted_png(width: int, height: int, bit_depth: int, colour_type: int, idat: bytes) -> bytes:
    """A PNG written field by field, for headers no encoder would produce (bombs, 0 pixels, 1-bit depth)."""
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, colour_type, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr) + png_chunk(b"IDAT", idat) + png_chunk(b"IEND", b"")


def png_bomb(side: int) -> bytes:
    """side x side 16-bit PNG (2 * side^2 bytes inflated) whose file is a few kB: a zlib stream of the first
    rows of zeros. A decoder that trusted it would allocate gigabytes before noticing the data ends early."""
    return crafted_png(side, side, 16, 0, zlib.compress(bytes(256 * (2 * side + 1)), 9))


def tiff_header(width: int, height: int) -> bytes:
    """Little-endian TIFF whose only IFD declares width x height float32 and no strip data."""
    entries = [(256, 4, 1, width), (257, 4, 1, height), (258, 3, 1, 32), (339, 3, 1, 3), (277, 3, 1, 1)]
    ifd = struct.pack("<H", len(entries)) + b"".join(struct.pack("<HHII", *e) for e in entries) + b"\0\0\0\0"
    return b"II*\x00" + struct.pack("<I", 8) + ifd


def jpeg_header(width: int, height: int) -> bytes:
    sof = struct.pack(">BHHB", 8, height, width, 3) + b"\x01\x11\x00\x02\x11\x00\x03\x11\x00"
    return b"\xff\xd8" + b"\xff\xc0" + struct.pack(">H", len(sof) + 2) + sof + b"\xff\xd9"


def npy(array: np.ndarray, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=allow_pickle)
    return buf.getvalue()


def npy_header_only(shape: tuple[int, ...], descr: str = "<f4") -> bytes:
    header = repr({"descr": descr, "fortran_order": False, "shape": shape}).encode()
    header += b" " * (63 - (len(header) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header


class Mkdir:
    """Unpickling this calls os.mkdir(path): the marker proves whether the server ever unpickled a request."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __reduce__(self):
        return os.mkdir, (self.path,)


def flip_bytes(data: bytes, start: int, count: int) -> bytes:
    out = bytearray(data)
    for k in range(start, min(start + count, len(out))):
        out[k] ^= 0xA5
    return bytes(out)


def multipart_body(parts: list[tuple[str, bytes]], boundary: str = "hostileboundary") -> tuple[bytes, str]:
    body = b""
    for name, data in parts:
        body += (f"--{boundary}\r\nContent-Disposition: form-data; name=\"{name}\"; filename=\"../../{name}\"\r\n"
                 f"Content-Type: application/octet-stream\r\n\r\n").encode() + data + b"\r\n"
    return body + f"--{boundary}--\r\n".encode(), f"multipart/form-data; boundary={boundary}"


def corpus(kit, scene, marker: Path) -> list[tuple[str, str, str, bytes, int]]:
    """(name, path, content type, body, expected status)."""
    depth, rgb, K, T = scene
    good = kit.json_body(depth, rgb, K, T)
    png = kit.png16(depth)
    rgb_png = kit.png8(rgb)
    jpeg = cv2.imencode(".jpg", rgb[:, :, ::-1])[1].tobytes()
    tiff = cv2.imencode(".tiff", depth)[1].tobytes()

    def body(**fields) -> bytes:
        return json.dumps({**good, **fields}, allow_nan=True).encode()

    def with_depth(data: bytes, **extra) -> bytes:
        return body(depth={**good["depth"], "data": kit.b64(data), **extra})

    def depth_only(data: bytes, **extra) -> bytes:
        request = {k: v for k, v in good.items() if k != "rgb"}
        return json.dumps({**request, "depth": {"data": kit.b64(data), **extra}}, allow_nan=True).encode()

    def with_rgb(data: bytes, **extra) -> bytes:
        return body(rgb={"data": kit.b64(data), **extra})

    def with_options(**options) -> bytes:
        return body(options=options)

    def with_k(**values) -> bytes:
        return body(intrinsics={**K, **values})

    def with_t(matrix) -> bytes:
        return body(extrinsics=matrix)

    nan, inf = float("nan"), float("inf")
    half_nan = depth.copy()
    half_nan[:, ::2] = nan
    eye = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    pickle_payload = npy(np.array([Mkdir(str(marker))], dtype=object), allow_pickle=True)
    meta = {"depth_scale": 0.001, "intrinsics": K, "extrinsics": T}
    cases = [
        # broken or lying image files
        ("truncated png", with_depth(png[: len(png) // 2]), 400),
        ("png header only", with_depth(png[:33]), 400),
        ("png corrupted idat", with_depth(flip_bytes(png, len(png) // 2, 64)), 400),
        ("png bad ihdr crc", with_depth(flip_bytes(png, 29, 4)), 400),
        ("truncated tiff", depth_only(tiff[: len(tiff) // 2], depth_scale=1.0), 400),
        ("tiff ifd offset past end", depth_only(b"II*\x00\xff\xff\xff\x7f" + tiff[8:], depth_scale=1.0), 400),
        ("tiff without strips", depth_only(tiff_header(64, 48), depth_scale=1.0), 400),
        ("truncated jpeg rgb", with_rgb(jpeg[:200]), 400),
        ("jpeg header only rgb", with_rgb(jpeg_header(640, 480)), 400),
        ("jpeg as depth", with_depth(jpeg), 415),
        ("npy truncated data", depth_only(npy(depth)[:1000]), 400),
        ("npy header garbage", depth_only(b"\x93NUMPY\x01\x00\x10\x00{'descr': 1}    \n"), 400),
        ("npy 1-d", depth_only(npy(depth.ravel())), 422),
        ("npy 4-d", depth_only(npy(depth[None, :, :, None])), 422),
        ("npy big-endian float", depth_only(npy(depth.astype(">f4"))), 422),
        # polyglots: one file, several formats
        ("png with html appended", with_depth(png + b"<html><script>alert(1)</script></html>"), 200),
        ("png magic then jpeg", with_depth(b"\x89PNG\r\n\x1a\n" + jpeg), 400),
        ("npy magic then png", depth_only(b"\x93NUMPY" + png), 400),
        ("gif javascript polyglot", with_depth(b"GIF89a/*\x00\x00*/=alert(1);"), 415),
        ("zip archive", with_depth(b"PK\x03\x04" + bytes(200)), 415),
        # wrong bit depth or channels
        ("8-bit depth png", with_depth(cv2.imencode(".png", (depth * 100).astype(np.uint8))[1].tobytes()), 422),
        ("1-bit depth png", with_depth(crafted_png(64, 48, 1, 0, zlib.compress(bytes(48 * 9)))), 422),
        ("3-channel 16-bit depth", with_depth(cv2.imencode(".png", np.zeros((480, 640, 3), np.uint16))[1].tobytes()),
         422),
        ("16-bit rgb png", with_rgb(cv2.imencode(".png", np.zeros((480, 640, 3), np.uint16))[1].tobytes()), 422),
        ("float tiff rgb", with_rgb(tiff), 422),
        ("float64 npy depth", depth_only(npy(depth.astype(np.float64))), 422),
        # degenerate sizes
        ("0x0 png", with_depth(crafted_png(0, 0, 16, 0, zlib.compress(b""))), 400),
        ("0x0 npy", depth_only(npy(np.zeros((0, 0), np.float32))), 400),
        ("0x10 npy", depth_only(npy(np.zeros((0, 10), np.float32))), 400),
        ("1x1 depth", json.dumps(kit.json_body(np.full((1, 1), 0.4, np.float32), None,
                                               {"fx": 474.0, "fy": 471.0, "cx": 0.0, "cy": 0.0}, T)).encode(), 200),
        ("1x1 rgbd", json.dumps(kit.json_body(np.full((1, 1), 0.4, np.float32), np.zeros((1, 1, 3), np.uint8),
                                              {"fx": 474.0, "fy": 471.0, "cx": 0.0, "cy": 0.0}, T)).encode(), 200),
        ("focal 1 px", json.dumps(kit.json_body(depth, None, {"fx": 1.0, "fy": 1.0, "cx": 320, "cy": 240},
                                                T)).encode(), 422),
        ("focal 30000 px", json.dumps(kit.json_body(depth, None, {"K": [3e4, 0, 320, 0, 3e4, 240, 0, 0, 1]},
                                                    T)).encode(), 422),
        ("1x640 strip", json.dumps(kit.json_body(depth[:1], None, {**K, "cy": 0.0}, T)).encode(), 200),
        # decompression bombs: refused from the header, before any pixel is allocated
        ("30000^2 png bomb", with_depth(png_bomb(BOMB_SIDE)), 413),
        ("30000^2 png bomb as rgb", with_rgb(png_bomb(BOMB_SIDE)), 413),
        ("30000^2 tiff header", depth_only(tiff_header(BOMB_SIDE, BOMB_SIDE), depth_scale=1.0), 413),
        ("30000^2 npy header", depth_only(npy_header_only((BOMB_SIDE, BOMB_SIDE))), 413),
        ("30000^2 jpeg header", with_rgb(jpeg_header(BOMB_SIDE, BOMB_SIDE)), 413),
        ("30000^2 raw 16UC1", depth_only(bytes(64), encoding="16UC1", width=BOMB_SIDE, height=BOMB_SIDE), 413),
        # pickles: refused, never loaded
        ("pickled npy depth", depth_only(pickle_payload), 415),
        ("pickled npy rgb", with_rgb(pickle_payload), 415),
        ("pickled npy declared npy", depth_only(pickle_payload, encoding="npy"), 415),
        ("object dtype header only", depth_only(npy_header_only((4, 4), "|O")), 415),
        # JSON structure
        ("empty body", b"", 400),
        ("random bytes", os.urandom(4096), 400),
        ("nested arrays 100k", b"[" * 100_000 + b"]" * 100_000, 400),
        ("nested objects 50k", b'{"a":' * 50_000 + b"1" + b"}" * 50_000, 400),
        ("nested inside options", body(options={"roi": json.loads("[" * 200 + "]" * 200)}), 400),
        ("utf-16 json", json.dumps(good).encode("utf-16"), 400),
        ("lone surrogate encoding", body(depth={**good["depth"], "encoding": "\ud800"}), 400),
        ("base64 with junk", body(depth={**good["depth"], "data": "@@" + good["depth"]["data"]}), 400),
        # huge numbers
        ("fx 1e400", with_k(fx=inf), 422),
        ("fx with 100k digits", json.dumps(good).replace('"fx": 474.0', '"fx": ' + "9" * 100_000).encode(), 400),
        ("top_k 10^30", with_options(top_k=10**30), 422),
        ("roi 10^30", with_options(roi=[0, 0, 10**30, 10**30]), 422),
        ("width 2^70", depth_only(bytes(64), encoding="16UC1", width=2**70, height=1), 422),
        ("depth_scale 1e300", with_depth(png, depth_scale=1e300), 422),
        ("depth_scale 1e-320", with_depth(png, depth_scale=1e-320), 422),
        ("translation 1e308", with_t([[1, 0, 0, 1e308], [0, -1, 0, 0], [0, 0, -1, 1e308], [0, 0, 0, 1]]), 422),
        ("table_z 1e308", with_options(table_z=1e308), 200),
        # NaN and inf everywhere
        ("nan fx", with_k(fx=nan), 422),
        ("inf fy", with_k(fy=inf), 422),
        ("nan cx", with_k(cx=nan), 422),
        ("-inf cy", with_k(cy=-inf), 422),
        ("nan in K", body(intrinsics={"K": [474, 0, 320, 0, nan, 240, 0, 0, 1]}), 422),
        ("nan depth_scale", with_depth(png, depth_scale=nan), 422),
        ("nan in extrinsics", with_t([[1, 0, 0, nan], [0, -1, 0, 0], [0, 0, -1, 0.45], [0, 0, 0, 1]]), 422),
        ("inf in extrinsics", with_t([[inf, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), 422),
        ("nan table_z", with_options(table_z=nan), 422),
        ("nan workspace", with_options(workspace={"min": [nan, 0, 0], "max": [1, 1, 1]}), 422),
        ("nan min_quality", with_options(min_quality=nan), 422),
        ("nan roi", with_options(roi=[nan, 0, 10, 10]), 422),
        ("all-nan float depth", depth_only(npy(np.full_like(depth, nan))), 422),
        ("all-inf float depth", depth_only(npy(np.full_like(depth, inf))), 422),
        ("half-nan float depth", depth_only(npy(half_nan)), 200),
        # depth with nothing to see
        ("all-zero depth", with_depth(kit.png16(np.zeros_like(depth))), 422),
        ("all-zero raw depth", depth_only(bytes(640 * 480 * 2), encoding="16UC1", width=640, height=480), 422),
        ("valid depth only outside the crop", with_depth(kit.png16(np.pad(depth[:, :60], ((0, 0), (0, 580))))), 422),
        # rgb / depth mismatches
        ("rgb smaller", with_rgb(kit.png8(rgb[:240, :320])), 422),
        ("rgb transposed", with_rgb(kit.png8(np.ascontiguousarray(rgb.transpose(1, 0, 2)))), 422),
        ("rgb raw wrong length", with_rgb(bytes(100), encoding="rgb8", width=640, height=480), 400),
        ("rgb declared png is jpeg", with_rgb(jpeg, encoding="png"), 415),
        ("intrinsics size mismatch", with_k(width=641, height=480), 422),
        # geometry that is not a rigid camera pose
        ("scaled extrinsics", with_t([[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]]), 422),
        ("sheared extrinsics", with_t([[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), 422),
        ("reflection extrinsics", with_t([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]]), 422),
        ("singular extrinsics", with_t([[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]), 422),
        ("projective last row", with_t([*eye[:3], [0, 0, 1, 1]]), 422),
        ("extrinsics 4x5", with_t([[*row, 0] for row in eye]), 422),
        ("extrinsics of strings", with_t([["1"] * 4] * 4), 422),
        # paths where names are expected: never looked up on disk
        ("mode ../ path", with_options(mode="../../etc/passwd"), 422),
        ("encoding ../ path", with_depth(png, encoding="../../../etc/passwd"), 415),
    ]
    out = [(name, "/grasp", JSON, data, status) for name, data, status in cases]
    mp = [
        ("multipart good with hostile filenames",
         [("depth", png), ("rgb", rgb_png), ("request", json.dumps(meta).encode())], 200),
        ("multipart bomb part", [("depth", png_bomb(BOMB_SIDE)), ("request", json.dumps(meta).encode())], 413),
        ("multipart pickle part", [("depth", pickle_payload), ("request", json.dumps(meta).encode())], 415),
        ("multipart nested request", [("depth", png), ("request", b"[" * 100_000 + b"]" * 100_000)], 400),
        ("multipart nan request",
         [("depth", png), ("request", b'{"intrinsics": {"fx": NaN, "fy": 1, "cx": 1, "cy": 1}}')], 422),
        ("multipart 5000 junk parts", [("junk", b"x")] * 5000 + [("request", json.dumps(meta).encode())], 422),
        ("multipart no depth", [("request", json.dumps(meta).encode())], 422),
    ]
    for name, parts, status in mp:
        data, content_type = multipart_body(parts)
        out.append((name, "/grasp", content_type, data, status))
    oip = "/v2/models/tiny_depth/infer"
    tensor = {"name": "input", "datatype": "FP32"}
    out += [
        ("oip shape product 2^62", oip, JSON, json.dumps({"inputs": [{**tensor, "shape": [2**31, 2**31, 1, 1],
                                                                      "data": [0.0]}]}).encode(), 422),
        ("oip nan data", oip, JSON, json.dumps({"inputs": [{**tensor, "shape": [1], "data": [nan]}]}).encode(), 422),
        ("oip empty data", oip, JSON,
         json.dumps({"inputs": [{**tensor, "shape": [1, 1, 304, 304], "data": []}]}).encode(), 422),
        ("oip ../ model name", "/v2/models/..%2F..%2Fetc%2Fpasswd/infer", JSON, b"{}", 404),
    ]
    return out


@pytest.fixture(scope="module")
def marker(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("pickle") / "unpickled"


@pytest.fixture(scope="module")
def cases(kit, scene, marker):
    return {name: rest for name, *rest in corpus(kit, scene, marker)}


def strict_json(raw: bytes):
    """Parse as RFC 8259 JSON: NaN and Infinity are not JSON, and robot-side parsers reject them."""

    def refuse(token: str):
        raise ValueError(f"non-standard JSON constant {token}")

    return json.loads(raw, parse_constant=refuse)


def post(live, path: str, content_type: str, data: bytes) -> httpx.Response:
    return httpx.post(live.url + path, content=data, headers={"content-type": content_type}, timeout=60)


def test_corpus_names_are_unique(kit, scene, marker):
    all_names = [c[0] for c in corpus(kit, scene, marker)]
    assert len(all_names) == len(set(all_names))
    assert len(all_names) >= 90


def test_every_hostile_input_gets_its_status_and_the_server_survives(live, kit, scene, cases, marker, wire):
    """No input may take the server much longer than an ordinary request (a bomb decoded, a loop spinning); the
    bound is in ordinary requests measured here, and generous: a 50 MB body takes a while to send."""
    unit_s = wire.service_time_s(live.url, kit.json_body(*scene))
    wrong, ratio = {}, {}
    for name, (path, content_type, data, expected) in cases.items():
        t0 = time.perf_counter()
        r = post(live, path, content_type, data)
        elapsed = time.perf_counter() - t0
        if r.status_code != expected:
            wrong[name] = (r.status_code, expected, r.text[:200])
        else:
            answer = strict_json(r.content)
            error = answer.get("error")  # the Open Inference Protocol's routes answer {"error": "<message>"}
            assert r.status_code == 200 or (error if path.startswith("/v2/") else error["code"]), name
        ratio[name] = round(elapsed / unit_s, 1)
        assert live.alive(), f"server died on {name}"
    print(f"slowest, in ordinary requests of {unit_s * 1000:.0f} ms:", sorted(ratio.items(), key=lambda kv: -kv[1])[:5])
    slow = {name: r for name, r in ratio.items() if r > HANG_FACTOR}
    assert not slow, f"cases slower than {HANG_FACTOR} ordinary requests ({unit_s * 1000:.0f} ms each): {slow}"
    assert not wrong, json.dumps(wrong, indent=1)
    assert not marker.exists(), "a pickled request was unpickled"


@pytest.mark.parametrize(
    "intrinsics",
    [
        {"fx": 5e-324, "fy": 471.0, "cx": 320.0, "cy": 240.0},
        {"fx": 1e-300, "fy": 471.0, "cx": 1e308, "cy": 240.0},
        {"K": [5e-324, 0, 320, 0, 471, 240, 0, 0, 1]},
    ],
    ids=["denormal fx", "tiny fx huge cx", "denormal K"],
)
def test_intrinsics_that_overflow_the_geometry_are_422_not_500(live, kit, scene, intrinsics):
    depth, rgb, K, T = scene
    r = post(live, "/grasp", JSON, json.dumps({**kit.json_body(depth, rgb, K, T), "intrinsics": intrinsics}).encode())
    assert r.status_code == 422, r.text
    assert r.json()["error"]["field"].startswith("intrinsics")


FIFTY_MB = 50 * 1024 * 1024


def request_head(port: int, headers: dict[str, str]) -> bytes:
    lines = ["POST /grasp HTTP/1.1", f"Host: 127.0.0.1:{port}", *(f"{k}: {v}" for k, v in headers.items())]
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


def test_50mb_body_declared_in_content_length_is_413_before_it_is_sent(live, wire):
    head = request_head(live.port, {"Content-Type": JSON, "Content-Length": str(FIFTY_MB)})
    answer = wire.exchange(live.port, [head], timeout_s=30)
    assert wire.status_of(answer) == 413  # no body byte was sent: waiting for one would end in 408, not 413


def test_50mb_chunked_body_without_content_length_is_counted_and_refused(live, wire):
    head = request_head(live.port, {"Content-Type": JSON, "Transfer-Encoding": "chunked"})
    block = b" " * (1024 * 1024)
    chunks = [head] + [b"%x\r\n" % len(block) + block + b"\r\n"] * 50 + [b"0\r\n\r\n"]
    rss_before = live.rss_bytes()
    answer = wire.exchange(live.port, chunks)
    assert wire.status_of(answer) == 413
    assert live.alive() and live.rss_bytes() - rss_before < 64 * 1024 * 1024


def test_content_length_that_lies_low_frames_the_body_and_the_rest_is_refused(live, wire):
    head = request_head(live.port, {"Content-Type": JSON, "Content-Length": "1000"})
    answer = wire.exchange(live.port, [head, b"{" + b" " * (FIFTY_MB - 1)])
    assert wire.status_of(answer) == 400  # the first 1000 bytes are an unterminated JSON object
    assert b"HTTP/1.1 5" not in answer
    assert live.alive()


def test_100kb_header_is_refused_by_the_http_layer(live, wire):
    head = request_head(live.port, {"Content-Type": JSON, "X-Padding": "a" * 100_000, "Content-Length": "2"})
    status = wire.status_of(wire.exchange(live.port, [head, b"{}"]))
    assert status is None or 400 <= status < 500
    assert live.alive()


def test_replaying_the_corpus_keeps_memory_bounded(live, cases):
    """Round 1 warms every allocator and cache; later rounds may not keep growing."""
    rounds = 3
    rss = []
    for _ in range(rounds):
        for path, content_type, data, _expected in cases.values():
            assert post(live, path, content_type, data).status_code < 500
        rss.append(live.rss_bytes())
    growth = (rss[-1] - rss[0]) / rss[0]
    assert growth < 0.05, f"RSS per round (MiB): {[round(r / 2**20, 1) for r in rss]}"
