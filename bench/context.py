"""What the benchmarks of one `python -m bench` run share: options, frames, the model and its variants.

Built once per process, so `all` exports or quantises a stand-in model at most once and every benchmark of the
run measures the same files on the same frames.
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
from functools import cached_property
from pathlib import Path

import numpy as np
import onnxruntime as ort

from bench.frames import BenchFrame, load_frames
from bench.model_source import ModelFiles, resolve_model, resolve_variant
from service.occupied import view_windows, window_input
from service.preprocess import choose_crop, preprocess_view
from service.registry import takes_any_size
from service.settings import Settings


class BenchContext:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.models_dir: Path = args.models
        self.out_dir: Path = args.out
        self.seconds: float = args.seconds
        self.threads: int = args.threads
        self._scratch = tempfile.mkdtemp(prefix="ugnet-bench-")
        self.scratch = Path(self._scratch)

    def close(self) -> None:
        shutil.rmtree(self._scratch, ignore_errors=True)

    def __enter__(self) -> BenchContext:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @cached_property
    def frames_and_source(self) -> tuple[list[BenchFrame], str]:
        return load_frames(self.args.data, self.args.frames, self.args.seed)

    @property
    def frames(self) -> list[BenchFrame]:
        return self.frames_and_source[0]

    @cached_property
    def model(self) -> ModelFiles:
        return resolve_model(self.models_dir, self.scratch, self.args.mode)

    @cached_property
    def inputs(self) -> list[np.ndarray]:
        """[1, C, H, W] inputs of the frames for the measured model, as a request makes it run (`inputs_for`)."""
        return self.inputs_for(self.model)

    @cached_property
    def square_inputs(self) -> list[np.ndarray]:
        """[1, C, S, S] inputs of the frames at the measured model's input_size (what the Open Inference Protocol
        route takes)."""
        return self.inputs_for(self.model, square=True)

    def inputs_for(self, model: ModelFiles, square: bool = False) -> list[np.ndarray]:
        """[1, C, H, W] inputs of the frames for any model as the service feeds them by default: each window around
        the relief of the whole frame at the trained scale where the network takes any size (one input per window:
        a frame whose objects lie apart gives several), else the input_size square (so raw rungs time the network
        on what a request makes it run)."""
        m = model.manifest
        whole = takes_any_size(ort.InferenceSession(str(model.onnx_path), providers=["CPUExecutionProvider"]))
        out = []
        for f in self.frames:
            focal = (f.intrinsics["fx"] + f.intrinsics["fy"]) / 2
            crop = choose_crop(f.depth_m, m.preprocess, focal, whole=whole)
            x, view = preprocess_view(f.depth_m, f.rgb, m.mode, m.preprocess, crop)
            windows = view_windows(m.preprocess, whole, view)
            out += [window_input(x, w) for w in windows] if windows is not None else [x[None]]
        return out

    def variant(self, name: str) -> ModelFiles:
        return resolve_variant(self.model, self.scratch, name, [x[0] for x in self.inputs])

    def settings(self, **overrides: object) -> Settings:
        """The service's settings as a server started by this run would read them."""
        values: dict = {"model_dir": self.models_dir, "intra_op_threads": self.threads, **overrides}
        return Settings(**values)

    def server_env(self, **extra: str) -> dict[str, str]:
        return {"GRASP_INTRA_OP_THREADS": str(self.threads), **extra}

    def common(self) -> dict:
        """Fields every result carries."""
        return {"model": self.model.describe(), "frames": self.frames_and_source[1], "intra_op_threads": self.threads}
