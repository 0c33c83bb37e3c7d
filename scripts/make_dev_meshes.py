"""Write a seeded directory of third-party-style meshes (metres) that no fpte test uses, and a
``manifest.json`` with each mesh's intended solid volume (the manifold3d union of the closed parts it
was built from, before its surface was damaged) and what was done to it.

The kinds are those meshes arrive with from the wild: overlapping multi-part blobs (a soup of closed
parts, not their union), household-style surfaces with open seams or a missing cap, a mug whose handle
is a separate component, tori, hollow toy bricks with studs, balls made of separate panels, small flat
pieces, a lemon with small gaps, dense meshes (up to ~100k faces) and files with a NaN vertex,
out-of-range face indices or zero-area faces. OBJ, STL and PLY. Usage:

    python scripts/make_dev_meshes.py DIR [--seed 0]
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

import manifold3d as mf
import numpy as np
import trimesh


def _tm(m: mf.Manifold) -> trimesh.Trimesh:
    mesh = m.to_mesh()
    return trimesh.Trimesh(
        np.asarray(mesh.vert_properties[:, :3], float), np.asarray(mesh.tri_verts), process=False
    )


def _mf(t: trimesh.Trimesh) -> mf.Manifold:
    return mf.Manifold(mf.Mesh(np.asarray(t.vertices, np.float32), np.asarray(t.faces, np.uint32)))


def _union_volume(parts: list[mf.Manifold]) -> float:
    return float(mf.Manifold.batch_boolean(parts, mf.OpType.Add).volume())


def _rot(m: mf.Manifold, rng: np.random.Generator) -> mf.Manifold:
    return m.rotate(tuple(float(a) for a in rng.uniform(0, 360, 3)))


def _noise(t: trimesh.Trimesh, rng: np.random.Generator, sigma: float) -> trimesh.Trimesh:
    return trimesh.Trimesh(t.vertices + rng.normal(0.0, sigma, t.vertices.shape), t.faces, process=False)


def _drop_faces(t: trimesh.Trimesh, rng: np.random.Generator, share: float) -> trimesh.Trimesh:
    keep = np.ones(len(t.faces), bool)
    keep[rng.choice(len(t.faces), size=max(1, int(share * len(t.faces))), replace=False)] = False
    return trimesh.Trimesh(t.vertices, t.faces[keep], process=False)


def _soup(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return trimesh.util.concatenate(parts)


# each maker: rng -> (mesh, intended volume m^3, note)
Made = tuple[trimesh.Trimesh, float, str]


def blob(rng: np.random.Generator, dense: bool = False) -> Made:
    n = int(rng.integers(2, 6))
    parts: list[mf.Manifold] = []
    span = rng.uniform(0.03, 0.07)
    for _ in range(n):
        kind = rng.choice(["ellipsoid", "box", "capsule"])
        q = 96 if dense else 32
        if kind == "ellipsoid":
            m = mf.Manifold.sphere(1.0, q).scale(tuple(rng.uniform(0.012, 0.035, 3)))
        elif kind == "box":
            m = mf.Manifold.cube(tuple(rng.uniform(0.015, 0.05, 3)), True)
        else:
            r, h = rng.uniform(0.008, 0.018), rng.uniform(0.02, 0.06)
            m = mf.Manifold.cylinder(h, r, r, q, True) + mf.Manifold.sphere(r, q).translate((0, 0, h / 2))
            m = m + mf.Manifold.sphere(r, q).translate((0, 0, -h / 2))
        parts.append(
            _rot(m, rng).translate(tuple(rng.uniform(-span / 2, span / 2, 3) * (0.4 if not parts else 1)))
        )
    # keep the parts touching: each overlaps the first
    parts = [parts[0]] + [p for p in parts[1:] if (p ^ parts[0]).volume() > 0.0] or parts[:1]
    mesh = _soup([_tm(p) for p in parts])
    return mesh, _union_volume(parts), f"{len(parts)} overlapping closed parts (a soup)"


def household(rng: np.random.Generator, i: int) -> Made:
    kind = ("bottle", "can", "carton", "jar", "bowl")[i % 5]
    if kind == "bottle":
        r, h = rng.uniform(0.025, 0.04), rng.uniform(0.15, 0.24)
        m = mf.Manifold.cylinder(0.65 * h, r, r, 48) + mf.Manifold.cylinder(
            0.2 * h, r, 0.4 * r, 48
        ).translate((0, 0, 0.65 * h))
        m = m + mf.Manifold.cylinder(0.15 * h, 0.4 * r, 0.4 * r, 48).translate((0, 0, 0.85 * h))
    elif kind == "can":
        r, h = rng.uniform(0.03, 0.045), rng.uniform(0.08, 0.14)
        m = mf.Manifold.cylinder(h, r, r, 64)
    elif kind == "carton":
        m = mf.Manifold.cube(tuple(rng.uniform([0.05, 0.05, 0.1], [0.1, 0.09, 0.22])), True)
    elif kind == "jar":
        r, h = rng.uniform(0.03, 0.05), rng.uniform(0.08, 0.12)
        m = mf.Manifold.cylinder(h, r, r, 64) + mf.Manifold.cylinder(0.02, 0.8 * r, 0.8 * r, 64).translate(
            (0, 0, h)
        )
    else:  # a thick-walled bowl: an open cavity
        r = rng.uniform(0.05, 0.08)
        outer = mf.Manifold.sphere(r, 64) - mf.Manifold.cube((3 * r, 3 * r, 3 * r), True).translate(
            (0, 0, 1.5 * r)
        )
        m = outer - mf.Manifold.sphere(0.85 * r, 64)
    if kind == "carton":
        t = _tm(m)
        t = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(t.vertices, t.faces, 0.01), process=False)
    else:
        t = _tm(m)
    vol = float(m.volume())
    how = rng.choice(["seam", "cap", "holes"]) if kind != "bowl" else "seam"
    if how == "cap":  # the bottom faces missing (an export that dropped a cap)
        c = t.triangles_center
        lo = t.bounds[0][2]
        t = trimesh.Trimesh(t.vertices, t.faces[c[:, 2] > lo + 1e-4], process=False)
    elif how == "holes":
        t = _drop_faces(t, rng, 0.03)
    else:  # an unwelded seam: the faces on one side of a plane get their own (shifted) vertices
        side = t.vertices[:, 0] > 0.0
        f_side = side[t.faces].all(axis=1)
        v = np.vstack([t.vertices, t.vertices + np.array([0.0004, 0.0, 0.0])])
        f = t.faces.copy()
        f[f_side] += len(t.vertices)
        t = trimesh.Trimesh(v, f, process=False)
        t.remove_unreferenced_vertices()
    return t, vol, f"{kind}, open ({how})"


def mug(rng: np.random.Generator) -> Made:
    r, h, wall = rng.uniform(0.035, 0.045), rng.uniform(0.08, 0.10), rng.uniform(0.004, 0.006)
    body = mf.Manifold.cylinder(h, r, r, 64) - mf.Manifold.cylinder(h, r - wall, r - wall, 64).translate(
        (0, 0, wall)
    )
    R, rr = rng.uniform(0.022, 0.03), rng.uniform(0.005, 0.007)
    handle = _mf(trimesh.creation.torus(R, rr, major_sections=48, minor_sections=16)).rotate((90, 0, 0))
    handle = handle.translate((r + R - 2.5 * rr, 0, h / 2))
    handle = handle - mf.Manifold.cylinder(h, r - wall / 2, r - wall / 2, 64)  # no handle inside the cup
    mesh = _soup([_tm(body), _tm(handle)])
    return mesh, _union_volume([body, handle]), "cup + separate handle component (overlapping the wall)"


def torus(rng: np.random.Generator, dense: bool = False) -> Made:
    R, r = rng.uniform(0.03, 0.05), rng.uniform(0.008, 0.016)
    sec = (256, 128) if dense else (64, 24)
    t = trimesh.creation.torus(R, r, major_sections=sec[0], minor_sections=sec[1])
    vol = float(_mf(t).volume())
    t = _noise(t, rng, 0.0002)
    return t, vol, f"torus R {100 * R:.1f} cm r {100 * r:.1f} cm, {len(t.faces)} faces"


def brick(rng: np.random.Generator) -> Made:
    sx, sy, sz, w = rng.uniform(0.03, 0.065), 0.032, rng.uniform(0.02, 0.03), rng.uniform(0.0015, 0.0025)
    shell = mf.Manifold.cube((sx, sy, sz), True) - mf.Manifold.cube(
        (sx - 2 * w, sy - 2 * w, sz), True
    ).translate((0, 0, -w))
    studs = []
    nx = max(1, int(round(sx / 0.016)))
    for i in range(nx):
        for j in range(2):
            x, y = (i + 0.5) * sx / nx - sx / 2, (j + 0.5) * sy / 2 - sy / 2
            studs.append(mf.Manifold.cylinder(0.0035, 0.0048, 0.0048, 32).translate((x, y, sz / 2 - 0.0005)))
    mesh = _soup([_tm(shell)] + [_tm(s) for s in studs])
    return (
        mesh,
        _union_volume([shell, *studs]),
        f"hollow brick (open bottom, wall {1000 * w:.1f} mm) + {len(studs)} stud parts",
    )


def panelled_ball(rng: np.random.Generator) -> Made:
    r = rng.uniform(0.03, 0.06)
    t = trimesh.creation.icosphere(subdivisions=4, radius=r)
    vol = float(_mf(t).volume())
    centres = trimesh.creation.icosphere(subdivisions=int(rng.integers(0, 2))).vertices
    label = np.argmax(t.triangles_center @ centres.T, axis=1)
    panels = []
    for k in np.unique(label):
        p = trimesh.Trimesh(t.vertices, t.faces[label == k], process=False)
        p.remove_unreferenced_vertices()
        c = p.vertices.mean(0)
        p.vertices = c + (p.vertices - c) * 0.99  # a small gap between panels
        panels.append(p)
    return _soup(panels), vol, f"ball of {len(panels)} separate open panels"


def flat_piece(rng: np.random.Generator, i: int) -> Made:
    t_mm = rng.uniform(2.0, 4.0) / 1000
    if i % 3 == 0:
        m = mf.Manifold.cylinder(t_mm, rng.uniform(0.012, 0.02), -1, 48)
        what = "coin"
    elif i % 3 == 1:
        m = mf.Manifold.cube((rng.uniform(0.04, 0.07), rng.uniform(0.025, 0.045), t_mm), True)
        what = "card"
    else:
        ro = rng.uniform(0.015, 0.025)
        m = mf.Manifold.cylinder(t_mm, ro, -1, 48) - mf.Manifold.cylinder(t_mm, 0.45 * ro, -1, 48)
        what = "washer"
    t = _tm(m)
    return t, float(m.volume()), f"{what}, {1000 * t_mm:.1f} mm thick"


def lemon(rng: np.random.Generator) -> Made:
    t = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    v = t.vertices.copy()
    z = v[:, 2]
    rad = np.sqrt(np.clip(1 - z**2, 0, 1)) * (1 - 0.15 * np.abs(z) ** 3)
    ang = np.arctan2(v[:, 1], v[:, 0])
    a, c = rng.uniform(0.025, 0.032), rng.uniform(0.036, 0.045)
    v = np.stack([a * rad * np.cos(ang), a * rad * np.sin(ang), c * z * (1 + 0.1 * np.abs(z))], axis=1)
    t = trimesh.Trimesh(v, t.faces, process=False)
    vol = float(t.volume)
    return _drop_faces(t, rng, 0.02), vol, "lemon, 2% of the faces missing (small gaps)"


def dense_blob(rng: np.random.Generator) -> Made:
    t = trimesh.creation.icosphere(subdivisions=6, radius=1.0)  # 81920 faces
    d = rng.normal(size=(6, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    bump = 1 + 0.25 * np.sum(np.maximum(t.vertices @ d.T, 0) ** 4, axis=1)
    t = trimesh.Trimesh(t.vertices * bump[:, None] * rng.uniform(0.025, 0.04), t.faces, process=False)
    return t, float(t.volume), f"dense bumpy blob, {len(t.faces)} faces"


def _obj_text(v: np.ndarray, f: np.ndarray) -> str:
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    return "\n".join(lines) + "\n"


def bad_file(rng: np.random.Generator, i: int) -> tuple[bytes, str, float, str]:
    """A box as a file with a fault: NaN vertex (binary PLY), faces past the vertex list (PLY or OBJ),
    zero-area faces (OBJ)."""
    size = rng.uniform([0.04, 0.04, 0.08], [0.07, 0.07, 0.14])
    t = trimesh.creation.box(extents=size)
    t = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(t.vertices, t.faces, 0.02), process=False)
    v, f = t.vertices.copy(), t.faces.copy()
    vol = float(np.prod(size))
    kind = ("nan", "out_of_range", "zero_area")[i % 3]
    if kind == "nan":
        v[int(rng.integers(len(v)))] = np.nan
    elif kind == "out_of_range":
        f = np.vstack([f, [[0, 1, len(v) + 7], [2, len(v) + 100, 3]]])
    else:
        f = np.vstack([f, [[0, 0, 1], [2, 3, 3]], f[:3][:, [0, 0, 1]]])
    note = f"box with {kind.replace('_', ' ')} {'vertex' if kind == 'nan' else 'faces'}"
    if kind == "nan" or (kind == "out_of_range" and i < 3):
        return _ply_bytes(v, f), "ply", vol, note
    return _obj_text(v, f).encode(), "obj", vol, note


def _ply_bytes(v: np.ndarray, f: np.ndarray) -> bytes:
    head = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\nproperty float x\nproperty float y\n"
        f"property float z\nelement face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode()
    faces = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"], faces["i"] = 3, f
    return head + np.asarray(v, "<f4").tobytes() + faces.tobytes()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(a.seed)
    plan: list[tuple[str, Callable[[], Made]]] = []
    plan += [(f"blob_{i:02d}", lambda: blob(rng)) for i in range(12)]
    plan += [(f"household_{i:02d}", lambda i=i: household(rng, i)) for i in range(10)]
    plan += [(f"mug_{i:02d}", lambda: mug(rng)) for i in range(3)]
    plan += [(f"torus_{i:02d}", lambda: torus(rng)) for i in range(3)]
    plan += [(f"brick_{i:02d}", lambda: brick(rng)) for i in range(3)]
    plan += [(f"ball_{i:02d}", lambda: panelled_ball(rng)) for i in range(3)]
    plan += [(f"flat_{i:02d}", lambda i=i: flat_piece(rng, i)) for i in range(4)]
    plan += [(f"lemon_{i:02d}", lambda: lemon(rng)) for i in range(3)]
    plan += [("dense_blob_00", lambda: dense_blob(rng)), ("dense_blob_01", lambda: dense_blob(rng))]
    plan += [
        ("dense_torus_00", lambda: torus(rng, dense=True)),
        ("dense_soup_00", lambda: blob(rng, dense=True)),
    ]
    manifest: dict[str, dict[str, object]] = {}
    for k, (name, make) in enumerate(plan):
        mesh, vol, note = make()
        ext = ("obj", "stl", "ply")[k % 3]
        if ext == "stl" and name.startswith("ball"):
            ext = "ply"  # STL has no shared vertices; keep the panels' own
        mesh.export(out / f"{name}.{ext}")
        manifest[f"{name}.{ext}"] = {"volume_m3": vol, "faces": len(mesh.faces), "note": note}
    for i in range(6):
        data, ext, vol, note = bad_file(rng, i)
        (out / f"bad_{i:02d}.{ext}").write_bytes(data)
        manifest[f"bad_{i:02d}.{ext}"] = {"volume_m3": vol, "note": note}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    print(f"wrote {len(manifest)} meshes and manifest.json to {out}")


if __name__ == "__main__":
    main()
