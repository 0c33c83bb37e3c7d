"""The mesh reader on arbitrary input (property-based): random vertex and face arrays, NaNs,
out-of-range indices, truncated and corrupted files. Only FpteError subclasses come out, and what
comes out is clean: finite vertices, in-range faces with area, every removal counted."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fpte.errors import FpteError
from fpte.scene.objects.mesh_read import clean_arrays, read_mesh_file

_floats = st.one_of(
    st.floats(-0.25, 0.25, width=32),
    st.sampled_from([np.nan, np.inf, -np.inf, 0.0, 1e30]),
)
_vertices = st.integers(1, 12).flatmap(lambda n: hnp.arrays(np.float64, (n, 3), elements=_floats))
_faces = st.integers(1, 16).flatmap(lambda n: hnp.arrays(np.int64, (n, 3), elements=st.integers(-2, 14)))


def _check_clean(v: np.ndarray, f: np.ndarray) -> None:
    assert np.isfinite(v).all()
    assert f.min() >= 0 and f.max() < len(v)
    tri = v[f]
    assert (np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1) > 0).all()


@settings(max_examples=150, deadline=None)
@given(_vertices, _faces)
def test_clean_arrays_gives_a_clean_mesh_or_an_fpte_error(v: np.ndarray, f: np.ndarray) -> None:
    try:
        raw = clean_arrays(v, f, "'random'")
    except FpteError:
        return
    _check_clean(raw.vertices, raw.faces)
    changed = not (np.isfinite(v).all() and ((f >= 0) & (f < len(v))).all())
    assert not changed or raw.repairs  # a removal is always counted


def _write(kind: str, v: np.ndarray, f: np.ndarray) -> bytes:
    if kind == "obj":
        lines = [f"v {x} {y} {z}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
        return ("\n".join(lines) + "\n").encode()
    if kind == "ply":
        head = (
            f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {len(f)}\n"
            "property list uchar int vertex_indices\nend_header\n"
        ).encode()
        faces = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
        faces["n"], faces["i"] = 3, f
        return head + np.asarray(v, "<f4").tobytes() + faces.tobytes()
    ok = ((f >= 0) & (f < len(v))).all(axis=1)
    return (
        bytes(trimesh.Trimesh(v, f[ok], process=False).export(file_type="stl")) if ok.any() else b"solid x\n"
    )


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from(["obj", "ply", "stl"]),
    _vertices,
    _faces,
    st.one_of(st.none(), st.floats(0.0, 1.0)),
    st.one_of(st.none(), st.tuples(st.floats(0.0, 1.0), st.binary(min_size=1, max_size=8))),
)
def test_read_mesh_file_raises_only_fpte_errors(
    kind: str, v: np.ndarray, f: np.ndarray, cut: float | None, corrupt: tuple[float, bytes] | None
) -> None:
    with np.errstate(all="ignore"):
        data = _write(kind, np.nan_to_num(v, nan=np.nan, posinf=1e30, neginf=-1e30), f)
    if cut is not None:  # a truncated file
        data = data[: int(cut * len(data))]
    if corrupt is not None:  # a few bytes overwritten
        at = int(corrupt[0] * max(len(data) - 1, 0))
        data = data[:at] + corrupt[1] + data[at + len(corrupt[1]) :]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"m.{kind}"
        path.write_bytes(data)
        try:
            raw = read_mesh_file(path)
        except FpteError:
            return
    _check_clean(raw.vertices, raw.faces)


@pytest.mark.parametrize("kind", ["obj", "ply", "stl"])
def test_a_clean_box_reads_unchanged(tmp_path: Path, kind: str) -> None:
    box = trimesh.creation.box((0.05, 0.06, 0.07))
    path = tmp_path / f"box.{kind}"
    path.write_bytes(_write(kind, np.asarray(box.vertices), np.asarray(box.faces)))
    raw = read_mesh_file(path)
    assert raw.repairs == ()
    assert len(raw.vertices) == 8 and len(raw.faces) == 12
    assert trimesh.Trimesh(raw.vertices, raw.faces).volume == pytest.approx(0.05 * 0.06 * 0.07, rel=1e-5)
