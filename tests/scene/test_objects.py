"""Object library: value semantics, geometry queries against sampled surfaces, MuJoCo physics."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from object_rest_helpers import settle_objects

from fpte.data.dataset import object_family
from fpte.errors import ConfigError, FpteError, MeshError, SceneError
from fpte.scene.objects import (
    ObjectPart,
    ObjectSpec,
    get_object,
    list_objects,
    object_library,
    object_split,
)
from fpte.scene.objects import library as library_module
from fpte.scene.objects import procedural as P
from fpte.scene.objects.object_spec import quat_wxyz_to_matrix


def _random_quat(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def _unit_dirs(rng: np.random.Generator, n: int) -> np.ndarray:
    d = rng.normal(size=(n, 3))
    return np.concatenate([np.eye(3), -np.eye(3), d / np.linalg.norm(d, axis=1, keepdims=True)])


def _sphere_grid(n_lat: int = 180, n_lon: int = 360) -> np.ndarray:
    lat = np.linspace(-math.pi / 2, math.pi / 2, n_lat)
    lon = np.linspace(0, 2 * math.pi, n_lon, endpoint=False)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    return np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], -1).reshape(-1, 3)


def _surface_samples(part: ObjectPart) -> np.ndarray:
    """Dense points on the part's surface in the body frame, built from the shape's definition."""
    s = np.asarray(part.size)
    u = _sphere_grid()
    ang = np.linspace(0, 2 * math.pi, 1440, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], -1)
    if part.kind == "box":
        local = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * s
    elif part.kind == "sphere":
        local = u * s[0]
    elif part.kind == "ellipsoid":
        local = u * s
    elif part.kind == "cylinder":
        local = np.concatenate([ring * s[0] + [0, 0, z] for z in (-s[1], s[1])])
    elif part.kind == "capsule":
        local = np.concatenate([u * s[0] + [0, 0, z] for z in (-s[1], s[1])])
    else:
        assert part.vertices is not None
        local = part.vertices
    return local @ quat_wxyz_to_matrix(part.quat_wxyz).T + np.asarray(part.pos)


def _random_parts(rng: np.random.Generator) -> list[ObjectPart]:
    out = []
    for _ in range(3):
        q, p = _random_quat(rng), rng.uniform(-0.05, 0.05, 3)
        out += [
            ObjectPart.box(rng.uniform(0.005, 0.04, 3), p, q),
            ObjectPart.sphere(float(rng.uniform(0.005, 0.04)), p),
            ObjectPart.ellipsoid(rng.uniform(0.005, 0.04, 3), p, q),
            ObjectPart.cylinder(float(rng.uniform(0.005, 0.04)), float(rng.uniform(0.005, 0.04)), p, q),
            ObjectPart.capsule(float(rng.uniform(0.005, 0.04)), float(rng.uniform(0.005, 0.04)), p, q),
            ObjectPart.convex_mesh(rng.normal(size=(40, 3)) * 0.02, p, q),
        ]
    return out


# ----------------------------------------------------------------------------- geometry


def test_part_support_matches_sampled_surface() -> None:
    rng = np.random.default_rng(0)
    dirs = _unit_dirs(rng, 64)
    for part in _random_parts(rng):
        sampled = (_surface_samples(part) @ dirs.T).max(axis=0)
        got = part.support(dirs)
        # an upper bound of every surface point, and tight up to the sampling resolution
        assert np.all(got >= sampled - 1e-12), part.kind
        assert np.all(got <= sampled + 2e-4 * max(part.size or (0.05,))), part.kind


def test_object_aabb_resting_height_and_footprint_against_samples() -> None:
    rng = np.random.default_rng(1)
    parts = tuple(_random_parts(rng))
    obj = ObjectSpec("mixed", parts)
    pts = np.concatenate([_surface_samples(p) for p in parts])
    lo, hi = obj.aabb_local()
    np.testing.assert_allclose(lo, pts.min(axis=0), atol=1e-5)
    np.testing.assert_allclose(hi, pts.max(axis=0), atol=1e-5)
    assert obj.resting_height() == pytest.approx(-pts[:, 2].min(), abs=1e-5)
    radius = np.linalg.norm(pts[:, :2], axis=1).max()
    assert radius - 1e-9 <= obj.footprint_radius() <= radius * 1.001


def test_part_volumes_match_mujoco() -> None:
    rng = np.random.default_rng(2)
    for part in _random_parts(rng):
        obj = ObjectSpec("p", (part,), density=1000.0)
        spec = mujoco.MjSpec()
        obj.add_to_spec(spec, "p", (0.0, 0.0, 0.0))
        model = spec.compile()
        assert model.body_mass[1] == pytest.approx(1000.0 * part.volume(), rel=1e-4), part.kind


def test_explicit_mass_sets_compiled_mass() -> None:
    obj = P.mug("m", 0.04, 0.1, 0.005)
    heavy = ObjectSpec("m2", obj.parts, explicit_mass=0.321)
    spec = mujoco.MjSpec()
    heavy.add_to_spec(spec, "m2", (0, 0, 0))
    assert spec.compile().body_mass[1] == pytest.approx(0.321, rel=1e-5)
    assert heavy.mass() == pytest.approx(0.321)


def test_scaled_scales_extents_and_mass() -> None:
    obj = get_object("mug_01")
    big = obj.scaled(1.5)
    np.testing.assert_allclose(big.extents(), 1.5 * obj.extents(), rtol=1e-9)
    assert big.mass() == pytest.approx(obj.mass() * 1.5**3, rel=1e-9)
    assert big.resting_height() == pytest.approx(1.5 * obj.resting_height())
    explicit = ObjectSpec("e", obj.parts, explicit_mass=0.2).scaled(2.0, name="e2")
    assert explicit.mass() == pytest.approx(1.6) and explicit.name == "e2"
    with pytest.raises(ConfigError):
        obj.scaled(0.0)


def test_builders_put_origin_at_bbox_centre_and_are_hashable() -> None:
    for obj in object_library("all").values():
        lo, hi = obj.aabb_local()
        np.testing.assert_allclose(lo + hi, 0.0, atol=1e-9, err_msg=obj.name)
    a, b = P.superquadric("s", e1=0.4, e2=0.8), P.superquadric("s", e1=0.4, e2=0.8)
    assert a == b and hash(a.parts) == hash(b.parts)
    assert a != P.superquadric("s", e1=0.4, e2=0.9)


def test_superquadric_is_convex_and_inside_its_radii() -> None:
    radii = np.array([0.03, 0.035, 0.05])
    obj = P.superquadric("sq", radii, e1=0.3, e2=0.6)
    (part,) = obj.parts
    assert part.vertices is not None and part.faces is not None
    v = part.vertices_local()
    assert np.all(np.abs(v) <= radii + 1e-9)
    # convex: every vertex lies behind every face plane
    tri = v[part.faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    offsets = np.einsum("fk,fk->f", n, tri[:, 0])
    assert np.all(v @ n.T <= offsets + 1e-12)
    # a boxy superquadric fills far more of its bounding box than an ellipsoid (pi/6)
    assert part.volume() / np.prod(2 * radii) > 0.75


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "make",
    [
        lambda: ObjectPart("cone", (0.1,)),  # type: ignore[arg-type]
        lambda: ObjectPart("box", (0.1, 0.1)),
        lambda: ObjectPart("sphere", (-0.1,)),
        lambda: ObjectPart("box", (0.1, 0.1, 0.1), quat_wxyz=(2.0, 0.0, 0.0, 0.0)),
        lambda: ObjectPart("mesh"),
        lambda: ObjectSpec("1bad", (ObjectPart.sphere(0.02),)),
        lambda: ObjectSpec("ok", ()),
        lambda: ObjectSpec("ok", (ObjectPart.sphere(0.02),), density=-1.0),
        lambda: ObjectSpec("ok", (ObjectPart.sphere(0.02),), condim=5),
        lambda: P.ellipsoid("tall_egg", (0.03, 0.03, 0.06)),
        lambda: P.superquadric("concave", e1=2.5, e2=0.5),
        lambda: P.mug("thick", radius=0.03, wall=0.02),
        lambda: P.box("neg", (0.05, -0.05, 0.1)),
    ],
)
def test_bad_parameters_raise_config_error(make: object) -> None:
    with pytest.raises(ConfigError):
        make()  # type: ignore[operator]


def test_flat_points_are_not_a_convex_mesh() -> None:
    flat = np.c_[np.random.default_rng(0).uniform(size=(20, 2)), np.zeros(20)]
    with pytest.raises(MeshError):
        ObjectPart.convex_mesh(flat)


# ----------------------------------------------------------------------------- library


def test_library_size_splits_and_names() -> None:
    # library v3's shapes (v4's are checked in test_library_v4.py)
    train, val, test, every = (object_library(s, 3) for s in ("train", "val", "test", "all"))
    assert len(train) >= 100 and len(val) >= 16 and len(test) >= 10
    assert not set(train) & set(test) and not set(val) & set(test) and not set(train) & set(val)
    assert set(every) == set(train) | set(val) | set(test)
    assert list_objects("all", 3) == sorted(every)
    assert all(key == obj.name for key, obj in every.items())
    fam = object_family
    families, train_families = {fam(n) for n in every}, {fam(n) for n in train}
    assert len(train_families) >= 15
    assert {fam(n) for n in val} <= train_families  # val: new instances of the train families
    assert families - train_families, "the test split should hold unseen shape families"
    kinds = {p.kind for obj in every.values() for p in obj.parts}
    assert kinds == {"box", "cylinder", "sphere", "ellipsoid", "capsule", "mesh"}
    assert object_split("mug_01") == "train" and object_split("bowl_01") == "test"
    assert object_split("mug_v01") == "val"
    # thin and flat objects are in train
    thin = [o for n, o in train.items() if fam(n) in ("plate", "book")]
    assert len(thin) >= 10 and all(min(o.extents()) <= 0.035 for o in thin)


def test_library_is_deterministic() -> None:
    first = object_library("all")
    library_module._build.cache_clear()
    second = object_library("all")
    assert first == second
    assert all(first[n] is not second[n] for n in first)  # really rebuilt


def test_unknown_split_and_name_raise_scene_error() -> None:
    with pytest.raises(SceneError, match="train, val, test, all"):
        object_library("validation")
    with pytest.raises(SceneError, match="mug_01"):
        get_object("mug_1")
    assert issubclass(SceneError, FpteError)


def test_every_object_compiles_with_its_mass_and_graspable_size() -> None:
    spec = mujoco.MjSpec()
    lib = object_library("all", 3)  # v4's sizes and masses: test_library_v4.py
    for k, obj in enumerate(lib.values()):
        obj.add_to_spec(spec, obj.name, (k * 0.5, 0.0, 1.0))
    model = spec.compile()
    for obj in lib.values():
        mass = model.body_mass[model.body(obj.name).id]
        assert mass == pytest.approx(obj.mass(), rel=1e-4), obj.name
        assert 0.03 <= mass <= 1.0, (obj.name, mass)
        ext = obj.extents()
        assert max(ext) <= 0.25, (obj.name, ext)
        if object_family(obj.name) in ("plate", "book"):  # thin on purpose, not thinner than 8 mm
            assert min(ext) >= 0.008 and sorted(ext)[1] >= 0.06, (obj.name, ext)
            continue
        assert 0.03 <= ext[2] <= 0.22, (obj.name, ext)  # height
        assert 0.035 <= min(ext[:2]) <= 0.11, (obj.name, ext)  # fits in the hand


def test_add_to_spec_names_groups_and_collision_flags() -> None:
    obj = get_object("mug_02")
    spec = mujoco.MjSpec()
    obj.add_to_spec(spec, "target", (0.1, 0.2, 0.9), (math.cos(0.2), 0.0, 0.0, math.sin(0.2)))
    get_object("superquadric_01").add_to_spec(spec, "other", (1, 0, 1), free=False)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert model.joint("target_joint").type == mujoco.mjtJoint.mjJNT_FREE
    assert model.nq == 7  # 'other' has no joint
    body = model.body("target").id
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]
    assert [model.geom(g).name for g in geoms] == [f"target_g{i}" for i in range(len(obj.parts))]
    assert np.all(model.geom_group[geoms] == 0)
    assert np.all(model.geom_contype[geoms] == 1) and np.all(model.geom_conaffinity[geoms] == 1)
    np.testing.assert_allclose(data.xpos[body], (0.1, 0.2, 0.9))
    np.testing.assert_allclose(data.xquat[body], (math.cos(0.2), 0.0, 0.0, math.sin(0.2)))
    assert model.nmesh == 1 and model.mesh(0).name == "other_m0"
    with pytest.raises(SceneError, match="already"):
        obj.add_to_spec(spec, "target", (0, 0, 1))


# ----------------------------------------------------------------------------- physics


def settle_on_table(
    objects: list[ObjectSpec], seconds: float = 2.0, spacing: float = 0.3, lift: float = 0.001
) -> dict[str, tuple[float, float, float]]:
    """`settle_objects` on a table of friction 1.0; no simulation may diverge."""
    out = settle_objects(objects, seconds=seconds, spacing=spacing, lift=lift, table_friction=1.0)
    assert all(np.isfinite(v).all() for v in out.values()), "a settle simulation diverged"
    return out


def test_every_library_object_rests_on_the_table() -> None:
    result = settle_on_table(list(object_library("all", 3).values()))  # v4's: test_library_v4.py
    for name, (drift, dz, tilt) in result.items():
        assert drift < 0.01, (name, drift)
        # resting_height is right: the object neither sinks nor hovers (soft contacts ~0.5 mm)
        assert abs(dz) < 0.0015, (name, dz)
        assert tilt < math.radians(3.0), (name, math.degrees(tilt))


def test_drift_measure_detects_a_fall() -> None:
    # The check above must be able to fail: the same object released 2 cm too high drifts.
    (drift, dz, _tilt) = settle_on_table([get_object("box_01")], lift=0.021)["box_01"]
    assert drift > 0.015 and abs(dz) < 0.0015


def test_library_versions_differ_only_by_the_families_they_add() -> None:
    from fpte.errors import SceneError
    from fpte.scene.objects.library import object_library

    v2, v3 = object_library("all", 2), object_library("all", 3)
    assert set(v2) < set(v3)
    assert {n.rsplit("_", 1)[0] for n in set(v3) - set(v2)} == {"mallet"}
    assert all(v2[n] == v3[n] for n in v2)  # every older object unchanged
    assert len(object_library("train", 2)) == 120 and len(object_library("train", 3)) == 128
    assert not any(n.startswith("mallet") for n in object_library("test", 3))
    with pytest.raises(SceneError, match="library version"):
        object_library("train", 1)
