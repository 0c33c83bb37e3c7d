"""The built-in object library: procedural objects with seeded parameter variation.

Each family draws its parameters from its own seeded generator, so the library is identical on
every machine and every call. Three splits:

* ``train`` (128 objects, 17 families): boxes, cylinders, spheres, ellipsoids, capsules,
  superquadrics, mugs, bottles, cans, cups, bowls, dumbbells, T-handles, L-shapes, thin flat
  plates, thin upright books and (library version 3) mallets; version 2, the library of the
  v2 data, is the same less the mallets. The first 35 (``box_01`` ...) are the objects of library v1,
  unchanged; the others continue each family's numbering from a second seeded stream.
* ``val`` (``<family>_vNN``, 2 per train family): new draws from the train ranges, for model
  selection, so that the test objects are never used to choose a model.
* ``test`` (15 objects, unchanged since v1): unseen parameter ranges of train families (boxier /
  diamond superquadrics, slender bottles, a strongly tapered cup, deep bowls) and a family that
  never appears in train (``hammer``).
"""

from __future__ import annotations

import difflib
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import numpy as np

from fpte.errors import SceneError
from fpte.scene.objects import procedural as P
from fpte.scene.objects.object_spec import ObjectSpec

SPLITS: tuple[str, ...] = ("train", "val", "test", "all")

LIBRARY_SEED = 20_24
# 2: the v2 data's library (120 train objects); 3: adds the mallets (128 train, 34 val). A
# family's draws do not depend on the others, so every object of version 2 is the same in 3.
LIBRARY_VERSION = 3
LIBRARY_VERSIONS: tuple[int, ...] = (2, 3)

# (rng, name, split) -> object; split is "train" or "test"
_Maker = Callable[[np.random.Generator, str, str], ObjectSpec]


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    """Uniform draw rounded to 0.1 mm (or 1e-4 of a unit) for readable parameters."""
    return round(float(rng.uniform(lo, hi)), 4)


def _box(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    if split == "train":
        size = (_u(rng, 0.045, 0.075), _u(rng, 0.045, 0.075), _u(rng, 0.05, 0.16))
    else:  # slim and tall
        size = (_u(rng, 0.040, 0.045), _u(rng, 0.040, 0.045), _u(rng, 0.17, 0.19))
    return P.box(name, size)


def _cylinder(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    if split == "train":
        return P.cylinder(name, _u(rng, 0.022, 0.040), _u(rng, 0.06, 0.16))
    return P.cylinder(name, _u(rng, 0.041, 0.044), _u(rng, 0.045, 0.055))  # squat puck


def _sphere(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    if split == "train":
        return P.sphere(name, _u(rng, 0.025, 0.038))
    return P.sphere(name, _u(rng, 0.039, 0.042))


def _ellipsoid(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    radii = (_u(rng, 0.035, 0.045), _u(rng, 0.030, 0.035), _u(rng, 0.020, 0.028))
    return P.ellipsoid(name, radii)


def _capsule(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    if split == "train":
        return P.capsule(name, _u(rng, 0.018, 0.025), _u(rng, 0.10, 0.16))
    return P.capsule(name, _u(rng, 0.026, 0.028), _u(rng, 0.17, 0.19))


def _superquadric(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    radii = (_u(rng, 0.025, 0.04), _u(rng, 0.025, 0.04), _u(rng, 0.025, 0.06))
    if split == "train":
        e1, e2 = _u(rng, 0.3, 0.7), _u(rng, 0.3, 1.0)
    else:  # boxier profile, diamond-like cross-section
        e1, e2 = _u(rng, 0.2, 0.3), _u(rng, 1.2, 1.8)
    return P.superquadric(name, radii, e1, e2)


def _mug(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    if split == "train":
        r, h = _u(rng, 0.035, 0.042), _u(rng, 0.08, 0.105)
    else:  # narrow and tall
        r, h = _u(rng, 0.030, 0.032), _u(rng, 0.11, 0.12)
    return P.mug(name, r, h, _u(rng, 0.004, 0.006), handle_reach=_u(rng, 0.02, 0.03))


def _bottle(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    if split == "train":
        r, hb = _u(rng, 0.028, 0.036), _u(rng, 0.10, 0.14)
    else:  # slender
        r, hb = _u(rng, 0.024, 0.026), _u(rng, 0.145, 0.15)
    return P.bottle(name, r, hb, _u(rng, 0.011, 0.014), _u(rng, 0.025, 0.04))


def _can(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    if split == "train":
        return P.can(name, _u(rng, 0.026, 0.034), _u(rng, 0.08, 0.13))
    return P.can(name, _u(rng, 0.036, 0.038), _u(rng, 0.055, 0.065))


def _cup(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    rb = _u(rng, 0.024, 0.030) if split == "train" else _u(rng, 0.021, 0.023)
    flare = _u(rng, 0.006, 0.012) if split == "train" else _u(rng, 0.016, 0.019)
    return P.cup(name, rb, rb + flare, _u(rng, 0.08, 0.11), _u(rng, 0.0035, 0.005))


def _bowl(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    if split == "train":  # shallow and wide (the test bowls are deeper)
        return P.bowl(name, _u(rng, 0.028, 0.034), _u(rng, 0.044, 0.05), _u(rng, 0.03, 0.04))
    return P.bowl(name, _u(rng, 0.022, 0.028), _u(rng, 0.042, 0.05), _u(rng, 0.04, 0.055))


def _dumbbell(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    return P.dumbbell(
        name, _u(rng, 0.03, 0.038), _u(rng, 0.015, 0.02), _u(rng, 0.012, 0.016), _u(rng, 0.06, 0.1)
    )


def _t_handle(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    base = (_u(rng, 0.09, 0.12), _u(rng, 0.045, 0.06), _u(rng, 0.018, 0.025))
    return P.t_handle(name, base, _u(rng, 0.012, 0.016), _u(rng, 0.07, 0.1))


def _hammer(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    head = (_u(rng, 0.03, 0.04), _u(rng, 0.08, 0.11), _u(rng, 0.035, 0.045))
    return P.hammer(name, _u(rng, 0.13, 0.17), _u(rng, 0.011, 0.0145), head)


def _mallet(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """A tool with a head and a handle, lying down (library v3): the train set's relative of
    the test hammers, with a round head instead of a box."""
    return P.mallet(
        name, _u(rng, 0.12, 0.18), _u(rng, 0.01, 0.014), _u(rng, 0.018, 0.025), _u(rng, 0.07, 0.10)
    )


def _l_stack(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    by = _u(rng, 0.045, 0.06)
    if split == "train":
        base = (_u(rng, 0.09, 0.12), by, _u(rng, 0.03, 0.045))
        top = (_u(rng, 0.035, 0.045), by, _u(rng, 0.04, 0.07))
    else:  # a narrower tower on a thinner slab
        base = (_u(rng, 0.12, 0.13), by, _u(rng, 0.02, 0.025))
        top = (_u(rng, 0.03, 0.034), _u(rng, 0.03, 0.04), _u(rng, 0.08, 0.1))
    return P.l_stack(name, base, top)


def _plate(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Thin and flat, lying on the table (a coaster, a tablet, a small tray)."""
    return P.box(name, (_u(rng, 0.07, 0.12), _u(rng, 0.06, 0.10), _u(rng, 0.008, 0.02)))


def _book(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Thin and upright (a book, a phone box standing on its edge)."""
    return P.box(name, (_u(rng, 0.022, 0.035), _u(rng, 0.08, 0.12), _u(rng, 0.09, 0.14)))


@dataclass(frozen=True)
class _Family:
    name: str
    n_train: int  # library v1: these and the test objects come from the first stream
    n_test: int
    make: _Maker
    n_extra_train: int = 0  # train objects from the second stream
    n_val: int = 0  # val objects from the third stream (train ranges)
    since: int = 2  # the library version that added the family


_FAMILIES: tuple[_Family, ...] = (
    _Family("box", 5, 1, _box, 8, 2),
    _Family("cylinder", 4, 1, _cylinder, 8, 2),
    _Family("sphere", 2, 1, _sphere, 4, 2),
    _Family("ellipsoid", 2, 0, _ellipsoid, 4, 2),
    _Family("capsule", 2, 1, _capsule, 4, 2),
    _Family("superquadric", 4, 2, _superquadric, 8, 2),
    _Family("mug", 3, 1, _mug, 6, 2),
    _Family("bottle", 3, 1, _bottle, 6, 2),
    _Family("can", 2, 1, _can, 4, 2),
    _Family("cup", 2, 1, _cup, 5, 2),
    _Family("bowl", 0, 2, _bowl, 5, 2),
    _Family("dumbbell", 2, 0, _dumbbell, 3, 2),
    _Family("t_handle", 2, 0, _t_handle, 4, 2),
    _Family("hammer", 0, 2, _hammer),
    _Family("l_stack", 2, 1, _l_stack, 4, 2),
    _Family("plate", 0, 0, _plate, 6, 2),
    _Family("book", 0, 0, _book, 6, 2),
    _Family("mallet", 0, 0, _mallet, 8, 2, since=3),
)


@cache
def _build(version: int = LIBRARY_VERSION) -> dict[str, dict[str, ObjectSpec]]:
    out: dict[str, dict[str, ObjectSpec]] = {"train": {}, "val": {}, "test": {}}
    for fam in _FAMILIES:
        if fam.since > version:
            continue
        crc = zlib.crc32(fam.name.encode())
        rng = np.random.default_rng([LIBRARY_SEED, crc])
        index = 0
        for split, count in (("train", fam.n_train), ("test", fam.n_test)):
            for _ in range(count):
                index += 1
                name = f"{fam.name}_{index:02d}"
                out[split][name] = fam.make(rng, name, split)
        rng = np.random.default_rng([LIBRARY_SEED, crc, 1])
        for _ in range(fam.n_extra_train):
            index += 1
            name = f"{fam.name}_{index:02d}"
            out["train"][name] = fam.make(rng, name, "train")
        rng = np.random.default_rng([LIBRARY_SEED, crc, 2])
        for j in range(fam.n_val):
            name = f"{fam.name}_v{j + 1:02d}"
            out["val"][name] = fam.make(rng, name, "train")
    return out


def _check_split(split: str) -> None:
    if split not in SPLITS:
        raise SceneError(f"unknown object split {split!r}; valid splits are {', '.join(SPLITS)}")


def object_library(split: str = "all", version: int = LIBRARY_VERSION) -> dict[str, ObjectSpec]:
    """The built-in objects of ``split`` ('train', 'val', 'test' or 'all') in library
    ``version`` (`LIBRARY_VERSIONS`), keyed and sorted by name."""
    _check_split(split)
    if version not in LIBRARY_VERSIONS:
        raise SceneError(f"unknown object library version {version!r}; known: {LIBRARY_VERSIONS}")
    built = _build(version)
    chosen = {**built["train"], **built["val"], **built["test"]} if split == "all" else built[split]
    return {name: chosen[name] for name in sorted(chosen)}


def list_objects(split: str = "all", version: int = LIBRARY_VERSION) -> list[str]:
    """Sorted names of the built-in objects of ``split`` (in library ``version``)."""
    return list(object_library(split, version))


def get_object(name: str) -> ObjectSpec:
    """The built-in object called ``name`` (e.g. ``'mug_01'``)."""
    lib = object_library("all")
    if name not in lib:
        close = difflib.get_close_matches(str(name), list(lib), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise SceneError(
            f"no built-in object named {name!r}{hint} (`fpte scene --list` or list_objects() gives "
            f"all {len(lib)})"
        )
    return lib[name]


def object_split(name: str) -> str:
    """'train', 'val' or 'test': the split the built-in object ``name`` belongs to."""
    get_object(name)
    return next(split for split, objs in _build().items() if name in objs)
