"""Object sets keep the random_urdfs test ids out of training and give stable ids."""
import numpy as np

from sim_harness.catalogue import ObjectSpec, object_set
from sim_harness.hulls import simplified_hull
from sim_harness.objects import ObjectLoader, random_appearance
from sim_harness.physics import Physics, Pose


def test_train_set_never_holds_random_urdfs_test_ids():
    train = [s.object_id for s in object_set("train") if s.object_id.startswith("random_urdfs/")]
    test = [s.object_id for s in object_set("test")]
    assert len(train) == 900 and len(test) == 100
    assert all(not i.endswith("0") for i in train) and all(i.endswith("0") for i in test)
    groups = {s.object_id.split("/")[0] for s in object_set("train")}
    assert groups == {"random_urdfs", "shapes", "toys"}


def test_procedural_shapes_are_stable_and_span_the_gripper_opening():
    first, second = object_set("shapes"), object_set("shapes")
    assert first == second
    widths = []
    for spec in first:
        if spec.object_id.startswith("shapes/box_"):
            (part,) = spec.parts
            widths.append(2 * min(part.half_extents[:2]))
    assert min(widths) < 0.04 and max(widths) > 0.08  # some fit the 8 cm gripper, some do not


def test_meshes_are_scaled_to_the_drawn_size(tmp_path):
    spec = object_set("random_urdfs_train")[0]
    assert len(simplified_hull(spec.mesh)) <= 48
    appearance = random_appearance(spec, np.random.default_rng(0), texture_count=0)
    loader = ObjectLoader()
    with Physics() as physics:
        obj = loader.load(physics, spec, Pose((0.0, 0.0, 0.2)), appearance, [])
        lo, hi = physics.aabb(obj.body)
    loader.close()
    assert abs(max(hi[:2] - lo[:2]) - appearance.scale) < 0.01


def test_a_folder_of_meshes_is_an_object_set(tmp_path):
    folder = tmp_path / "cubes"
    folder.mkdir()
    corners = [(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    (folder / "unit.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in corners) + "f 1 2 3\n")
    specs = object_set(str(folder))
    assert specs == [ObjectSpec("cubes/unit", mesh=str(folder / "unit.obj"), size_range_m=None)]  # native size


def test_the_adversarial_set_is_seeded_and_never_trained_on():
    from sim_harness.catalogue import adversarial_shapes, object_set

    first, again = adversarial_shapes(), adversarial_shapes()
    assert first == again and len({s.object_id for s in first}) == len(first) >= 40
    train_ids = {s.object_id for s in object_set("train")}
    assert not train_ids & {s.object_id for s in object_set("adversarial")}


def test_the_adversarial_dev_twin_has_the_same_kinds_and_other_shapes():
    from sim_harness.catalogue import object_set

    test, dev = object_set("adversarial"), object_set("adversarial_dev")
    kinds = [s.object_id.split("/")[1] for s in test]
    assert [s.object_id.split("/")[1] for s in dev] == kinds
    assert all(s.object_id.startswith("adversarial_dev/") for s in dev)
    assert all(a.parts != b.parts for a, b in zip(test, dev, strict=True))  # drawn from other seeds


def test_the_graspable_test_set_caps_each_objects_middle_extent_at_the_gripper():
    import numpy as np

    from sim_harness.catalogue import MAX_TEST_CHORD_M, object_set
    from sim_harness.hulls import simplified_hull

    for spec in object_set("test")[:20]:
        hull = simplified_hull(spec.mesh)
        horizontal = max(np.ptp(hull[:, 0]), np.ptp(hull[:, 1]))
        centred = hull - hull.mean(0)
        extents = np.sort(np.ptp(centred @ np.linalg.svd(centred, full_matrices=False)[2].T, axis=0))
        largest_scale = spec.size_range_m[1] / horizontal
        assert extents[1] * largest_scale <= MAX_TEST_CHORD_M + 1e-9
    assert {s.object_id for s in object_set("test")} == {s.object_id for s in object_set("test_wide")}
