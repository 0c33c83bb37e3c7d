"""Solids from triangle soups (generated meshes): every component kept, holes and cavities kept,
seams and gaps closed, the volume within 10% of the solid the mesh stands for."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from pathlib import Path

import igl
import mesh_test_shapes as shapes
import numpy as np
import pytest
import trimesh
from scipy.spatial import Delaunay

from fpte.errors import MeshError
from fpte.scene.objects import ObjectPart, load_mesh_object, make_solid, survey_mesh_directory
from fpte.scene.objects import mesh_import as MI
from fpte.scene.objects.mesh_solid import winding_volume

DENSITY = 500.0


@pytest.fixture(scope="module", autouse=True)
def _private_cache(tmp_path_factory: pytest.TempPathFactory):
    mp = pytest.MonkeyPatch()
    mp.setenv(MI.CACHE_ENV, str(tmp_path_factory.mktemp("fpte-cache")))
    yield
    mp.undo()


CASES: dict[str, tuple[Callable[[], tuple[trimesh.Trimesh, float]], tuple[str, ...]]] = {
    "overlapping_parts": (shapes.overlapping_parts, ("union",)),
    "panelled_sphere": (shapes.panelled_sphere, ("winding-remesh",)),
    "open_seam_can": (shapes.open_seam_can, ("winding-remesh",)),
    "mug_with_separate_handle": (shapes.mug_with_separate_handle, ("union",)),
    "torus": (shapes.torus, ("watertight",)),
    "hollow_brick": (shapes.hollow_brick, ("union",)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_solid_volume_is_the_intended_one(case: str) -> None:
    make, methods = CASES[case]
    mesh, volume = make()
    solid = make_solid(np.asarray(mesh.vertices), np.asarray(mesh.faces), case)
    assert solid.method in methods
    assert solid.volume_m3 == pytest.approx(volume, rel=0.10)
    assert solid.reference_volume_m3 == pytest.approx(volume, rel=0.25)  # a coarse grid: 2 mm walls
    closed = solid.mesh()
    assert closed.is_watertight and closed.volume > 0.0
    # every component kept: the solid spans what the soup spans
    np.testing.assert_allclose(closed.bounds, mesh.bounds, atol=0.002)


def test_overlaps_count_once_in_the_mass(tmp_path: Path) -> None:
    mesh, volume = shapes.overlapping_parts()
    assert sum(p.volume for p in mesh.split(only_watertight=False)) > 1.2 * volume  # the soup's sum
    mesh.export(tmp_path / "blob.obj")
    obj = load_mesh_object(tmp_path / "blob.obj", density=DENSITY, convex_decomposition="hull")
    assert obj.mass() == pytest.approx(DENSITY * volume, rel=0.01)


def _inside_any_piece(parts: tuple[ObjectPart, ...], points: np.ndarray) -> np.ndarray:
    inside = np.zeros(len(points), bool)
    for part in parts:
        assert part.vertices is not None
        inside |= Delaunay(np.asarray(part.vertices) + np.asarray(part.pos)).find_simplex(points) >= 0
    return inside


def test_torus_keeps_its_hole(tmp_path: Path) -> None:
    """The centre is outside the solid, and a rod through the hole touches no collision piece."""
    mesh, volume = shapes.torus(R=0.04, r=0.012)
    mesh.export(tmp_path / "ring.ply")
    solid = make_solid(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    centre = np.asarray(mesh.bounds).mean(axis=0)
    assert abs(igl.fast_winding_number(solid.vertices, solid.faces, centre[None, :])[0]) < 0.5  # outside
    assert winding_volume(solid.vertices, solid.faces) == pytest.approx(volume, rel=0.05)
    obj = load_mesh_object(tmp_path / "ring.ply", density=DENSITY)
    assert obj.mass() == pytest.approx(DENSITY * volume, rel=0.02)
    assert len(obj.parts) > 1
    lo, hi = obj.aabb_local()
    assert float(hi[2] - lo[2]) == pytest.approx(0.024, abs=1e-3)  # lies flat: the hole is along z
    z = np.linspace(-0.03, 0.03, 13)
    angles = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    rod = np.concatenate(
        [np.c_[np.zeros_like(z), np.zeros_like(z), z]]
        + [np.c_[np.full_like(z, 0.012 * np.cos(a)), np.full_like(z, 0.012 * np.sin(a)), z] for a in angles]
    )
    assert not _inside_any_piece(obj.parts, rod).any()


def test_mug_keeps_its_separate_handle(tmp_path: Path) -> None:
    mesh, volume = shapes.mug_with_separate_handle()
    assert mesh.body_count == 2
    mesh.export(tmp_path / "mug.stl")
    obj = load_mesh_object(tmp_path / "mug.stl", density=DENSITY, rest_pose="as_given")
    assert obj.mass() == pytest.approx(DENSITY * volume, rel=0.02)
    e = obj.extents()
    handle_out = shapes.MUG_RADIUS + 2 * shapes.HANDLE_R - 1.5 * shapes.HANDLE_r
    assert float(e[0]) == pytest.approx(shapes.MUG_RADIUS + handle_out, abs=0.003)  # the handle is there
    assert float(e[1]) == pytest.approx(2 * shapes.MUG_RADIUS, abs=0.002)
    # the cup stays open: its cavity is not in the collision pieces
    assert sum(p.volume() for p in obj.parts) < 0.8 * float(mesh.convex_hull.volume)


def test_hollow_brick_weighs_its_shell(tmp_path: Path) -> None:
    mesh, volume = shapes.hollow_brick()
    mesh.export(tmp_path / "brick.ply")
    obj = load_mesh_object(tmp_path / "brick.ply", density=DENSITY)
    assert obj.mass() == pytest.approx(DENSITY * volume, rel=0.10)
    assert obj.mass() < 0.5 * DENSITY * float(mesh.convex_hull.volume)


def test_an_open_surface_is_closed_with_a_warning(tmp_path: Path) -> None:
    mesh, volume = shapes.open_seam_can()
    mesh.export(tmp_path / "can.obj")
    with pytest.warns(UserWarning, match="closed it by a winding-number remesh"):
        obj = load_mesh_object(tmp_path / "can.obj", density=DENSITY)
    assert obj.mass() == pytest.approx(DENSITY * volume, rel=0.10)


def test_a_sheet_without_thickness_is_refused(tmp_path: Path) -> None:
    sheet = trimesh.creation.box((0.08, 0.06, 0.02))
    top = sheet.triangles_center[:, 2] > 0.009
    trimesh.Trimesh(sheet.vertices, sheet.faces[top]).export(tmp_path / "sheet.obj")
    with pytest.raises(MeshError, match="degenerate: it encloses no volume"):
        load_mesh_object(tmp_path / "sheet.obj")


def _box_arrays() -> tuple[np.ndarray, np.ndarray]:
    box = trimesh.creation.box((0.06, 0.06, 0.12))
    v, f = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, 0.02)
    return np.asarray(v), np.asarray(f)


def _ply(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    head = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\nproperty float x\nproperty float y\n"
        f"property float z\nelement face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode()
    faces = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"], faces["i"] = 3, f
    path.write_bytes(head + np.asarray(v, "<f4").tobytes() + faces.tobytes())


def test_bad_files_are_repaired_with_a_counted_warning_or_refused(tmp_path: Path) -> None:
    v, f = _box_arrays()
    volume = 0.06 * 0.06 * 0.12
    corner = int(np.argmin(np.linalg.norm(v - v.min(0), axis=1)))
    nan = v.copy()
    nan[corner] = np.nan
    _ply(tmp_path / "nan.ply", nan, f)
    with pytest.warns(
        UserWarning, match=r"removed 1 vertices with NaN or infinite coordinates and the \d+ faces"
    ):
        obj = load_mesh_object(tmp_path / "nan.ply", density=DENSITY)
    assert obj.mass() == pytest.approx(DENSITY * volume, rel=0.05)  # the corner is closed again, not cut off
    _ply(tmp_path / "range.ply", v, np.vstack([f, [[0, 1, len(v) + 5], [2, len(v), 3]]]))
    with pytest.warns(UserWarning, match="removed 2 faces with indices outside the"):
        obj = load_mesh_object(tmp_path / "range.ply", density=DENSITY)
    assert obj.mass() == pytest.approx(DENSITY * volume, rel=0.01)
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    (tmp_path / "zero.obj").write_text("\n".join(lines + ["f 1 1 2", "f 3 4 4"]) + "\n")
    with pytest.warns(UserWarning, match="removed 2 zero-area faces"):
        obj = load_mesh_object(tmp_path / "zero.obj", density=DENSITY)
    assert obj.mass() == pytest.approx(DENSITY * volume, rel=0.01)
    (tmp_path / "range.obj").write_text("\n".join(lines + [f"f 1 2 {len(v) + 9}"]) + "\n")
    with pytest.warns(UserWarning, match="removed 1 faces with indices outside the"):
        obj = load_mesh_object(tmp_path / "range.obj", density=DENSITY)
    assert obj.mass() == pytest.approx(DENSITY * volume, rel=0.01)
    # a clean file loads without a warning
    _ply(tmp_path / "clean.ply", v, f)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_mesh_object(tmp_path / "clean.ply", density=DENSITY)


def test_survey_lists_every_mesh_even_when_some_fail(tmp_path: Path) -> None:
    shapes.torus()[0].export(tmp_path / "ring.ply")
    trimesh.creation.box((0.05, 0.05, 0.05)).export(tmp_path / "cube.stl")
    (tmp_path / "broken.obj").write_text("v 0 0 0\nf 1 2 3\n")
    trimesh.creation.box((50.0, 60.0, 90.0)).export(tmp_path / "carton_mm.obj")
    reports = survey_mesh_directory(tmp_path, workers=2, progress=False, convex_decomposition="hull")
    by_name = {r.name: r for r in reports}
    assert sorted(by_name) == ["broken", "carton_mm", "cube", "ring"]
    assert by_name["cube"].ok and by_name["cube"].solid_method == "watertight"
    assert by_name["cube"].solid_volume_m3 == pytest.approx(0.05**3, rel=1e-6)
    assert by_name["ring"].ok and by_name["ring"].collision == "hull" and by_name["ring"].pieces == 1
    assert by_name["ring"].hull_volume_m3 > by_name["ring"].solid_volume_m3
    assert not by_name["broken"].ok and "broken.obj" in (by_name["broken"].error or "")
    assert "millimetres" in (by_name["carton_mm"].error or "")  # units: the likely cause here
    with pytest.raises(MeshError, match="2 of 4 meshes"):
        MI.load_mesh_directory(tmp_path, workers=1, convex_decomposition="hull")


def test_a_second_load_is_served_from_the_object_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mesh, volume = shapes.overlapping_parts()
    mesh.export(tmp_path / "blob.ply")
    shapes.panelled_sphere()[0].export(tmp_path / "ball.ply")
    first = survey_mesh_directory(tmp_path, workers=2, progress=False, convex_decomposition="hull")

    def _no_load(*args: object, **kwargs: object) -> None:
        raise AssertionError("loaded again although the object is cached")

    monkeypatch.setattr(MI, "_load", _no_load)
    second = survey_mesh_directory(tmp_path, workers=2, progress=False, convex_decomposition="hull")
    assert [(r.name, r.solid_volume_m3, r.solid_method, r.warnings) for r in second] == [
        (r.name, r.solid_volume_m3, r.solid_method, r.warnings) for r in first
    ]
    assert second[1].solid_volume_m3 == pytest.approx(volume, rel=0.01)  # blob
    assert second[0].warnings  # the ball's remesh warning is given again
