"""Which loaded model answers a request that names only a mode."""
import json

from service.registry import Registry
from service.settings import Settings
from tests.tiny_models import build_model


def test_a_mode_picks_the_float32_original_before_its_variants(tmp_path):
    for name in ("a_rgbd_int8", "b_rgbd"):  # the variant sorts first by name
        build_model(tmp_path, name, "rgbd")
    manifest = tmp_path / "a_rgbd_int8.json"
    manifest.write_text(json.dumps({**json.loads(manifest.read_text()), "training": {"variant": "int8"}}))
    registry = Registry.load(tmp_path, Settings(model_dir=tmp_path))
    assert registry.by_mode("rgbd").manifest.name == "b_rgbd"
    assert registry.choose(None, True).manifest.name == "b_rgbd"
    assert registry.choose(None, True, "a_rgbd_int8").manifest.name == "a_rgbd_int8"
