"""Image-wise and object-wise train / test splits (80 / 20 as in the paper), saved as JSON files.

A split lists image ids, so a result can always be traced to the exact images it was measured on.
A slice of the training part (`val_fraction`) is held out as a validation set for picking the best
checkpoint, so the test part is never looked at during training. Object-wise splits keep every image
of an object on one side; they need object ids (Jacquard folders, the generator's meta JSON).
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from model_export.datasets.sample import GraspSample

SPLIT_KINDS = ("image", "object")
SUBSETS = ("train", "val", "test")


@dataclass(frozen=True)
class Split:
    kind: str
    seed: int
    train: list[str]
    val: list[str]
    test: list[str]

    def ids(self, subset: str) -> list[str]:
        if subset not in SUBSETS:
            raise ValueError(f"unknown subset {subset!r}; expected one of {SUBSETS}")
        return getattr(self, subset)

    def select(self, samples: list[GraspSample], subset: str) -> list[GraspSample]:
        """The samples of one subset, in split order; an id missing from the data is an error."""
        by_id = {sample.image_id: sample for sample in samples}
        missing = [i for i in self.ids(subset) if i not in by_id]
        if missing:
            raise ValueError(f"{len(missing)} {subset} images of the split are not in the dataset, e.g. {missing[0]}")
        return [by_id[i] for i in self.ids(subset)]

    def within(self, samples: list[GraspSample]) -> Split:
        """The same split, of the images `samples` holds: a smaller generation of the same seeded data has the
        first images of a larger one (scenes are drawn per scene), so every image keeps its side."""
        present = {sample.image_id for sample in samples}
        return Split(self.kind, self.seed, *([i for i in self.ids(s) if i in present] for s in SUBSETS))

    def summary(self) -> dict:
        return {"kind": self.kind, "seed": self.seed, **{s: len(self.ids(s)) for s in SUBSETS}}

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(asdict(self), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> Split:
        data = json.loads(Path(path).read_text())
        return cls(**{k: data[k] for k in ("kind", "seed", "train", "val", "test")})


def make_split(samples: list[GraspSample], kind: str = "image", seed: int = 0,
               test_fraction: float = 0.2, val_fraction: float = 0.1) -> Split:
    """Seeded split; `val_fraction` is a fraction of the training part. Same inputs, same split."""
    if kind not in SPLIT_KINDS:
        raise ValueError(f"unknown split kind {kind!r}; expected one of {SPLIT_KINDS}")
    if kind == "image":
        groups = {sample.image_id: [sample.image_id] for sample in samples}
    else:
        unknown = [s.image_id for s in samples if s.object_id is None]
        if unknown:
            raise ValueError(f"object-wise split needs object ids; {len(unknown)} images have none, e.g. {unknown[0]}")
        groups = {}
        for sample in samples:
            groups.setdefault(sample.object_id, []).append(sample.image_id)
    keys = sorted(groups)
    order = [keys[i] for i in np.random.default_rng(seed).permutation(len(keys))]
    n_test = _share(len(order), test_fraction)
    n_val = _share(len(order) - n_test, val_fraction)
    test, val, train = order[:n_test], order[n_test:n_test + n_val], order[n_test + n_val:]

    def images(selected: list[str]) -> list[str]:
        return sorted(i for key in selected for i in groups[key])

    return Split(kind=kind, seed=seed, train=images(train), val=images(val), test=images(test))


def extend_split(base: Split, samples: list[GraspSample], seed: int = 0, test_fraction: float = 0.2,
                 val_fraction: float = 0.1) -> Split:
    """An object-wise split of a grown dataset that keeps every object of `base` on its side.

    A model trained on `base`'s training objects can then go on training on the larger set without its validation
    or test objects leaking into training. Objects new to the dataset are split as `make_split` would.
    """
    if base.kind != "object":
        raise ValueError(f"only object-wise splits can be extended, not {base.kind!r}")
    side_of_image = {i: subset for subset in SUBSETS for i in base.ids(subset)}
    present = {s.image_id for s in samples}
    missing = [i for i in side_of_image if i not in present]
    if missing:
        raise ValueError(f"{len(missing)} images of the base split are not in the dataset, e.g. {missing[0]}")
    side_of_object: dict[str, str] = {}
    for sample in samples:
        if sample.image_id in side_of_image:
            side_of_object.setdefault(sample.object_id, side_of_image[sample.image_id])
    grown = make_split([s for s in samples if s.object_id not in side_of_object], "object", seed, test_fraction,
                       val_fraction)
    ids = {subset: list(grown.ids(subset)) for subset in SUBSETS}
    for sample in samples:
        if sample.object_id in side_of_object:
            ids[side_of_object[sample.object_id]].append(sample.image_id)
    return Split(kind="object", seed=seed, **{subset: sorted(ids[subset]) for subset in SUBSETS})


def _share(n: int, fraction: float) -> int:
    """Round a share of n, keeping at least one item on each side whenever n allows it."""
    if n < 2 or fraction <= 0:
        return 0
    return min(max(1, round(n * fraction)), n - 1)


def scene_objects(sample: GraspSample) -> set[str]:
    """Every object an image shows (the generator's meta lists them all; other layouts name one or none)."""
    listed = sample.meta.get("object_ids") or []
    return {str(o) for o in listed} or ({sample.object_id} if sample.object_id else set())


def held_out_objects(split: Split, samples: list[GraspSample]) -> set[str]:
    """Every object shown by the split's validation or test images among `samples`."""
    by_id = {sample.image_id: sample for sample in samples}
    return set().union(*(scene_objects(by_id[i]) for subset in ("val", "test") for i in split.ids(subset)
                         if i in by_id))


def training_only(split: Split, samples: list[GraspSample], extra: list[GraspSample]) -> tuple[list[GraspSample],
                                                                                              list[GraspSample]]:
    """The images of another dataset that may join `split`'s training side: (kept, left out).

    An extra image that shows any object of the split's validation or test images is left out, so adding data
    (e.g. cluttered scenes of the same object pool) never puts a held-out object into training; an image with no
    object ids cannot be checked and is left out too. The split itself, and so every figure measured on its
    validation and test images, is unchanged.
    """
    held_out = held_out_objects(split, samples)
    kept, left_out = [], []
    for sample in extra:
        shown = scene_objects(sample)
        (kept if shown and not shown & held_out else left_out).append(sample)
    return kept, left_out
