"""Mesh import: convex decomposition, mass from the true volume, rescaling, errors, physics."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from fpte.errors import ConfigError, MeshError
from fpte.scene.objects import ObjectSpec, load_mesh_directory, load_mesh_object, open_mesh_directory
from fpte.scene.objects import mesh_decompose as MD
from fpte.scene.objects import mesh_import as MI

TABLE_TOP = 0.7
DENSITY = 600.0


@pytest.fixture(scope="module", autouse=True)
def _private_cache(tmp_path_factory: pytest.TempPathFactory):
    """Decompositions go to a fresh cache folder, not the user's."""
    mp = pytest.MonkeyPatch()
    mp.setenv(MI.CACHE_ENV, str(tmp_path_factory.mktemp("fpte-cache")))
    yield
    mp.undo()


def l_prism(a: float = 0.08, b: float = 0.08, t: float = 0.03, depth: float = 0.04):
    """A watertight L-shaped prism: an L in the x-z plane (a long foot, b tall) extruded along y."""
    poly = np.array([[0, 0], [a, 0], [a, t], [t, t], [t, b], [0, b]], dtype=float)
    n = len(poly)
    front = np.c_[poly[:, 0], np.zeros(n), poly[:, 1]]
    vertices = np.concatenate([front, front + [0.0, depth, 0.0]])
    faces = []
    for i, j, k in ((0, 1, 2), (0, 2, 3), (0, 3, 4), (0, 4, 5)):
        faces += [(i, j, k), (n + i, n + k, n + j)]
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, n + i, j), (j, n + i, n + j)]
    mesh = trimesh.Trimesh(vertices, np.array(faces))
    if mesh.volume < 0:
        mesh.invert()
    assert mesh.is_watertight
    return mesh


@pytest.fixture(scope="module")
def mesh_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("meshes")
    ell = l_prism()
    ell.export(d / "ell.obj")
    ell.export(d / "ell.stl")
    torus = trimesh.creation.torus(
        major_radius=0.03, minor_radius=0.012, major_sections=24, minor_sections=12
    )
    torus.export(d / "torus.ply")
    trimesh.creation.box((0.05, 0.06, 0.07)).export(d / "block.obj")
    return d


@pytest.fixture(scope="module")
def ell_coacd(mesh_dir: Path) -> ObjectSpec:
    return load_mesh_object(mesh_dir / "ell.obj", density=DENSITY, convex_decomposition="coacd")


@pytest.fixture(scope="module")
def torus_auto(mesh_dir: Path) -> ObjectSpec:
    return load_mesh_object(mesh_dir / "torus.ply", density=DENSITY)


def _compiled_mass(obj: ObjectSpec) -> float:
    spec = mujoco.MjSpec()
    obj.add_to_spec(spec, obj.name, (0.0, 0.0, 1.0))
    model = spec.compile()
    return float(model.body_mass[model.body(obj.name).id])


def test_nonconvex_mesh_is_split_and_mass_uses_true_volume(mesh_dir: Path, ell_coacd: ObjectSpec) -> None:
    true_volume = l_prism().volume
    assert len(ell_coacd.parts) > 1 and all(p.kind == "mesh" for p in ell_coacd.parts)
    assert ell_coacd.name == "ell"
    assert ell_coacd.mass() == pytest.approx(DENSITY * true_volume, rel=0.01)
    assert _compiled_mass(ell_coacd) == pytest.approx(DENSITY * true_volume, rel=0.01)
    # the pieces cover the L but not its concave corner: much less than the hull's volume
    hull_volume = l_prism().convex_hull.volume
    assert sum(p.volume() for p in ell_coacd.parts) < 0.8 * hull_volume
    np.testing.assert_allclose(ell_coacd.extents(), (0.08, 0.04, 0.08), atol=1e-3)
    lo, hi = ell_coacd.aabb_local()
    np.testing.assert_allclose(lo + hi, 0.0, atol=1e-3)  # centred on its bounding box


def test_auto_mode_picks_hull_for_convex_and_coacd_for_nonconvex(
    mesh_dir: Path, torus_auto: ObjectSpec
) -> None:
    block = load_mesh_object(mesh_dir / "block.obj", density=DENSITY)
    assert len(block.parts) == 1
    assert block.mass() == pytest.approx(DENSITY * 0.05 * 0.06 * 0.07, rel=1e-6)
    assert len(torus_auto.parts) > 1
    torus = trimesh.load_mesh(mesh_dir / "torus.ply")
    assert isinstance(torus, trimesh.Trimesh)
    assert torus_auto.mass() == pytest.approx(DENSITY * torus.volume, rel=0.01)


def test_hull_and_none_modes_keep_one_part_and_true_mass(mesh_dir: Path) -> None:
    true_volume = l_prism().volume
    for mode in ("hull", "none"):
        obj = load_mesh_object(mesh_dir / "ell.stl", density=DENSITY, convex_decomposition=mode)
        assert len(obj.parts) == 1, mode
        assert _compiled_mass(obj) == pytest.approx(DENSITY * true_volume, rel=0.01), mode


def test_rescale_sets_largest_extent(mesh_dir: Path) -> None:
    for target in (0.05, 0.12):
        obj = load_mesh_object(mesh_dir / "ell.obj", target_size=target, convex_decomposition="hull")
        assert float(np.max(obj.extents())) == pytest.approx(target, abs=1e-6)
        scale = target / 0.08
        assert obj.mass() == pytest.approx(500.0 * l_prism().volume * scale**3, rel=1e-6)


def test_a_mesh_with_holes_is_closed_and_keeps_its_concavity(tmp_path: Path) -> None:
    """Holes, small (one quad of a box) or large (the L prism with a whole end face gone and its
    faces cut), are closed before loading, with a warning: the volume is the closed solid's, and
    the L keeps its notch (several coacd pieces, not one hull)."""
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    trimesh.Trimesh(box.vertices, box.faces[:-2]).export(tmp_path / "open.stl")  # one side missing
    with pytest.warns(UserWarning, match="filled the small holes of 1 of its 1 components"):
        obj = load_mesh_object(tmp_path / "open.stl", convex_decomposition="coacd")
    assert obj.mass() == pytest.approx(500.0 * 0.05**3, rel=1e-6)

    ell = l_prism()
    ell = ell.subdivide().subdivide()  # the end faces are now many small triangles
    end = np.abs(ell.triangles_center[:, 1] - ell.bounds[1, 1]) < 1e-9  # the whole y = max face
    assert end.sum() > 4
    open_ell = trimesh.Trimesh(ell.vertices, ell.faces[~end], process=False)
    open_ell.remove_unreferenced_vertices()
    assert not open_ell.is_watertight
    open_ell.export(tmp_path / "open_ell.stl")
    with pytest.warns(UserWarning, match="closed it by a winding-number remesh"):
        obj = load_mesh_object(tmp_path / "open_ell.stl", density=DENSITY)
    assert obj.mass() == pytest.approx(DENSITY * l_prism().volume, rel=0.05)
    assert obj.mass() < 0.9 * DENSITY * l_prism().convex_hull.volume
    assert len(obj.parts) >= 2  # 'auto' decomposed it: the notch is kept


def test_load_mesh_directory_names_objects_after_files(mesh_dir: Path) -> None:
    objs = load_mesh_directory(mesh_dir, convex_decomposition="hull", density=DENSITY)
    assert sorted(objs) == ["block", "ell_obj", "ell_stl", "torus"]
    assert all(obj.name == key for key, obj in objs.items())
    with pytest.raises(ConfigError):
        load_mesh_directory(mesh_dir, name="x")


def test_imported_meshes_rest_on_the_table(ell_coacd: ObjectSpec, torus_auto: ObjectSpec) -> None:
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.worldbody.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.6, 0.3, 0.02],
        pos=[0.0, 0.0, TABLE_TOP - 0.02],
        friction=[1.0, 0.005, 0.0001],
    )
    starts = {}
    for x, obj in ((-0.25, ell_coacd), (0.25, torus_auto)):
        starts[obj.name] = np.array([x, 0.0, TABLE_TOP + obj.resting_height() + 0.001])
        obj.add_to_spec(spec, obj.name, starts[obj.name])
    model = spec.compile()
    data = mujoco.MjData(model)
    for _ in range(1000):
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos))
    for name, start in starts.items():
        pos = data.xpos[model.body(name).id]
        assert np.linalg.norm(pos - start) < 0.01, name
        assert abs(pos[2] - (start[2] - 0.001)) < 0.0015, name
        tilt = 2.0 * math.acos(min(1.0, abs(float(data.xquat[model.body(name).id][0]))))
        assert tilt < math.radians(3.0), name


# ----------------------------------------------------------------------------- errors


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(MeshError, match=r"nope\.obj.*does not exist"):
        load_mesh_object(tmp_path / "nope.obj")
    with pytest.raises(MeshError, match="not a directory"):
        load_mesh_directory(tmp_path / "nowhere")


def test_unsupported_extension(tmp_path: Path) -> None:
    path = tmp_path / "model.fbx"
    path.write_text("v 0 0 0\n")
    with pytest.raises(MeshError, match=r"model\.fbx.*\.obj, \.stl, \.ply"):
        load_mesh_object(path)


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply"])
def test_garbage_content(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"junk{suffix}"
    path.write_bytes(b"this is not a mesh\n\x00\x01\x02 garbage garbage garbage garbage\n" * 4)
    with pytest.raises(MeshError, match=rf"junk\{suffix}"):
        load_mesh_object(path)


@pytest.mark.parametrize("suffix", [".obj", ".stl"])
def test_empty_file(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    with pytest.raises(MeshError, match="empty"):
        load_mesh_object(path)


def test_degenerate_flat_mesh(tmp_path: Path) -> None:
    path = tmp_path / "flat.obj"
    path.write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0.1 0.1 0\nf 1 2 3\nf 2 4 3\n")
    with pytest.raises(MeshError, match=r"flat\.obj.*degenerate"):
        load_mesh_object(path)


def test_empty_directory_and_bad_options(tmp_path: Path, mesh_dir: Path) -> None:
    with pytest.raises(MeshError, match="holds no"):
        load_mesh_directory(tmp_path)
    nested = tmp_path / "can" / "google_16k"
    nested.mkdir(parents=True)
    (nested / "textured.obj").write_bytes((mesh_dir / "block.obj").read_bytes())
    # one mesh in each object's folder, as scanned-object datasets ship: one object per folder
    (tmp_path / "mug" / "meshes").mkdir(parents=True)
    (tmp_path / "mug" / "meshes" / "model.obj").write_bytes((mesh_dir / "torus.ply").read_bytes())
    (tmp_path / "mug" / "meshes" / "model.obj").rename(tmp_path / "mug" / "meshes" / "model.ply")
    (tmp_path / "notes").mkdir()
    assert list(load_mesh_directory(tmp_path, convex_decomposition="hull")) == ["can", "mug"]
    (nested / "textured.stl").write_bytes((mesh_dir / "block.obj").read_bytes())  # two in one: ambiguous
    with pytest.raises(MeshError, match="3 lie in its subfolders.*not one in each"):
        load_mesh_directory(tmp_path)
    (tmp_path / "can.obj").symlink_to(nested / "textured.obj")  # a link per object will do
    assert list(load_mesh_directory(tmp_path)) == ["can"]
    with pytest.raises(ConfigError):
        load_mesh_object(mesh_dir / "block.obj", convex_decomposition="vhacd")  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        load_mesh_object(mesh_dir / "block.obj", target_size=-1.0)


def _no_child_process(*args: object, **kwargs: object) -> None:
    raise AssertionError("coacd was run although its result is cached")


def test_decomposition_is_cached_by_mesh_hash(mesh_dir: Path, ell_coacd: ObjectSpec, monkeypatch) -> None:
    entries = list((MI.cache_dir() / "decompositions").glob("*.npz"))
    assert entries  # the fixture's decomposition was stored
    monkeypatch.setattr(MD.subprocess, "run", _no_child_process)
    again = load_mesh_object(mesh_dir / "ell.obj", density=DENSITY, convex_decomposition="coacd")
    assert len(again.parts) == len(ell_coacd.parts) > 1
    for a, b in zip(again.parts, ell_coacd.parts, strict=True):
        np.testing.assert_array_equal(a.vertices, b.vertices)
    # another mesh (a scaled copy) has another hash: it is not served from the cache
    with pytest.raises(AssertionError, match="cached"):
        load_mesh_object(mesh_dir / "ell.obj", convex_decomposition="coacd", target_size=0.1)


def test_too_slow_decomposition_falls_back_to_the_hull(mesh_dir: Path, monkeypatch) -> None:
    """A cap far below what coacd needs: the child is stopped, the hull is used, and that outcome
    is cached so the next load does not wait for the cap again."""
    with pytest.warns(UserWarning, match="past its 0.001 s cap"):
        obj = load_mesh_object(mesh_dir / "ell.obj", convex_decomposition="coacd", coacd_time_cap_s=1e-3)
    assert len(obj.parts) == 1  # the convex hull
    monkeypatch.setattr(MD.subprocess, "run", _no_child_process)
    again = load_mesh_object(mesh_dir / "ell.obj", convex_decomposition="coacd", coacd_time_cap_s=1e-3)
    assert len(again.parts) == 1
    with pytest.raises(ConfigError):
        load_mesh_object(mesh_dir / "ell.obj", coacd_time_cap_s=0.0)


def test_open_mesh_directory_loads_only_what_is_used(mesh_dir: Path) -> None:
    meshes = open_mesh_directory(mesh_dir, convex_decomposition="hull")
    assert sorted(meshes) == sorted(load_mesh_directory(mesh_dir, convex_decomposition="hull"))
    assert meshes.loaded == ()
    assert meshes["torus"].name == "torus"
    assert meshes.loaded == ("torus",)


def test_a_mesh_in_other_units_is_refused_with_a_hint(tmp_path: Path) -> None:
    trimesh.creation.box((50.0, 60.0, 90.0)).export(tmp_path / "carton_mm.obj")  # millimetres
    with pytest.raises(MeshError, match="90 m across.*millimetres"):
        load_mesh_object(tmp_path / "carton_mm.obj")
    obj = load_mesh_object(tmp_path / "carton_mm.obj", target_size=0.09)  # rescaled: accepted
    np.testing.assert_allclose(np.sort(obj.extents()), [0.05, 0.06, 0.09], atol=1e-9)


def test_a_dense_mesh_is_decomposed_from_a_decimated_copy(tmp_path: Path, monkeypatch) -> None:
    """Above the settings' ``max_faces`` coacd sees a quadric decimation; the mass stays the full
    solid's."""
    torus = trimesh.creation.torus(
        major_radius=0.03, minor_radius=0.012, major_sections=48, minor_sections=24
    )
    torus.export(tmp_path / "ring.ply")
    seen: list[trimesh.Trimesh] = []
    real = MD.decimated

    def spy(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh:
        out = real(mesh, max_faces)
        seen.append(out)
        return out

    monkeypatch.setattr(MI, "FAST_COACD", dataclasses.replace(MI.FAST_COACD, max_faces=600))
    monkeypatch.setattr(MD, "decimated", spy)
    obj = load_mesh_object(tmp_path / "ring.ply", convex_decomposition="coacd", density=DENSITY)
    mesh = seen[0]
    assert len(torus.faces) == 2304 and len(mesh.faces) <= 600
    assert mesh.volume == pytest.approx(torus.volume, rel=0.1)
    assert obj.mass() == pytest.approx(DENSITY * torus.volume, rel=1e-6)  # the full mesh's volume
    assert len(obj.parts) >= 4  # still a ring of pieces, not one hull
