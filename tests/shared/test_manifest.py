"""The manifest ties one ONNX file to its preprocessing and training record."""

import pytest

from service.manifest import Manifest, ManifestError, sha256_file
from service.preprocess import PreprocessConfig


def make(tmp_path, **kw):
    onnx = tmp_path / "m.onnx"
    onnx.write_bytes(b"model bytes")
    fields = dict(name="m", mode="rgbd", onnx_file="m.onnx", sha256=sha256_file(onnx))
    fields.update(kw)
    return Manifest(**fields), onnx


def test_round_trips_through_json(tmp_path):
    m, _ = make(tmp_path, preprocess=PreprocessConfig(crop_fraction=0.8), training={"images": 3})
    m.save(tmp_path / "m.json")
    back = Manifest.load(tmp_path / "m.json")
    assert back == m
    assert back.channels == ["r", "g", "b", "depth"] and back.n_channels == 4


def test_verify_detects_a_replaced_model(tmp_path):
    m, onnx = make(tmp_path)
    assert m.verify(tmp_path / "m.json") == onnx
    onnx.write_bytes(b"other bytes")
    with pytest.raises(ManifestError, match="sha256"):
        m.verify(tmp_path / "m.json")
    onnx.unlink()
    with pytest.raises(ManifestError, match="missing"):
        m.verify(tmp_path / "m.json")


def test_unknown_mode_and_fields_are_rejected(tmp_path):
    with pytest.raises(ManifestError, match="mode"):
        make(tmp_path, mode="thermal")
    m, _ = make(tmp_path)
    data = m.to_dict() | {"surprise": 1}
    with pytest.raises(ManifestError, match="surprise"):
        Manifest.from_dict(data)


def test_onnx_path_never_leaves_the_manifest_folder(tmp_path):
    m, _ = make(tmp_path, onnx_file="../../etc/passwd")
    assert m.onnx_path(tmp_path / "m.json") == tmp_path / "passwd"


@pytest.mark.parametrize(("section", "field", "value", "named"), [
    ("postprocess", "quality_knots", [[0.5, 0.2], [0.3, 0.4]], "quality_knots"),
    ("postprocess", "q_sigma", "wide", "postprocess.q_sigma"),
    ("preprocess", "support_band_m", [1], "preprocess.support_band_m"),
    ("preprocess", "plane_grid", 8, "plane_grid"),
])
def test_a_bad_section_field_is_a_load_error_naming_it(tmp_path, section, field, value, named):
    m, _ = make(tmp_path)
    data = m.to_dict()
    data[section] = {**data[section], field: value}
    with pytest.raises(ManifestError, match=named):
        Manifest.from_dict(data)


def test_the_view_constants_travel_in_the_manifest(tmp_path):
    m, _ = make(tmp_path, preprocess=PreprocessConfig(kind="metric", support_band_m=0.006))
    assert Manifest.from_dict(m.to_dict()).preprocess.support_band_m == 0.006
