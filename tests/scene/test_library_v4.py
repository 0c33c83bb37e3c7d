"""Library v4: over a thousand training objects of 2-30 cm, new kinds in train and val, the
test split untouched, every family's objects valid MuJoCo bodies that rest on the table."""

from __future__ import annotations

import math
import re

import mujoco
import numpy as np
import pytest
from object_rest_helpers import settle_objects

from fpte.errors import ConfigError
from fpte.scene.objects import ObjectSpec, object_library
from fpte.scene.objects import procedural as P

NEW_FAMILIES = {
    "domino", "coin", "pebble", "open_box", "tube", "ring", "handle", "cone",
    "screwdriver", "spatula", "blob", "large_box", "jug",
}  # fmt: skip


def _family(name: str) -> str:
    return re.sub(r"_v?\d+$", "", name)


@pytest.fixture(scope="module")
def new_objects() -> dict[str, ObjectSpec]:
    """The objects v4 adds (train and val)."""
    old = set(object_library("all", 3))
    return {n: o for n, o in object_library("all", 4).items() if n not in old}


def test_splits_counts_and_the_untouched_test_set() -> None:
    train, val, test = (object_library(s, 4) for s in ("train", "val", "test"))
    assert len(set(train.values())) == len(train) >= 1000  # distinct shapes, not only names
    assert not set(train) & set(val) and not set(train) & set(test) and not set(val) & set(test)
    assert test == object_library("test", 3) == object_library("test", 2)
    v3 = object_library("all", 3)
    every = object_library("all", 4)
    assert all(every[n] == v3[n] for n in v3)  # every older object unchanged
    fam_train, fam_val = {_family(n) for n in train}, {_family(n) for n in val}
    assert NEW_FAMILIES <= fam_train and NEW_FAMILIES <= fam_val
    assert {_family(n) for n in test} - fam_train == {"hammer"}  # still unseen in train
    # no val or test shape is a train shape
    assert not set(train.values()) & (set(val.values()) | set(test.values()))
    # the "new" set: the train objects of the families this version added
    new = object_library("new", 4)
    assert {_family(n) for n in new} == NEW_FAMILIES and set(new) <= set(train) and len(new) == 520
    assert {_family(n) for n in object_library("new", 3)} == {"mallet"}


def test_sizes_span_2_to_30_cm_and_masses_come_from_densities(new_objects: dict[str, ObjectSpec]) -> None:
    size = np.array([float(max(o.extents())) for o in new_objects.values()])
    assert size.min() >= 0.0199 and size.max() <= 0.3001
    hist = np.histogram(size, bins=[0.02, 0.05, 0.10, 0.15, 0.20, 0.3001])[0]
    assert hist.min() >= 80, hist  # every size bucket well filled
    for o in new_objects.values():
        assert o.explicit_mass is None
        assert o.mass() == pytest.approx(o.density * o.volume())
        assert 1e-4 <= o.mass() <= 1.5, (o.name, o.mass())
        assert 15.0 <= o.density <= 9000.0, (o.name, o.density)
    # stones are dense, big cartons are light but not paper
    fam = {n: _family(n) for n in new_objects}
    assert min(o.density for n, o in new_objects.items() if fam[n] == "pebble") > 2000
    assert max(o.density for n, o in new_objects.items() if fam[n] == "large_box") < 100
    assert min(o.mass() for n, o in new_objects.items() if fam[n] == "large_box") > 0.05


def test_a_sample_of_every_family_compiles_and_rests_on_the_table(new_objects: dict[str, ObjectSpec]) -> None:
    """Two objects of each family (its smallest and largest) plus the val ones of the new
    kinds: valid MuJoCo bodies of the right mass, at rest after 1.5 s where they were put."""
    by_fam: dict[str, list[ObjectSpec]] = {}
    for o in new_objects.values():
        by_fam.setdefault(_family(o.name), []).append(o)
    sample = []
    for objs in by_fam.values():
        objs.sort(key=lambda o: float(max(o.extents())))
        sample += [objs[0], objs[-1]]
    spec = mujoco.MjSpec()
    for k, o in enumerate(sample):
        o.add_to_spec(spec, o.name, (k * 0.5, 0.0, 1.0))
    model = spec.compile()
    for o in sample:
        assert model.body_mass[model.body(o.name).id] == pytest.approx(o.mass(), rel=1e-4), o.name
    result = settle_objects(sample)
    for name, (drift, dz, tilt) in result.items():
        assert drift < 0.005, (name, drift)
        assert abs(dz) < 0.0015, (name, dz)
        assert tilt < math.radians(3.0), (name, math.degrees(tilt))


def test_the_rest_check_can_fail() -> None:
    """A long thin tube stood on its end and a cone on its tip, each leaning 8 degrees, fall."""
    tall = _leaning(P.tube("tall", 0.01, 0.25, 0.002, upright=True))
    cone = P.cone("c", 0.04, 0.0, 0.08)
    tip = _leaning(ObjectSpec("tip", tuple(_flip(p) for p in cone.parts), density=600.0).recentered())
    res = settle_objects([tall, tip], seconds=1.5)
    assert res["tall"][2] > math.radians(20.0) and res["tip"][2] > math.radians(20.0)


def _flip(part: object) -> object:
    from fpte.scene.objects import ObjectPart

    assert isinstance(part, ObjectPart) and part.vertices is not None
    return ObjectPart.convex_mesh(part.vertices_local() * np.array([1.0, 1.0, -1.0]))


def _leaning(obj: ObjectSpec) -> ObjectSpec:
    """``obj`` turned 8 degrees about x (its parts, so the identity pose leans)."""
    from dataclasses import replace

    from fpte.robot.rotations import quat_from_axis_angle, quat_mul, quat_wxyz_to_matrix

    q = quat_from_axis_angle((1, 0, 0), math.radians(8.0))
    R = quat_wxyz_to_matrix(np.asarray(q))
    parts = tuple(
        replace(p, pos=tuple(R @ np.asarray(p.pos)), quat_wxyz=quat_mul(q, p.quat_wxyz)) for p in obj.parts
    )
    return replace(obj, parts=parts).recentered()


@pytest.mark.slow
def test_every_new_object_rests_on_the_table(new_objects: dict[str, ObjectSpec]) -> None:
    result = settle_objects(list(new_objects.values()))
    bad = {
        n: r
        for n, r in result.items()
        if not (r[0] < 0.005 and abs(r[1]) < 0.0015 and r[2] < math.radians(3.0))
    }
    assert not bad, bad


@pytest.mark.parametrize(
    "make",
    [
        lambda: P.coin("c", 0.02, 0.011),
        lambda: P.pebble("p", (0.02, 0.02, 0.03)),
        lambda: P.open_box("b", (0.05, 0.05, 0.05), wall=0.02),
        lambda: P.tube("t", 0.01, 0.1, wall=0.006),
        lambda: P.ring("r", 0.01, 0.012),
        lambda: P.carry_handle("h", (0.05, 0.03, 0.02), bar_radius=0.01),
        lambda: P.cone("k", 0.03, 0.04, 0.1),
        lambda: P.screwdriver("s", 0.01, 0.08, shaft_radius=0.012),
        lambda: P.blob("b", 0.05, n_ground=2),
        lambda: P.jug("j", neck_radius_frac=0.9),
    ],
)
def test_bad_parameters_of_the_new_builders_raise(make: object) -> None:
    with pytest.raises(ConfigError):
        make()  # type: ignore[operator]
