"""The Open Inference Protocol route as a Triton user calls it: NVIDIA's tritonclient sends one preprocessed frame
[1, C, 304, 304] as JSON and with the binary tensor data extension, and gets all four maps back the same way.

Requests alternate between the two encodings, so background load on a shared machine falls on both alike; the
figures include the client's own encoding and decoding, and raw session.run on the same frames is the floor.
Both encodings must return the same maps, or the run fails.
"""
from __future__ import annotations

import time

import numpy as np
import onnxruntime as ort
import tritonclient.http as httpclient

from bench.context import BenchContext
from bench.model_source import serving_folder
from bench.report import PressureWindow, latency_summary, table, write_result
from bench.server import ServiceProcess
from service.registry import session_options

ENCODINGS = {"json": False, "binary": True}
WARMUP_ROUNDS = 2


def request(x: np.ndarray, outputs: list[str], binary: bool) -> tuple[list, list]:
    """tritonclient's inputs and requested outputs, every tensor in the one encoding."""
    tensor = httpclient.InferInput("input", list(x.shape), "FP32")
    tensor.set_data_from_numpy(x, binary_data=binary)
    return [tensor], [httpclient.InferRequestedOutput(n, binary_data=binary) for n in outputs]


def infer(client: httpclient.InferenceServerClient, model: str, outputs: list[str], x: np.ndarray,
          binary: bool) -> dict[str, np.ndarray]:
    inputs, wanted = request(x, outputs, binary)
    result = client.infer(model, inputs, outputs=wanted)
    return {n: result.as_numpy(n) for n in outputs}


def request_bytes(x: np.ndarray, outputs: list[str], binary: bool) -> int:
    inputs, wanted = request(x, outputs, binary)
    return len(httpclient.InferenceServerClient.generate_request_body(inputs, outputs=wanted)[0])


def raw_latencies(ctx: BenchContext, rounds: int) -> list[float]:
    m = ctx.model.manifest
    session = ort.InferenceSession(str(ctx.model.onnx_path), session_options(ctx.settings()),
                                   providers=["CPUExecutionProvider"])
    seconds = []
    for i in range(WARMUP_ROUNDS + rounds):
        t0 = time.perf_counter()
        session.run(list(m.output_names), {m.input_name: ctx.square_inputs[i % len(ctx.square_inputs)]})
        if i >= WARMUP_ROUNDS:
            seconds.append(time.perf_counter() - t0)
    return seconds


def run(ctx: BenchContext) -> dict:
    rounds = max(5, int(ctx.seconds * 4))
    m = ctx.model.manifest
    outputs = list(m.output_names)
    samples: dict[str, list[float]] = {e: [] for e in ENCODINGS}
    with PressureWindow() as pressure, ServiceProcess(serving_folder(ctx.model, ctx.scratch), "oip-service.log",
                                                      ctx.server_env()) as server:
        client = httpclient.InferenceServerClient(server.url.removeprefix("http://"), network_timeout=120.0)
        for i in range(WARMUP_ROUNDS + rounds):
            x = ctx.square_inputs[i % len(ctx.square_inputs)]
            maps = {}
            for encoding, binary in ENCODINGS.items():
                t0 = time.perf_counter()
                maps[encoding] = infer(client, m.name, outputs, x, binary)
                if i >= WARMUP_ROUNDS:
                    samples[encoding].append(time.perf_counter() - t0)
            if not all(np.array_equal(maps["json"][n], maps["binary"][n]) for n in outputs):
                raise RuntimeError("JSON and binary inference returned different maps")
        client.close()
        raw = raw_latencies(ctx, rounds)
    x = ctx.square_inputs[0]
    encodings = {e: {"client": latency_summary(samples[e]), "request_bytes": request_bytes(x, outputs, binary)}
                 for e, binary in ENCODINGS.items()}
    speedup = encodings["json"]["client"]["p50_ms"] / encodings["binary"]["client"]["p50_ms"]
    rows = [{"path": f"tritonclient {e}", "p50 ms": r["client"]["p50_ms"], "p95 ms": r["client"]["p95_ms"],
             "request MB": r["request_bytes"] / 1e6} for e, r in encodings.items()]
    raw_summary = latency_summary(raw)
    rows.append({"path": "session.run", "p50 ms": raw_summary["p50_ms"], "p95 ms": raw_summary["p95_ms"]})
    print(table(rows, ["path", "p50 ms", "p95 ms", "request MB"]))
    print(f"binary is {speedup:.1f}x faster than JSON at the median ({rounds} requests each, input {list(x.shape)})")
    result = {**ctx.common(), "input_shape": list(x.shape), "outputs": outputs, "encodings": encodings,
              "raw_session_run": raw_summary, "json_p50_over_binary_p50": round(speedup, 2),
              "pressure": pressure.to_dict()}
    path = write_result(ctx.out_dir, "oip", result)
    print(f"wrote {path}")
    return result
