"""Meshes made for the mesh tests (metres), each with the volume of the solid it stands for."""

from __future__ import annotations

import manifold3d as mf
import numpy as np
import trimesh


def to_trimesh(m: mf.Manifold) -> trimesh.Trimesh:
    mesh = m.to_mesh()
    return trimesh.Trimesh(
        np.asarray(mesh.vert_properties[:, :3], float), np.asarray(mesh.tri_verts), process=False
    )


def to_manifold(t: trimesh.Trimesh) -> mf.Manifold:
    return mf.Manifold(mf.Mesh(np.asarray(t.vertices, np.float32), np.asarray(t.faces, np.uint32)))


def soup(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return trimesh.util.concatenate(parts)


def overlapping_parts() -> tuple[trimesh.Trimesh, float]:
    """Three closed parts that overlap (a box, a sphere through it, a rod through both), as a soup."""
    parts = [
        mf.Manifold.cube((0.06, 0.04, 0.03), True),
        mf.Manifold.sphere(0.025, 48).translate((0.03, 0.0, 0.01)),
        mf.Manifold.cylinder(0.09, 0.008, 0.008, 32, True)
        .rotate((0.0, 90.0, 0.0))
        .translate((0.0, 0.0, 0.012)),
    ]
    union = mf.Manifold.batch_boolean(parts, mf.OpType.Add)
    return soup([to_trimesh(p) for p in parts]), float(union.volume())


def panelled_sphere(radius: float = 0.035, gap: float = 0.99) -> tuple[trimesh.Trimesh, float]:
    """A ball of 12 separate open panels, each shrunk towards its centre (small gaps between them)."""
    t = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    centres = trimesh.creation.icosphere(subdivisions=0).vertices
    label = np.argmax(t.triangles_center @ centres.T, axis=1)
    panels = []
    for k in np.unique(label):
        p = trimesh.Trimesh(t.vertices, t.faces[label == k], process=False)
        p.remove_unreferenced_vertices()
        c = p.vertices.mean(0)
        panels.append(trimesh.Trimesh(c + (p.vertices - c) * gap, p.faces, process=False))
    return soup(panels), float(t.volume)


def open_seam_can(radius: float = 0.035, height: float = 0.11) -> tuple[trimesh.Trimesh, float]:
    """A can whose side is unwelded along a seam (the faces on one side get their own, shifted
    copies of the vertices) and whose bottom cap is missing."""
    t = to_trimesh(mf.Manifold.cylinder(height, radius, radius, 64))
    volume = float(t.volume)
    keep = t.triangles_center[:, 2] > 1e-4
    t = trimesh.Trimesh(t.vertices, t.faces[keep], process=False)
    side = t.vertices[:, 0] > 0.0
    moved = side[t.faces].all(axis=1)
    faces = t.faces.copy()
    faces[moved] += len(t.vertices)
    t = trimesh.Trimesh(np.vstack([t.vertices, t.vertices + [0.0005, 0.0, 0.0]]), faces, process=False)
    t.remove_unreferenced_vertices()
    return t, volume


MUG_RADIUS, MUG_HEIGHT, HANDLE_R, HANDLE_r = 0.04, 0.09, 0.026, 0.006


def mug_with_separate_handle() -> tuple[trimesh.Trimesh, float]:
    """A cup (open cavity) and a handle that is a separate closed component overlapping its wall."""
    body = mf.Manifold.cylinder(MUG_HEIGHT, MUG_RADIUS, MUG_RADIUS, 64)
    body = body - mf.Manifold.cylinder(MUG_HEIGHT, MUG_RADIUS - 0.005, -1, 64).translate((0, 0, 0.005))
    handle = to_manifold(trimesh.creation.torus(HANDLE_R, HANDLE_r, major_sections=48, minor_sections=16))
    handle = handle.rotate((90.0, 0.0, 0.0)).translate(
        (MUG_RADIUS + HANDLE_R - 2.5 * HANDLE_r, 0.0, MUG_HEIGHT / 2)
    )
    handle = handle - mf.Manifold.cylinder(MUG_HEIGHT, MUG_RADIUS - 0.0025, -1, 64)
    return soup([to_trimesh(body), to_trimesh(handle)]), float((body + handle).volume())


def torus(R: float = 0.04, r: float = 0.012) -> tuple[trimesh.Trimesh, float]:
    t = trimesh.creation.torus(R, r, major_sections=64, minor_sections=24)
    return t, float(t.volume)


def hollow_brick() -> tuple[trimesh.Trimesh, float]:
    """A toy brick: a 2 mm shell open at the bottom, with 8 studs as separate overlapping parts."""
    sx, sy, sz, w = 0.064, 0.032, 0.024, 0.002
    shell = mf.Manifold.cube((sx, sy, sz), True) - mf.Manifold.cube(
        (sx - 2 * w, sy - 2 * w, sz), True
    ).translate((0, 0, -w))
    studs = [
        mf.Manifold.cylinder(0.0035, 0.0048, -1, 32).translate(
            ((i + 0.5) * sx / 4 - sx / 2, (j + 0.5) * sy / 2 - sy / 2, sz / 2 - 0.0005)
        )
        for i in range(4)
        for j in range(2)
    ]
    union = mf.Manifold.batch_boolean([shell, *studs], mf.OpType.Add)
    return soup([to_trimesh(shell)] + [to_trimesh(s) for s in studs]), float(union.volume())
