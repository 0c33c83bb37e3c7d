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

import fpte.scene.objects.procedural as P
from fpte.errors import SceneError
from fpte.scene.objects.object_spec import ObjectSpec

SPLITS: tuple[str, ...] = ("train", "val", "test", "all", "new")
"""Object sets: the three splits, all of them, and ``new``: the train objects of the families
the library's version added (what the models have not been trained on, for a targeted job)."""

LIBRARY_SEED = 20_24
# 2: the v2 data's library (120 train objects); 3: adds the mallets (128 train, 34 val). A
# family's draws do not depend on the others, so every object of version 2 is the same in 3.
# 4: adds 13 families of what the models had not seen (small flat pieces, stones, open and
# hollow containers, tubes, rings, handles, cones, long thin tools, lumps, large boxes and jugs)
# and the v3 train families rescaled over 2-30 cm (1,056 train, 90 val); the test split is v1's.
LIBRARY_VERSION = 4
LIBRARY_VERSIONS: tuple[int, ...] = (2, 3, 4)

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


def _lu(rng: np.random.Generator, lo: float, hi: float) -> float:
    """Log-uniform draw rounded like `_u`: sizes spread evenly over 2-30 cm, not crowded at the top."""
    return round(float(np.exp(rng.uniform(np.log(lo), np.log(hi)))), 4)


# ---- library v4: what the models had not seen (2-30 cm; bulk densities of the real things)


def _domino(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Small flat pieces lying flat: dominoes, erasers, tiles (wood / plastic, 700-1300 kg/m^3)."""
    length = _lu(rng, 0.02, 0.07)
    width = round(length * _u(rng, 0.4, 0.6), 4)
    thick = min(_u(rng, 0.005, 0.012), round(0.8 * width, 4))
    return P.box(name, (length, width, thick), density=_u(rng, 700, 1300), rgba=(0.95, 0.95, 0.9, 1.0))


def _coin(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Coins, tokens, checkers, poker chips (plastic 1200 to brass / nickel 8900 kg/m^3)."""
    d = _lu(rng, 0.02, 0.05)
    return P.coin(name, d, _u(rng, 0.0015, 0.008), density=_u(rng, 1200, 8900))


def _pebble(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Stones and pebbles, 2-12 cm (granite / quartz ~2650 kg/m^3)."""
    a = _lu(rng, 0.01, 0.06)
    b = round(a * _u(rng, 0.6, 1.0), 4)
    c = round(min(a, b) * _u(rng, 0.35, 0.8), 4)
    seed = int(rng.integers(2**31))
    return P.pebble(name, (a, b, c), _u(rng, 0.03, 0.18), seed, density=_u(rng, 2500, 2800))


def _open_box(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Boxes without lids and trays, 5-30 cm (cardboard / plastic walls, 600-1000 kg/m^3)."""
    sx = _lu(rng, 0.05, 0.30)
    sy = round(sx * _u(rng, 0.5, 1.0), 4)
    sz = max(round(sy * _u(rng, 0.25, 0.8), 4), 0.02)
    wall = min(_u(rng, 0.002, 0.006), round(min(sx, sy) / 8, 4), round(sz / 4, 4))
    return P.open_box(name, (sx, sy, sz), wall, density=_u(rng, 600, 1000))


def _tube(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Hollow tubes open at both ends, 4-30 cm long: short ones standing, long ones lying."""
    r = _lu(rng, 0.01, 0.045)
    length = _lu(rng, 0.04, 0.30)
    wall = _u(rng, 0.0015, min(0.006, r / 3))
    return P.tube(name, r, length, wall, upright=length <= 5 * r, density=_u(rng, 700, 1300))


def _ring(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Rings lying flat (bangles, gaskets, tape-roll-like hoops), 3-16 cm across."""
    radius = _lu(rng, 0.012, 0.075)
    thick = _u(rng, 0.004, min(0.025, 0.6 * radius))
    return P.ring(name, radius, thick, density=_u(rng, 900, 2500))


def _handle(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Handles arched over a base (baskets, toolboxes, carry weights), 6-25 cm long."""
    bx = _lu(rng, 0.06, 0.25)
    by = round(bx * _u(rng, 0.3, 0.6), 4)
    r = min(_u(rng, 0.004, 0.01), round(min(bx, by) / 4.5, 4))
    arch = max(_u(rng, 0.04, 0.12), round(5 * r, 4))
    return P.carry_handle(name, (bx, by, _u(rng, 0.015, 0.05)), r, arch, density=_u(rng, 400, 900))


def _cone(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Upright cones and frustums, 3-30 cm tall (foam 200 to solid plastic 1200 kg/m^3)."""
    rb = _lu(rng, 0.012, 0.075)
    h = min(round(rb * _u(rng, 1.2, 4.0), 4), 0.30)
    rt = round(rb * _u(rng, 0.1, 0.5), 4) if rng.random() < 0.5 else 0.0
    return P.cone(name, rb, rt, h, density=_u(rng, 200, 1200))


def _screwdriver(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Long thin round tools (screwdrivers, brushes, pens with a grip), 8-30 cm."""
    total = _lu(rng, 0.08, 0.30)
    hl = round(total * _u(rng, 0.35, 0.5), 4)
    hr = round(min(max(_u(rng, 0.008, 0.018) * (total / 0.2) ** 0.5, 0.006), 0.02), 4)
    hr = min(hr, round(hl / 2.5, 4))
    sr = min(_u(rng, 0.0015, 0.004), round(hr / 2, 4))
    return P.screwdriver(name, hr, hl, sr, round(total - hl, 4), density=_u(rng, 900, 1300))


def _spatula(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Long flat tools lying on the table (spatulas, rulers, paddles), 12-30 cm."""
    total = _lu(rng, 0.12, 0.29)
    bl = round(total * _u(rng, 0.3, 0.5), 4)
    blade = (bl, _u(rng, 0.02, 0.07), _u(rng, 0.0015, 0.004))
    handle = (round(total - bl, 4), _u(rng, 0.012, 0.025), _u(rng, 0.006, 0.02))
    return P.spatula(name, blade, handle, density=_u(rng, 600, 1200))


def _blob(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Irregular multi-part lumps (potatoes, toys, clay), 3-16 cm."""
    size = _lu(rng, 0.03, 0.16)
    n_ground, n_top = int(rng.integers(3, 6)), int(rng.integers(0, 3))
    return P.blob(name, size, n_ground, n_top, int(rng.integers(2**31)), density=_u(rng, 300, 1200))


def _large_box(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Large boxes, 15-30 cm: empty cartons and foam blocks (bulk density 20-60 kg/m^3)."""
    size = (_u(rng, 0.15, 0.30), _u(rng, 0.10, 0.30), _u(rng, 0.06, 0.30))
    return P.box(name, size, density=_u(rng, 20, 60), rgba=(0.7, 0.55, 0.35, 1.0))


def _jug(rng: np.random.Generator, name: str, split: str) -> ObjectSpec:
    """Large jugs with a handle, 15-30 cm tall (empty plastic, bulk 80-250 kg/m^3)."""
    return P.jug(
        name,
        _u(rng, 0.05, 0.09),
        _u(rng, 0.15, 0.30),
        neck_radius_frac=_u(rng, 0.2, 0.45),
        density=_u(rng, 80, 250),
    )


RESCALED_SIZE_RANGE = (0.02, 0.30)  # metres, the largest extent of a rescaled object (log-uniform)


def _rescaled(fam: _Family, rng: np.random.Generator, name: str) -> ObjectSpec:
    """An object of a v2/v3 family drawn from its train ranges and scaled to a largest extent
    drawn log-uniform over `RESCALED_SIZE_RANGE`. Over 10 cm an object gets the bulk density of
    a hollow thing of that size, density x (0.1 m / size)^1.5 (a 30 cm box weighs what a carton
    weighs, not a block of wood; a 30 cm cup keeps walls of a few mm, not 1.5 cm)."""
    from dataclasses import replace as _replace

    obj = fam.make(rng, name, "train")
    target = _lu(rng, *RESCALED_SIZE_RANGE)
    out = obj.scaled(target / float(max(obj.extents())))
    if target > 0.1:
        out = _replace(out, density=out.density * (0.1 / target) ** 1.5)
    return out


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
    _Family("domino", 0, 0, _domino, 40, 3, since=4),
    _Family("coin", 0, 0, _coin, 40, 3, since=4),
    _Family("pebble", 0, 0, _pebble, 40, 3, since=4),
    _Family("open_box", 0, 0, _open_box, 40, 3, since=4),
    _Family("tube", 0, 0, _tube, 40, 3, since=4),
    _Family("ring", 0, 0, _ring, 40, 3, since=4),
    _Family("handle", 0, 0, _handle, 40, 3, since=4),
    _Family("cone", 0, 0, _cone, 40, 3, since=4),
    _Family("screwdriver", 0, 0, _screwdriver, 40, 3, since=4),
    _Family("spatula", 0, 0, _spatula, 40, 3, since=4),
    _Family("blob", 0, 0, _blob, 40, 3, since=4),
    _Family("large_box", 0, 0, _large_box, 40, 3, since=4),
    _Family("jug", 0, 0, _jug, 40, 3, since=4),
)

# library v4: the v2/v3 train families (not the test-only hammer) rescaled over 2-30 cm, from
# a fourth (train) and fifth (val) stream of each family; names continue at _101 and _v11
N_RESCALED_TRAIN = 24
N_RESCALED_VAL = 1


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
        if version < 4 or fam.since >= 4 or fam.n_extra_train + fam.n_train == 0:
            continue
        for stream, split, count, first, fmt in (
            (3, "train", N_RESCALED_TRAIN, 101, "{}_{:03d}"),
            (4, "val", N_RESCALED_VAL, 11, "{}_v{:02d}"),
        ):
            rng = np.random.default_rng([LIBRARY_SEED, crc, stream])
            for j in range(count):
                name = fmt.format(fam.name, first + j)
                out[split][name] = _rescaled(fam, rng, name)
    return out


def _check_split(split: str) -> None:
    if split not in SPLITS:
        raise SceneError(f"unknown object split {split!r}; valid splits are {', '.join(SPLITS)}")


def object_library(split: str = "all", version: int = LIBRARY_VERSION) -> dict[str, ObjectSpec]:
    """The built-in objects of ``split`` ('train', 'val', 'test', 'all' or 'new', see `SPLITS`)
    in library ``version`` (`LIBRARY_VERSIONS`), keyed and sorted by name."""
    _check_split(split)
    if version not in LIBRARY_VERSIONS:
        raise SceneError(f"unknown object library version {version!r}; known: {LIBRARY_VERSIONS}")
    built = _build(version)
    if split == "new":
        added = {f.name for f in _FAMILIES if f.since == version}
        chosen = {n: o for n, o in built["train"].items() if n.rsplit("_", 1)[0] in added}
    else:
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
