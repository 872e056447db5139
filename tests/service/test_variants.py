"""A variant serves its mode in place of its float32 source only where it has at least 1.5x the throughput on this
CPU with every core busy, is no slower for a lone request (both timed at start-up), at <= 1 point of top-1. The
speeds here differ by far more than any machine's noise: a conv chain against a handful of element-wise operations."""

from __future__ import annotations

import json
from pathlib import Path

from service.manifest import Manifest
from service.registry import Registry, held_out_accuracy
from service.settings import Settings
from service.variants import Speed
from tests.tiny_models import build_model, build_slow_model


def mark_variant(directory: Path, name: str, source: str, cost_points: float) -> None:
    path = directory / f"{name}.json"
    manifest = json.loads(path.read_text())
    manifest["training"] = {"variant": "int8", "source_model": source}
    manifest["evaluation"] = {"source_evaluation": {"object_wise": {"top1_accuracy": 0.7}},
                              "top1_cost_points": cost_points}
    path.write_text(json.dumps(manifest))


def load(directory: Path, runs: int = 3) -> Registry:
    return Registry.load(directory, Settings(model_dir=directory, warmup_runs=1, variant_timing_runs=runs))


def test_a_much_faster_variant_at_small_cost_serves_its_mode(tmp_path, caplog):
    build_slow_model(tmp_path, "base_depth", convs=8)
    build_model(tmp_path, "base_depth_int8", "depth")
    mark_variant(tmp_path, "base_depth_int8", "base_depth", cost_points=0.5)
    with caplog.at_level("INFO", logger="service.registry"):
        registry = load(tmp_path)
    messages = [r.getMessage() for r in caplog.records]
    assert any(m.startswith("base_depth_int8: ") and "the throughput of base_depth" in m for m in messages)
    assert any(m.startswith("mode depth answered by base_depth_int8 (GRASP_VARIANT=auto): start-up timing: int8 ")
               for m in messages)
    variant = registry.models["base_depth_int8"]
    assert variant.speed.loaded > 1.5 and variant.speed.lone > 1.0 and variant.preferred
    assert registry.by_mode("depth") is variant and registry.default_for(False) is variant


def test_a_variant_no_faster_than_its_source_does_not(tmp_path):
    build_model(tmp_path, "base_depth", "depth")
    build_slow_model(tmp_path, "base_depth_int8", convs=8)
    mark_variant(tmp_path, "base_depth_int8", "base_depth", cost_points=0.0)
    registry = load(tmp_path)
    assert registry.models["base_depth_int8"].speed.loaded < 1.5
    assert registry.by_mode("depth").name == "base_depth"


def test_a_variant_that_costs_more_than_a_point_is_not_even_timed(tmp_path):
    build_slow_model(tmp_path, "base_depth", convs=8)
    build_model(tmp_path, "base_depth_int8", "depth")
    mark_variant(tmp_path, "base_depth_int8", "base_depth", cost_points=1.5)
    registry = load(tmp_path)
    assert registry.models["base_depth_int8"].speed is None
    assert registry.by_mode("depth").name == "base_depth"


def test_without_timing_runs_sources_always_serve(tmp_path):
    build_slow_model(tmp_path, "base_depth", convs=8)
    build_model(tmp_path, "base_depth_int8", "depth")
    mark_variant(tmp_path, "base_depth_int8", "base_depth", cost_points=0.0)
    assert load(tmp_path, runs=0).by_mode("depth").name == "base_depth"


def test_a_variant_never_ranks_above_its_source_by_accuracy(tmp_path):
    build_model(tmp_path, "base_depth_int8", "depth")
    mark_variant(tmp_path, "base_depth_int8", "base_depth", cost_points=-3.3)  # measured better: chance
    assert held_out_accuracy(Manifest.load(tmp_path / "base_depth_int8.json")) == 0.7
    mark_variant(tmp_path, "base_depth_int8", "base_depth", cost_points=0.5)
    assert held_out_accuracy(Manifest.load(tmp_path / "base_depth_int8.json")) == 0.7 - 0.005


def test_the_rule_needs_the_loaded_gain_and_no_loss_for_a_lone_request():
    assert Speed(loaded=1.85, lone=1.33).earns_mode
    assert not Speed(loaded=1.45, lone=1.6).earns_mode  # not enough where speed decides capacity
    assert not Speed(loaded=2.0, lone=0.9).earns_mode  # a lone request would get slower


def test_on_one_core_both_figures_are_the_lone_one(tmp_path):
    build_slow_model(tmp_path, "base_depth", convs=8)
    build_model(tmp_path, "base_depth_int8", "depth")
    mark_variant(tmp_path, "base_depth_int8", "base_depth", cost_points=0.5)
    settings = Settings(model_dir=tmp_path, warmup_runs=1, variant_timing_runs=3, intra_op_threads=1)
    speed = Registry.load(tmp_path, settings).models["base_depth_int8"].speed
    assert speed.loaded == speed.lone > 1.5
