import math
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from model_export.datasets import load_dataset
from model_export.datasets.cornell import depth_from_pcd, load_cornell, read_rectangles
from model_export.datasets.jacquard import load_jacquard
from model_export.datasets.sample import DatasetFormatError


def test_cornell_rectangles_round_trip_exactly(tmp_path, writers):
    scenes = writers.write_cornell(tmp_path, 6)
    samples = load_cornell(tmp_path)
    assert [s.image_id for s in samples] == [f"{i // 5 + 1:02d}/pcd{i:04d}" for i in range(6)]
    for scene, sample in zip(scenes, samples, strict=True):
        assert [r.points.tolist() for r in sample.positives] == [r.points.tolist() for r in scene.positives]
        assert [r.points.tolist() for r in sample.negatives] == [r.points.tolist() for r in scene.negatives]
        assert np.array_equal(sample.load_rgb(), scene.rgb)
        assert np.array_equal(sample.load_depth_m(), scene.depth_m)


def test_generator_extras_are_ignored_and_meta_gives_the_main_object(cornell_dir):
    samples = load_cornell(cornell_dir)
    assert len(samples) == 6
    assert all(s.depth_path.name.endswith("d.tiff") and "clean" not in s.depth_path.name for s in samples)
    assert [s.object_id for s in samples] == ["obj0", "obj1", "obj2", "obj0", "obj1", "obj2"]
    assert samples[0].meta["height_m"] == 0.5


def test_nan_rows_skip_their_rectangle_with_a_warning(tmp_path, writers):
    path = tmp_path / "pcd0000cpos.txt"
    path.write_text("1 2\n3 4\n5 6\n7 8\nNaN NaN\n3 4\n5 6\n7 8\n10 20\n30 40\n50 60\n70 80\n")
    with pytest.warns(UserWarning, match=r"pcd0000cpos.txt:5"):
        rectangles = read_rectangles(path)
    assert [r.points[0].tolist() for r in rectangles] == [[1, 2], [10, 20]]


def test_malformed_line_raises_naming_file_and_line(tmp_path, writers):
    path = tmp_path / "pcd0000cpos.txt"
    path.write_text("1 2\n3 4\n5 six\n7 8\n")
    with pytest.raises(DatasetFormatError, match=r"pcd0000cpos.txt:3"):
        read_rectangles(path)


def test_incomplete_rectangle_raises_naming_its_first_line(tmp_path, writers):
    path = tmp_path / "pcd0000cpos.txt"
    path.write_text("1 2\n3 4\n5 6\n7 8\n\n1 2\n3 4\n")
    with pytest.raises(DatasetFormatError, match=r"pcd0000cpos.txt:6: rectangle has 2 of 4"):
        read_rectangles(path)


def test_malformed_label_file_fails_when_the_dataset_is_opened(tmp_path, writers):
    writers.write_cornell(tmp_path, 2)
    (tmp_path / "01" / "pcd0001cpos.txt").write_text("1 2 3\n")
    with pytest.raises(DatasetFormatError, match=r"pcd0001cpos.txt:1"):
        load_dataset(tmp_path)


def test_depth_is_generated_from_the_point_cloud_when_the_tiff_is_absent(tmp_path, writers):
    scenes = writers.write_cornell(tmp_path, 1, pcd=True)
    sample = load_cornell(tmp_path)[0]
    assert sample.depth_path.suffix == ".txt"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        depth = sample.load_depth_m()
    assert depth.dtype == np.float32
    assert np.allclose(depth, scenes[0].depth_m, atol=1e-5)
    cached = tmp_path / "01" / "pcd0000d.tiff"
    assert np.allclose(cv2.imread(str(cached), cv2.IMREAD_UNCHANGED), depth)
    assert load_cornell(tmp_path)[0].depth_path == cached


def test_pcd_points_without_a_pixel_stay_missing(tmp_path, writers):
    depth = np.full((4, 5), 0.5, np.float32)
    path = tmp_path / "pcd0000.txt"
    writers.write_pcd(path, depth)
    lines = path.read_text().splitlines()
    path.write_text("\n".join(line for line in lines if not line.endswith(" 7")) + "\n")  # drop pixel (1, 2)
    out = depth_from_pcd(path, shape=(4, 5))
    assert out[1, 2] == 0 and np.allclose(np.delete(out.ravel(), 7), 0.5)


def test_pcd_without_index_field_is_rejected(tmp_path, writers):
    path = tmp_path / "pcd0000.txt"
    path.write_text("VERSION .7\nFIELDS x y z\nDATA ascii\n1 2 3\n")
    with pytest.raises(DatasetFormatError, match="index"):
        depth_from_pcd(path, (4, 4))


def test_jacquard_grasps_round_trip_and_object_is_the_folder(tmp_path, writers):
    scenes = writers.write_jacquard(tmp_path, 4)
    samples = load_jacquard(tmp_path)
    assert [s.object_id for s in samples] == ["obj000", "obj000", "obj001", "obj001"]
    assert samples[1].image_id == "obj000/1_obj000"
    for scene, sample in zip(scenes, samples, strict=True):
        for a, b in zip(scene.positives, sample.positives, strict=True):
            assert np.allclose(a.points, b.points, atol=1e-9)
        assert sample.load_depth_m().dtype == np.float32


def test_jacquard_theta_is_clockwise_so_the_angle_is_negated(tmp_path, writers):
    folder = tmp_path / "abc"
    folder.mkdir()
    cv2.imwrite(str(folder / "0_abc_RGB.png"), np.zeros((8, 8, 3), np.uint8))
    cv2.imwrite(str(folder / "0_abc_stereo_depth.tiff"), np.ones((8, 8), np.float32))
    (folder / "0_abc_grasps.txt").write_text("4;5;30;20;6\n")
    (r,) = load_jacquard(tmp_path)[0].positives
    assert r.angle == pytest.approx(-math.radians(30))
    assert r.centre == pytest.approx((4, 5)) and (r.opening, r.jaw) == pytest.approx((20, 6))
    assert load_jacquard(tmp_path)[0].depth_path.name == "0_abc_stereo_depth.tiff"


def test_malformed_jacquard_line_names_file_and_line(tmp_path, writers):
    writers.write_jacquard(tmp_path, 1)
    path = next(Path(tmp_path).rglob("*_grasps.txt"))
    path.write_text(path.read_text() + "1;2;3\n")
    with pytest.raises(DatasetFormatError, match=rf"{path.name}:4"):
        load_jacquard(tmp_path)


def test_layout_is_detected(tmp_path, writers):
    writers.write_cornell(tmp_path / "c", 1)
    writers.write_jacquard(tmp_path / "j", 1)
    assert load_dataset(tmp_path / "c")[0].rgb_path.name == "pcd0000r.png"
    assert load_dataset(tmp_path / "j")[0].rgb_path.name.endswith("_RGB.png")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetFormatError, match="no cornell images"):
        load_dataset(tmp_path / "empty")
