from dataclasses import replace

import pytest

from model_export.datasets import load_dataset
from model_export.datasets.splits import Split, extend_split, make_split


@pytest.fixture
def samples(tmp_path, writers):
    writers.write_cornell(tmp_path, 30, meta=True)
    return load_dataset(tmp_path)


def test_image_split_is_80_20_disjoint_and_covers_every_image(samples):
    split = make_split(samples, "image", seed=3)
    assert len(split.test) == 6 and len(split.train) + len(split.val) == 24 and len(split.val) >= 1
    ids = split.train + split.val + split.test
    assert sorted(ids) == sorted(s.image_id for s in samples) and len(set(ids)) == len(ids)


def test_split_is_reproducible_from_its_seed(samples):
    assert make_split(samples, "image", seed=3) == make_split(samples, "image", seed=3)
    assert make_split(samples, "image", seed=3).test != make_split(samples, "image", seed=4).test


def test_object_split_keeps_each_object_on_one_side(samples):
    split = make_split(samples, "object", seed=0)
    objects = {s.image_id: s.object_id for s in samples}
    sides = [{objects[i] for i in split.ids(subset)} for subset in ("train", "val", "test")]
    assert all(sides) and not (sides[0] & sides[1] or sides[0] & sides[2] or sides[1] & sides[2])


def test_object_split_without_object_ids_is_refused(tmp_path, writers):
    writers.write_cornell(tmp_path, 4)
    with pytest.raises(ValueError, match="object ids"):
        make_split(load_dataset(tmp_path), "object")


def test_split_file_round_trips_and_selects_the_listed_images(samples, tmp_path):
    split = make_split(samples, "image", seed=1)
    split.save(tmp_path / "split.json")
    loaded = Split.load(tmp_path / "split.json")
    assert loaded == split
    assert [s.image_id for s in loaded.select(samples, "test")] == split.test


def test_selecting_images_missing_from_the_data_fails(samples):
    split = Split(kind="image", seed=0, train=["nope"], val=[], test=[])
    with pytest.raises(ValueError, match="nope"):
        split.select(samples, "train")


def test_a_split_within_a_smaller_generation_keeps_each_image_on_its_side(samples):
    split = make_split(samples, "object", seed=0)
    first = samples[:12]
    within = split.within(first)
    for subset in ("train", "val", "test"):
        assert within.ids(subset) == [i for i in split.ids(subset) if i in {s.image_id for s in first}]
    assert sorted(within.train + within.val + within.test) == sorted(s.image_id for s in first)
    assert [s.image_id for s in within.select(first, "train")] == within.train


def test_an_extended_split_keeps_old_objects_on_their_side_and_splits_the_new_ones(samples):
    base_samples = samples[:15]
    base = make_split(base_samples, "object", seed=0)
    grown = samples[:15] + [replace(s, object_id=f"new{i % 10}") for i, s in enumerate(samples[15:])]
    split = extend_split(base, grown, seed=1)
    ids = split.train + split.val + split.test
    assert sorted(ids) == sorted(s.image_id for s in grown) and len(set(ids)) == len(ids)
    for subset in ("train", "val", "test"):
        assert set(base.ids(subset)) <= set(split.ids(subset))
    objects = {s.image_id: s.object_id for s in grown}
    new_sides = [{objects[i] for i in split.ids(subset) if objects[i].startswith("new")}
                 for subset in ("train", "val", "test")]
    assert all(new_sides) and sum(len(side) for side in new_sides) == 10


def test_extending_a_split_whose_images_are_gone_or_not_object_wise_fails(samples):
    with pytest.raises(ValueError, match="not in the dataset"):
        extend_split(Split(kind="object", seed=0, train=["nope"], val=[], test=[]), samples)
    with pytest.raises(ValueError, match="object-wise"):
        extend_split(make_split(samples, "image", seed=0), samples)


def test_extra_images_showing_a_held_out_object_never_train(samples):
    from model_export.datasets.splits import scene_objects, training_only

    split = make_split(samples, "object", seed=0)
    by_id = {s.image_id: s for s in samples}
    held_out = {by_id[i].object_id for i in split.val + split.test}
    trained = {by_id[i].object_id for i in split.train}
    one_held, one_trained = sorted(held_out)[0], sorted(trained)[0]
    scenes = [[one_trained, "new1"], ["new2", one_held], ["new3"], [one_held], []]  # clutter: several per image
    extra = [replace(s, image_id=f"more/{s.image_id}", object_id=(ids or [None])[0], meta={**s.meta, "object_ids": ids})
             for s, ids in zip(samples, scenes, strict=False)]
    kept, left_out = training_only(split, samples, extra)
    assert [scene_objects(s) for s in kept] == [{one_trained, "new1"}, {"new3"}]
    assert len(left_out) == 3  # a held-out object beside a new one, one alone, and an image naming none
    assert split == make_split(samples, "object", seed=0)  # the split (and its figures) stay as they were


def test_the_held_out_command_lists_the_objects_of_the_validation_and_test_images(samples, tmp_path):
    import json

    from model_export.__main__ import main
    from model_export.datasets.splits import scene_objects

    split = make_split(samples, "object", seed=0)
    split.save(tmp_path / "split.json")
    main(["held-out", "--data", str(tmp_path), "--split", str(tmp_path / "split.json"),
          "--out", str(tmp_path / "held_out.json")])
    by_id = {s.image_id: s for s in samples}
    listed = set(json.loads((tmp_path / "held_out.json").read_text()))
    assert listed == set().union(*(scene_objects(by_id[i]) for i in split.val + split.test))
    assert {by_id[i].object_id for i in split.val + split.test} <= listed
    assert not listed & {by_id[i].object_id for i in split.train}
