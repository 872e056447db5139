"""GRASP_VARIANT and GRASP_DEFAULT_FOR_* pin which model answers, so that a restart cannot change it: the start-up
timing is faked here (`service.variants.speed` claims whatever the test says), and a pinned deployment answers with
the same model whichever way it claims; with auto the timing still decides. The four models mirror the shipped
ones' closed-loop figures, where the RGB + depth default flips between `*_rgbd_int8` and `*_depth` with the timing.
"""

from __future__ import annotations

import json
import logging
import re
from pathlib import Path

import pytest
from pydantic import ValidationError

from service import __main__ as cli
from service import selfcheck, variants
from service.registry import Registry
from service.settings import Settings
from tests.tiny_models import build_model

FAST = variants.Speed(loaded=3.0, lone=2.0)  # earns its mode by the timing rule
SLOW = variants.Speed(loaded=0.8, lone=0.7)  # does not
SUCCESS = {"m_rgbd": 95.0, "m_rgbd_int8": 96.25, "m_depth": 95.5, "m_depth_int8": 95.0}  # as the shipped models


def build_pairs(directory: Path, cost_points: float = 0.4) -> Path:
    """float32 models of modes rgbd and depth, each with an int8 variant of small cost, with closed-loop figures."""
    for name, success in SUCCESS.items():
        mode = "rgbd" if "rgbd" in name else "depth"
        build_model(directory, name, mode)
        path = directory / f"{name}.json"
        manifest = json.loads(path.read_text())
        loop = {"success_rate": success, "trials": 400, "objects": "test"}
        if name.endswith("_int8"):
            manifest["training"] = {"variant": "int8", "source_model": name.removesuffix("_int8")}
            manifest["evaluation"] = {"closed_loop": loop, "top1_cost_points": cost_points,
                                      "source_evaluation": {"object_wise": {"top1_accuracy": 0.9}}}
        else:
            manifest["evaluation"] = {"closed_loop": loop, "object_wise": {"top1_accuracy": 0.9}}
        path.write_text(json.dumps(manifest))
    return directory


@pytest.fixture
def timing(monkeypatch):
    """Make the start-up timing claim `timing.says` for every variant; `timing.calls` counts that it was asked."""

    class Fake:
        says = FAST
        calls = 0

        def __call__(self, source, variant, manifest, runs):
            Fake.calls += 1
            return self.says

    fake = Fake()
    monkeypatch.setattr(variants, "speed", fake)
    return fake


def load(directory: Path, **settings) -> Registry:
    return Registry.load(directory, Settings(model_dir=directory, warmup_runs=1, intra_op_threads=1,
                                             variant_timing_runs=1, **settings))


@pytest.mark.parametrize("says", [FAST, SLOW], ids=["timing_says_int8", "timing_says_float32"])
@pytest.mark.parametrize(("pin", "rgbd", "depth", "default"), [
    ("int8", "m_rgbd_int8", "m_depth_int8", "m_rgbd_int8"),
    ("float32", "m_rgbd", "m_depth", "m_depth"),
])
def test_a_pinned_variant_answers_whatever_the_timing_says(tmp_path, timing, says, pin, rgbd, depth, default):
    timing.says = says
    registry = load(build_pairs(tmp_path), variant=pin)
    assert timing.calls == 2  # the timing ran (and is reported), it just did not decide
    assert registry.models["m_rgbd_int8"].speed == says
    assert (registry.by_mode("rgbd").name, registry.by_mode("depth").name) == (rgbd, depth)
    assert registry.choose(None, True).name == default and registry.choose(None, False).name == depth
    assert registry.modes["rgbd"].basis == "pinned"
    assert f"pinned by GRASP_VARIANT={pin}" in registry.modes["rgbd"].reason
    assert registry.ready, registry.problems


@pytest.mark.parametrize(("says", "rgbd", "default"), [
    (FAST, "m_rgbd_int8", "m_rgbd_int8"), (SLOW, "m_rgbd", "m_depth"),
])
def test_with_auto_the_timing_still_decides_and_the_default_follows(tmp_path, timing, says, rgbd, default):
    timing.says = says
    registry = load(build_pairs(tmp_path))
    assert registry.by_mode("rgbd").name == rgbd and registry.choose(None, True).name == default
    assert registry.modes["rgbd"].basis == "timing"
    assert registry.modes["rgbd"].reason.startswith("start-up timing: int8 3.00x" if says is FAST else
                                                    "m_rgbd_int8 does not serve: start-up timing: int8 0.80x")
    assert registry.defaults["rgb+depth"].basis == "ranked"


@pytest.mark.parametrize("says", [FAST, SLOW])
def test_the_same_model_answers_over_http_whatever_the_timing_says(tmp_path, timing, kit, scene, says):
    timing.says = says
    depth, rgb, K, T = scene
    with kit.make_client(build_pairs(tmp_path), variant="int8", variant_timing_runs=1) as client:
        r = client.post("/grasp", json=kit.json_body(depth, rgb, K, T))
        assert r.status_code == 200, r.text
        assert r.json()["model"]["name"] == "m_rgbd_int8"
        r = client.post("/grasp", json=kit.json_body(depth, None, K, T))
        assert r.json()["model"]["name"] == "m_depth_int8"


def test_a_pinned_int8_keeps_the_accuracy_bar(tmp_path, timing):
    registry = load(build_pairs(tmp_path, cost_points=1.5), variant="int8")
    assert registry.by_mode("rgbd").name == "m_rgbd"
    assert registry.modes["rgbd"].basis == "accuracy"
    assert "pinned by GRASP_VARIANT=int8, but its top-1 cost is 1.50 points" in registry.modes["rgbd"].reason


def test_a_pin_of_a_kind_not_loaded_leaves_the_sources_answering(tmp_path, timing):
    registry = load(build_pairs(tmp_path), variant="fp16")
    assert (registry.by_mode("rgbd").name, registry.by_mode("depth").name) == ("m_rgbd", "m_depth")
    reason = "m_rgbd_int8 does not serve: pinned by GRASP_VARIANT=fp16; this variant is int8"
    assert registry.modes["rgbd"].reason == reason


def test_a_pinned_int8_refused_by_its_load_time_check_leaves_its_source_answering(tmp_path, timing, monkeypatch):
    verify = selfcheck.verify

    def refuse_rgbd_int8(manifest, path, run):
        if manifest.name == "m_rgbd_int8":
            raise selfcheck.CheckFailed(manifest.name, "outputs deviate 0.300 from the reference on this CPU")
        return verify(manifest, path, run)

    monkeypatch.setattr(selfcheck, "verify", refuse_rgbd_int8)
    registry = load(build_pairs(tmp_path), variant="int8")
    assert registry.by_mode("rgbd").name == "m_rgbd" and registry.by_mode("depth").name == "m_depth_int8"
    assert registry.modes["rgbd"].basis == "refused"
    reason = "m_rgbd_int8 is refused: outputs deviate 0.300 from the reference on this CPU"
    assert registry.modes["rgbd"].reason == reason
    assert registry.ready  # the other models serve, as without a pin


@pytest.mark.parametrize("says", [FAST, SLOW])
@pytest.mark.parametrize(("pin", "default"), [("m_rgbd", "m_rgbd"), ("rgbd", None), ("depth", None)])
def test_a_pinned_default_answers_bare_rgb_depth_requests_whatever_the_timing_says(tmp_path, timing, says, pin,
                                                                                   default):
    timing.says = says
    registry = load(build_pairs(tmp_path), default_for_rgb_depth=pin)
    expected = default or registry.by_mode(pin).name  # a mode: whichever model answers it
    assert registry.choose(None, True).name == expected
    assert registry.defaults["rgb+depth"].basis == "pinned"
    assert registry.defaults["rgb+depth"].reason.startswith(f"pinned by GRASP_DEFAULT_FOR_RGB_DEPTH={pin}")


def test_both_pins_together_give_one_model_per_channel_set_whatever_the_timing_says(tmp_path, timing):
    answers = set()
    for says in (FAST, SLOW):
        timing.says = says
        registry = load(build_pairs(tmp_path), variant="float32", default_for_rgb_depth="rgbd")
        answers.add((registry.choose(None, True).name, registry.choose(None, False).name))
    assert answers == {("m_rgbd", "m_depth")}


@pytest.mark.parametrize(("setting", "value", "problem"), [
    ("default_for_rgb_depth", "m_nothing", "GRASP_DEFAULT_FOR_RGB_DEPTH=m_nothing: no model of that name is served"),
    ("default_for_depth", "m_rgbd", "GRASP_DEFAULT_FOR_DEPTH=m_rgbd: a rgbd model, which depth-only requests cannot"),
    ("default_for_rgb_depth", "grey_depth", "GRASP_DEFAULT_FOR_RGB_DEPTH=grey_depth: no model of mode grey_depth"),
])
def test_a_default_pin_nothing_loaded_fits_keeps_the_service_unready(tmp_path, timing, setting, value, problem):
    registry = load(build_pairs(tmp_path), **{setting: value})
    assert not registry.ready
    assert any(p.startswith(problem) for p in registry.problems), registry.problems


@pytest.mark.parametrize(("variable", "value", "message"), [
    ("GRASP_VARIANT", "fastest", "GRASP_VARIANT must be one of auto, float32, int8, fp16, not 'fastest'"),
    ("GRASP_DEFAULT_FOR_DEPTH", "rgbd", "GRASP_DEFAULT_FOR_DEPTH=rgbd: depth-only requests feed only mode depth"),
    ("GRASP_DEFAULT_FOR_RGB_DEPTH", " ", "GRASP_DEFAULT_FOR_RGB_DEPTH must be auto, a mode or a model name"),
])
def test_a_bad_value_fails_start_up_naming_the_variable(monkeypatch, capsys, variable, value, message):
    monkeypatch.setenv(variable, value)
    with pytest.raises(ValidationError, match=re.escape(message)):
        Settings()
    with pytest.raises(SystemExit) as exited:
        cli.main([])
    assert exited.value.code == 2
    assert f"python -m service: bad setting: {message}" in capsys.readouterr().err


def test_the_pin_is_read_from_the_environment_in_any_case(monkeypatch):
    monkeypatch.setenv("GRASP_VARIANT", " INT8 ")
    monkeypatch.setenv("GRASP_DEFAULT_FOR_RGB_DEPTH", "ugnet_rgbd")
    settings = Settings()
    assert (settings.variant, settings.default_for_rgb_depth, settings.default_for_depth) == ("int8", "ugnet_rgbd",
                                                                                              "auto")


def test_the_help_lists_the_pins():
    text = cli.build_parser().format_help()
    for variable in ("GRASP_VARIANT (default: auto)", "GRASP_DEFAULT_FOR_RGB_DEPTH (default: auto)",
                     "GRASP_DEFAULT_FOR_DEPTH (default: auto)", "GRASP_VARIANT_TIMING_RUNS (default: 5)"):
        assert variable in text


def test_the_choice_and_its_reason_are_logged_at_start_up(tmp_path, timing, caplog):
    timing.says = SLOW
    with caplog.at_level(logging.INFO, logger="service.registry"):
        load(build_pairs(tmp_path), variant="int8")
    messages = [r.getMessage() for r in caplog.records]
    assert ("mode rgbd answered by m_rgbd_int8 (GRASP_VARIANT=int8): pinned by GRASP_VARIANT=int8 (start-up timing: "
            "int8 0.80x the throughput of its source with every core busy, 0.70x alone)") in messages
    assert any(m.startswith("default for rgb+depth: m_rgbd_int8 (ranked): ranked first by closed-loop success")
               for m in messages)


def test_models_and_metrics_show_what_answers_and_why(tmp_path, timing, kit):
    timing.says = SLOW
    with kit.make_client(build_pairs(tmp_path), variant="int8", variant_timing_runs=1) as client:
        listing = client.get("/v1/models").json()
        metrics = client.get("/metrics").text
    assert listing["variant"] == "int8"
    models = {m["name"]: m for m in listing["models"]}
    assert models["m_rgbd_int8"]["serves_mode"] and not models["m_rgbd"]["serves_mode"]
    assert models["m_rgbd_int8"]["serves_mode_reason"].startswith("pinned by GRASP_VARIANT=int8 (start-up timing")
    assert models["m_rgbd"]["serves_mode_reason"] == "m_rgbd_int8 answers mode rgbd"
    assert models["m_rgbd_int8"]["speedup_vs_source"] == 0.8  # what the timing said, though it did not decide
    assert models["m_rgbd_int8"]["default_for"] == ["rgb+depth"]
    assert models["m_rgbd_int8"]["default_reason"]["rgb+depth"].startswith("ranked first by closed-loop success")
    assert models["m_depth_int8"]["default_reason"] == {"depth": "of the modes depth feeds, only depth is served"}
    defaults = {d["channels"]: d for d in listing["defaults"]}
    assert (defaults["rgb+depth"]["model"], defaults["rgb+depth"]["basis"]) == ("m_rgbd_int8", "ranked")
    assert defaults["depth"]["model"] == "m_depth_int8"
    assert re.search(r'grasp_mode_model_info\{basis="pinned",mode="rgbd",model="m_rgbd_int8",reason="pinned by '
                     r'GRASP_VARIANT=int8 [^"]*",variant="int8"\} 1\.0', metrics), metrics
    assert re.search(r'grasp_default_model_info\{basis="ranked",channels="rgb\+depth",mode="rgbd",'
                     r'model="m_rgbd_int8",reason="ranked first [^"]*"\} 1\.0', metrics)
    assert 'grasp_variant_speedup_ratio{load="busy",model="m_rgbd_int8"} 0.8' in metrics
