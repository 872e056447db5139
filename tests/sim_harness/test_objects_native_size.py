"""A folder of the user's objects keeps their native size unless a size range is asked for."""
import argparse

import numpy as np
import pytest

from sim_harness.catalogue import object_set
from sim_harness.objects import ObjectLoader, random_appearance
from sim_harness.physics import Physics, Pose
from sim_harness.trials import add_arguments


def write_block(folder, half_m=(0.06, 0.015, 0.01)):
    folder.mkdir()
    corners = [(x, y, z) for x in (-half_m[0], half_m[0]) for y in (-half_m[1], half_m[1])
               for z in (-half_m[2], half_m[2])]
    (folder / "block.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in corners) + "f 1 2 3\n")
    return folder


def loaded_extent_m(specs, seed=0):
    [spec] = specs
    appearance = random_appearance(spec, np.random.default_rng(seed), texture_count=0)
    loader = ObjectLoader()
    with Physics() as physics:
        obj = loader.load(physics, spec, Pose((0.0, 0.0, 0.2)), appearance, [])
        lo, hi = physics.aabb(obj.body)
    loader.close()
    return float(max(hi[:2] - lo[:2])), appearance


def test_a_folder_keeps_its_objects_native_size(tmp_path):
    folder = write_block(tmp_path / "mine")
    extent, appearance = loaded_extent_m(object_set(str(folder)))
    assert appearance.scale is None
    assert extent == pytest.approx(0.12, abs=0.006)  # 12 cm long as modelled (PyBullet pads its boxes a little)


def test_resize_draws_the_largest_horizontal_extent_from_the_range(tmp_path):
    folder = write_block(tmp_path / "mine")
    extent, appearance = loaded_extent_m(object_set(str(folder), resize=(0.05, 0.05)))
    assert appearance.scale == pytest.approx(0.05)
    assert extent == pytest.approx(0.05, abs=0.006)
    named = object_set("test", resize=(0.03, 0.04))
    assert {s.size_range_m for s in named} == {(0.03, 0.04)}  # a named set's sizes give way too
    assert object_set("test")[0].size_range_m != (0.03, 0.04)


def test_trials_takes_resize_and_defaults_to_native():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    base = ["--oracle", "--out", "x", "--objects", "some_folder"]
    assert parser.parse_args(base).resize is None
    assert parser.parse_args([*base, "--resize", "0.04", "0.10"]).resize == [0.04, 0.10]
