"""Every benchmark runs end to end with tiny budgets and writes its JSON (smoke tests; never timed assertions)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.__main__ import build_parser, main


def run_bench(name: str, model_dir: Path, out: Path, *extra: str) -> dict:
    rc = main([name, "--models", str(model_dir), "--out", str(out), "--frames", "2", "--seconds", "0.2",
               "--threads", "1", *extra])
    assert rc == 0
    return json.loads((out / f"{name.replace('-', '_')}.json").read_text())


def test_stages_splits_the_request_and_profiles_the_event_loop(model_dir: Path, tmp_path: Path) -> None:
    result = run_bench("stages", model_dir, tmp_path)
    stages = result["in_process"]["multipart"]
    assert {"parse", "decode", "preprocess", "inference", "postprocess", "serialise"} <= set(stages)
    assert sum(stages[s]["share"] for s in ("parse", "decode", "preprocess", "inference", "postprocess",
                                            "serialise")) == pytest.approx(1.0, abs=0.01)
    assert {"depth_decode", "depth_decode_opencv", "rgb_decode", "rgb_decode_opencv"} <= set(stages)
    assert result["http"]["json"]["client"]["n"] >= 10
    assert result["event_loop_profile"]["top_by_tottime"]
    assert result["model"]["source"] == f"trained, in {model_dir.name}/"


def test_ladder_measures_every_rung_and_the_goal_ratios(model_dir: Path, tmp_path: Path) -> None:
    result = run_bench("ladder", model_dir, tmp_path, "--concurrency", "1", "4")
    rungs = {(lv["rung"], lv["concurrency"]) for lv in result["levels"]}
    for rung in ("raw_fp32", "raw_fp32_1thread", "raw_int8", "raw_int8_1thread", "pipeline", "http_multipart",
                 "http_json"):
        assert (rung, 1) in rungs and (rung, 4) in rungs
    assert {("torch_eager", 1), ("raw_fp16", 1), ("http_multipart_raw", 1)} <= rungs
    http = next(lv for lv in result["levels"] if lv["rung"] == "http_multipart" and lv["concurrency"] == 4)
    assert http["statuses"] == {"200": http["n"]} and http["server_peak_rss_mb"] > 0
    assert set(result["ratios"]) >= {"http_multipart_p50_over_raw_p50", "http_json_p50_over_raw_p50",
                                     "http_multipart_rps_c4_over_best_raw_rps", "ort_speedup_over_torch_eager",
                                     "int8_speedup_over_fp32", "int8_loaded_speedup_over_fp32",
                                     "fp16_speedup_over_fp32"}
    assert (tmp_path / "ladder.png").stat().st_size > 0


def test_flops_compares_the_model_with_the_matmul_limit(model_dir: Path, tmp_path: Path) -> None:
    result = run_bench("flops", model_dir, tmp_path, "--matmul-n", "256")
    assert result["flops_per_frame"] == 2 * result["macs_per_frame"] > 0
    assert result["matmul_gflops"]["before"] > 0
    assert [r["variant"] for r in result["rows"]] == ["fp32", "int8"]


def test_architectures_times_every_architecture_on_the_same_frames(model_dir: Path, tmp_path: Path) -> None:
    baselines = tmp_path / "baselines"
    result = run_bench("architectures", model_dir, tmp_path, "--baselines", str(baselines), "--archs", "ugnet_v2",
                       "ggcnn2")  # GR-ConvNet (20 GMAC) takes the same path, at several times the cost
    rows = {r["arch"]: r for r in result["rows"]}
    assert set(rows) == {"ugnet_v2", "ggcnn2"}
    assert rows["ugnet_v2"]["source"].startswith("trained") and rows["ggcnn2"]["source"] == "random-init stand-in"
    assert rows["ggcnn2"]["parameters"] == 72_484
    for row in rows.values():
        assert row["raw_p50_ms"] > 0 and row["pipeline_p50_ms"] > 0 and row["gmac_per_frame"] > 0


def test_locust_counts_shed_requests_apart_from_failures(model_dir: Path, tmp_path: Path) -> None:
    result = run_bench("locust", model_dir, tmp_path, "--locust-users", "3", "--locust-seconds", "3",
                       "--spawn-rate", "3")
    assert result["stats"]["POST /grasp"]["requests"] > 0
    assert result["failure_share"] == 0.0
    for name in result["files"]:
        assert (tmp_path / name).exists()


def test_ort_tuning_reports_a_recommendation_and_the_memory_ratchet(model_dir: Path, tmp_path: Path) -> None:
    result = run_bench("ort-tuning", model_dir, tmp_path)
    names = [c["config"] for c in result["configs"]]
    assert names[:2] == ["service", "service (control)"]
    assert {"spinning on", "opt disable", "arena off", "parallel", "fixed batch=1"} <= set(names)
    fixed = next(m for m in result["memory"] if m["config"] == "fixed batch=1")
    assert fixed["big_batch_error"] is not None  # a fixed shape refuses the batch instead of growing
    assert result["recommendation"]


def test_every_subcommand_has_help_naming_its_options(capsys: pytest.CaptureFixture) -> None:
    for name in ("stages", "ladder", "flops", "locust", "ort-tuning", "oip", "all"):
        with pytest.raises(SystemExit):
            build_parser().parse_args([name, "--help"])
        assert "--models" in capsys.readouterr().out


def test_a_gain_seen_in_only_one_half_of_the_rounds_is_not_a_recommendation() -> None:
    from bench.ort_tuning import wins_both_halves

    service = [1.0] * 10
    assert wins_both_halves([0.8] * 10, service, noise=0.05)
    assert not wins_both_halves([0.5] * 5 + [1.0] * 5, service, noise=0.05)


def test_oip_times_json_and_binary_tritonclient_requests(model_dir: Path, tmp_path: Path) -> None:
    result = run_bench("oip", model_dir, tmp_path)
    assert set(result["encodings"]) == {"json", "binary"} and result["input_shape"] == [1, 4, 304, 304]
    assert all(e["client"]["n"] >= 5 for e in result["encodings"].values())
    assert result["encodings"]["binary"]["request_bytes"] < result["encodings"]["json"]["request_bytes"]
    assert result["raw_session_run"]["n"] >= 5 and result["json_p50_over_binary_p50"] > 0


def test_views_times_the_whole_frame_beside_the_square_at_each_height(model_dir: Path, tmp_path: Path) -> None:
    result = run_bench("views", model_dir, tmp_path, "--heights", "0.45", "0.70")
    rows = {(r["height_m"], r["view"]): r for r in result["rows"]}
    assert set(rows) == {(h, v) for h in (0.45, 0.70) for v in ("square", "whole", "whole_spread")}
    assert all(r["p50_ms"] > 0 and r["concurrent_per_s"] > 0 and r["input_px"] % 16 == 0 for r in rows.values())
    assert set(result["whole_over_square_p50"]) == set(result["spread_over_square_p50"]) == {"0.45", "0.70"}
    assert "goal_met" in result


def test_window_compares_the_window_with_the_whole_view_on_the_shipped_model(tmp_path: Path) -> None:
    from service.settings import DEFAULT_MODEL_DIR

    result = run_bench("window", DEFAULT_MODEL_DIR, tmp_path, "--mode", "depth")
    summary = result["summary"]
    assert summary["frames"] == 2 and summary["windowed"] == 2  # boxes near the centre: a window each
    assert all(0 < r["share"] < 0.6 and r["whole_ms"] > 0 and r["window_ms"] > 0 for r in result["rows"])
    assert summary["same_best"] <= summary["windowed"] and summary["max_q_change"] >= 0
