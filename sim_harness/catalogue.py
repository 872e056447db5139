"""The object sets for the generator and the closed-loop harness: which objects, at what size; loading them into a
world with an appearance is `objects.py`'s job.

A set is a list of `ObjectSpec`s with stable ids ("random_urdfs/023", "shapes/box_7", "toys/mug",
"myfolder/cup"); the first id of an image names its main object for object-wise splits. The
random_urdfs objects are split by id: ids ending in 0 are the held-out test objects, reserved for
closed-loop testing, and never enter the "train" set. The named sets' meshes are scaled to a drawn size because at
their native size (10 x 13 cm for random_urdfs) most do not fit an 8 cm gripper; a folder of the user's own objects
keeps their native size unless a size range is given (`object_set(path, resize=...)`). The "test" set draws each
object's size so that it fits the gripper opened to at most MAX_TEST_CHORD_M (8 cm less the 2 cm opening margin,
less 5 mm) in the poses it rests in; "test_wide" keeps the 4-10 cm of earlier rounds, some of it too wide for any
grasp. "train_real" is "train" plus the hard composites and superquadrics of `hard_shapes.py` ("hard" alone), for
the generator's real-camera scenes.
"""
from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pybullet_data

from service.gripper import PANDA
from sim_harness.hard_shapes import COMPOSITE_COUNTS, SUPERQUADRIC_COUNT, composite_parts, superquadric_mesh
from sim_harness.hulls import UnusableMesh, simplified_hull
from sim_harness.physics import Part

DATA = Path(pybullet_data.getDataPath())
SHAPE_COUNTS = {"box": 40, "cylinder": 30, "lshape": 25, "tshape": 25, "ushape": 20, "plate": 20}
TOY_URDFS = {"lego": "lego/lego.urdf", "jenga": "jenga/jenga.urdf", "mug": "objects/mug.urdf"}
TOY_MESHES = {"cube": "toys/cube.obj", "cylinder": "toys/cylinder.obj", "prism": "toys/prism.obj"}
# others: 1; the hard groups take about 30 % of the draws of `train_real`
GROUP_WEIGHTS = {"random_urdfs": 0.45, "shapes": 0.4, "toys": 0.15, "composites": 0.25, "superquadrics": 0.2}
SET_NAMES = ("train", "train_real", "hard", "test", "dev", "test_wide", "adversarial", "adversarial_dev",
             "random_urdfs_train", "random_urdfs_test", "shapes", "toys")
ADVERSARIAL_COUNTS = {"dumbbell": 8, "flanged": 8, "mug": 8, "lying_cylinder": 8, "cross": 8, "thin_ring": 8}
MAX_TEST_CHORD_M = round(PANDA.max_width_m - 0.005, 6)  # the Panda's widest chord, less 5 mm


@dataclass(frozen=True)
class ObjectSpec:
    """What to load: a URDF, a mesh file, or procedural parts (already at their final size)."""

    object_id: str
    urdf: str = ""
    mesh: str = ""
    parts: tuple[Part, ...] = ()
    # largest horizontal extent after scaling (meshes, URDFs); None: loaded at the file's own size
    size_range_m: tuple[float, float] | None = (0.04, 0.10)


def _shape_parts(kind: str, rng: np.random.Generator) -> tuple[Part, ...]:
    """Procedural shapes spanning widths that fit the 8 cm gripper and some that do not."""
    box = Part.box
    if kind == "box":
        return (box(rng.uniform(0.015, 0.11), rng.uniform(0.02, 0.12), rng.uniform(0.02, 0.08)),)
    if kind == "cylinder":
        return (Part("cylinder", radius=rng.uniform(0.01, 0.05), length=rng.uniform(0.03, 0.10)),)
    if kind == "plate":
        return (box(rng.uniform(0.03, 0.12), rng.uniform(0.03, 0.12), rng.uniform(0.008, 0.015)),)
    t, length, h = rng.uniform(0.015, 0.03), rng.uniform(0.05, 0.12), rng.uniform(0.02, 0.05)
    if kind == "lshape":
        return box(length, t, h, 0.0, -length / 2 + t / 2), box(t, length, h, -length / 2 + t / 2, 0.0)
    if kind == "tshape":
        return box(length, t, h, 0.0, length / 2 - t / 2), box(t, length - t, h, 0.0, -t / 2)
    if kind == "ushape":
        return (box(length, t, h, 0.0, -length / 2 + t / 2), box(t, length, h, -length / 2 + t / 2, 0.0),
                box(t, length, h, length / 2 - t / 2, 0.0))
    raise ValueError(f"unknown shape kind {kind}")


def seeded_specs(group: str, counts: dict[str, int], make_parts, salt: str = "") -> list[ObjectSpec]:
    """`count` specs of each kind, each one's geometry drawn from a generator seeded by its id (`salt` + name), so an
    id always means one shape."""
    specs = []
    for kind, count in counts.items():
        for i in range(count):
            name = f"{kind}_{i}"
            rng = np.random.default_rng(zlib.crc32(f"{salt}{name}".encode()))
            specs.append(ObjectSpec(f"{group}/{name}", parts=make_parts(kind, rng)))
    return specs


def procedural_shapes() -> list[ObjectSpec]:
    return seeded_specs("shapes", SHAPE_COUNTS, _shape_parts)


def hard_shapes() -> list[ObjectSpec]:
    """Composites and superquadrics (`hard_shapes.py`): training objects only, at their own size."""
    superquadrics = [ObjectSpec(f"superquadrics/sq_{i}", mesh=superquadric_mesh(f"sq_{i}"), size_range_m=None)
                     for i in range(SUPERQUADRIC_COUNT)]
    return seeded_specs("composites", COMPOSITE_COUNTS, composite_parts) + superquadrics


def _adversarial_parts(kind: str, rng: np.random.Generator) -> tuple[Part, ...]:
    """Objects built to be hard in the way Dex-Net's adversarial set is: non-convex, most of the body too wide for
    the gripper, a thin flange, handle or bar as the only graspable part, or curved sides that push the fingers
    off. Body frame at the object's centre; z up."""
    box = Part.box

    def post(radius: float, height: float, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Part:
        return Part("cylinder", radius=radius, length=height, position=(x, y, z))

    if kind == "dumbbell":  # two ends too wide to grasp, joined by a thin low bar
        r, h, bar = rng.uniform(0.032, 0.042), rng.uniform(0.03, 0.045), rng.uniform(0.05, 0.08)
        t, bh = rng.uniform(0.01, 0.016), rng.uniform(0.012, 0.02)
        return (post(r, h, -(bar / 2 + r)), post(r, h, bar / 2 + r), box(bar + r, t, bh, z=(bh - h) / 2))
    if kind == "flanged":  # a plate too wide and too thin to grasp, with one thin fin standing on it off-centre
        side, thick = rng.uniform(0.09, 0.12), rng.uniform(0.006, 0.01)
        fin_t, fin_l, fin_h = rng.uniform(0.01, 0.015), rng.uniform(0.04, 0.06), rng.uniform(0.03, 0.04)
        x, y = rng.uniform(-0.02, 0.02, 2)
        return box(side, side, thick, z=-fin_h / 2), box(fin_t, fin_l, fin_h, x, y, thick / 2)
    if kind == "mug":  # a body too wide to grasp with a thin handle on its side
        r, h = rng.uniform(0.034, 0.042), rng.uniform(0.05, 0.08)
        reach, t = rng.uniform(0.025, 0.035), rng.uniform(0.008, 0.012)
        return post(r, h), box(reach + 0.005, t, h * 0.6, r + reach / 2 - 0.0025, 0.0, 0.0)
    if kind == "lying_cylinder":  # curved sides: a grasp off the top line slides the fingers off
        r, length = rng.uniform(0.015, 0.026), rng.uniform(0.08, 0.12)
        return (Part("cylinder", radius=r, length=length, orientation=(0.0, 0.7071068, 0.0, 0.7071068)),)
    if kind == "cross":  # non-convex: only across one arm at a time, near its middle
        t, length, h = rng.uniform(0.01, 0.014), rng.uniform(0.10, 0.12), rng.uniform(0.015, 0.025)
        return box(length, t, h), box(t, length, h)
    if kind == "thin_ring":  # a square ring too wide to span; only its thin walls can be grasped
        side, t, h = rng.uniform(0.09, 0.11), rng.uniform(0.008, 0.012), rng.uniform(0.02, 0.035)
        return (box(side, t, h, 0.0, (side - t) / 2), box(side, t, h, 0.0, -(side - t) / 2),
                box(t, side - 2 * t, h, (side - t) / 2, 0.0), box(t, side - 2 * t, h, -(side - t) / 2, 0.0))
    raise ValueError(f"unknown adversarial kind {kind!r}")


def adversarial_shapes(dev: bool = False) -> list[ObjectSpec]:
    """The adversarial test set: seeded by id like the shapes, never part of "train". With `dev`, its twin: the
    same kinds and counts drawn from other seeds, where rules for such objects are worked out before the test set
    judges them (as `dev` is to `test`)."""
    group = "adversarial_dev" if dev else "adversarial"
    return seeded_specs(group, ADVERSARIAL_COUNTS, _adversarial_parts, salt=f"{group}/")


def random_urdfs(test: bool) -> list[ObjectSpec]:
    """pybullet_data's random_urdfs: ids ending in 0 are the test split.

    Loaded from their meshes (their URDFs only add a scale, friction and mass, all redrawn here) so
    that the collision shape can be a simplified hull.
    """
    ids = [p.name for p in sorted((DATA / "random_urdfs").iterdir()) if p.is_dir()]
    return [ObjectSpec(f"random_urdfs/{i}", mesh=str(DATA / "random_urdfs" / i / f"{i}.obj"))
            for i in ids if i.endswith("0") == test]


def fitted_to_gripper(specs: list[ObjectSpec], max_chord_m: float = MAX_TEST_CHORD_M) -> list[ObjectSpec]:
    """Mesh specs whose drawn size keeps the hull's middle principal extent within `max_chord_m`.

    A body at rest lies with its thinnest extent near vertical, so the narrowest way across it seen from above is
    at most its middle extent: capping that makes every resting pose graspable by an opening of max_chord_m.
    """
    fitted = []
    for spec in specs:
        try:
            hull = simplified_hull(spec.mesh)
        except UnusableMesh:
            continue
        centred = hull - hull.mean(0)
        axes = np.linalg.svd(centred, full_matrices=False)[2]
        extents = np.sort(np.ptp(centred @ axes.T, axis=0))
        horizontal = float(max(np.ptp(hull[:, 0]), np.ptp(hull[:, 1])))
        cap = max_chord_m * horizontal / max(float(extents[1]), 1e-9)  # largest horizontal extent at the cap
        low, high = spec.size_range_m
        fitted.append(replace(spec, size_range_m=(min(low, cap), min(high, cap))))
    return fitted


def toys() -> list[ObjectSpec]:
    specs = [ObjectSpec(f"toys/{k}", urdf=str(DATA / v)) for k, v in TOY_URDFS.items()]
    return specs + [ObjectSpec(f"toys/{k}", mesh=str(DATA / v)) for k, v in TOY_MESHES.items()]


def folder(path: str, size_range_m: tuple[float, float] | None = None) -> list[ObjectSpec]:
    """Every URDF under `path` (recursively); if it has none, every OBJ mesh. At their own size unless
    `size_range_m` gives the range their largest horizontal extent is drawn from: a user's objects are usually
    modelled at the size they are meant to have."""
    root = Path(path)
    urdfs = sorted(root.rglob("*.urdf"))
    if urdfs:
        return [ObjectSpec(f"{root.name}/{u.stem}", urdf=str(u), size_range_m=size_range_m) for u in urdfs]
    meshes = sorted(root.rglob("*.obj"))
    if not meshes:
        raise FileNotFoundError(f"no .urdf or .obj files under {path}")
    return [ObjectSpec(f"{root.name}/{m.stem}", mesh=str(m), size_range_m=size_range_m) for m in meshes]


def object_set(name: str, resize: tuple[float, float] | None = None) -> list[ObjectSpec]:
    """A named set (see SET_NAMES) or a folder path. "train" never holds random_urdfs test ids.

    `resize` (metres): draw every mesh and URDF object's largest horizontal extent from this range instead of the
    set's own sizes (procedural shapes keep theirs). Without it a folder keeps its objects' native size.
    """
    if Path(name).is_dir() and name not in SET_NAMES:
        return folder(name, resize)
    specs = _named_set(name)
    if resize is None:
        return specs
    return [replace(s, size_range_m=tuple(resize)) if s.mesh or s.urdf else s for s in specs]


def _named_set(name: str) -> list[ObjectSpec]:
    if name == "train":
        return random_urdfs(test=False) + procedural_shapes() + toys()
    if name == "train_real":
        return _named_set("train") + hard_shapes()
    if name == "hard":
        return hard_shapes()
    if name == "test":
        return fitted_to_gripper(random_urdfs(test=True))
    if name == "dev":  # trained-on objects drawn as `test` draws its own: where planner rules are worked out
        return fitted_to_gripper(random_urdfs(test=False))
    if name in ("test_wide", "random_urdfs_test"):
        return random_urdfs(test=True)
    if name in ("adversarial", "adversarial_dev"):
        return adversarial_shapes(dev=name == "adversarial_dev")
    if name == "random_urdfs_train":
        return random_urdfs(test=False)
    if name == "shapes":
        return procedural_shapes()
    if name == "toys":
        return toys()
    raise ValueError(f"unknown object set {name!r}: use one of {SET_NAMES} or a folder of URDF/OBJ files")


def draw_spec(pool: Sequence[ObjectSpec], rng: np.random.Generator) -> ObjectSpec:
    """A group (the id's prefix) by `GROUP_WEIGHTS`, then an object of it uniformly.

    Drawing per group keeps the 900 random_urdfs from crowding out the shapes and toys.
    """
    groups: dict[str, list[ObjectSpec]] = {}
    for spec in pool:
        groups.setdefault(spec.object_id.split("/")[0], []).append(spec)
    names = sorted(groups)
    weights = np.array([GROUP_WEIGHTS.get(n, 1.0) for n in names])
    members = groups[names[int(rng.choice(len(names), p=weights / weights.sum()))]]
    return members[int(rng.integers(len(members)))]
