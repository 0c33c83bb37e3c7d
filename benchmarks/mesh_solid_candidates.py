"""Compare ways of making a closed solid from a mesh file, on a directory written by
``scripts/make_dev_meshes.py`` (its ``manifest.json`` holds each mesh's intended volume).

For every mesh and candidate: the solid's volume over the intended volume and over an independent
generalized-winding-number reference (cell centres of a finer grid, counted where |w| > 1/2), the
time, and whether it failed (an error, no volume, or outside 0.75-1.25x of the reference).
Candidates: ``union`` (manifold3d union of the closed components; fails when one is open),
``winding-remesh`` (marching cubes of the winding number), ``pcu-watertight`` (point-cloud-utils'
``make_mesh_watertight``), ``meshfix`` (trimesh's hole filler, else MeshFix, every component kept:
the closing fpte used before) and ``fpte`` (`make_solid`: union, else winding remesh).

Usage: python benchmarks/mesh_solid_candidates.py DIR [--json docs/bench/mesh_solid_candidates.json]
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from fpte.errors import FpteError
from fpte.scene.objects.mesh_read import read_mesh_file
from fpte.scene.objects.mesh_solid import make_solid, union_of_components, winding_remesh, winding_volume

REFERENCE_CELLS = 56**3  # an independent grid: the remesh uses 64**3, the estimate 48**3


def _union(V: np.ndarray, F: np.ndarray) -> float | None:
    u = union_of_components(V, F)
    return None if u is None else float(u[0].volume)


def _remesh(V: np.ndarray, F: np.ndarray) -> float | None:
    m, _ = winding_remesh(V, F)
    return float(m.volume) if len(m.faces) else None


def _pcu(V: np.ndarray, F: np.ndarray) -> float | None:
    import point_cloud_utils as pcu

    v, f = pcu.make_mesh_watertight(V.astype(np.float64), F.astype(np.int32), resolution=20_000)
    m = trimesh.Trimesh(v, f, process=False)
    return abs(float(m.volume)) if len(m.faces) else None


def _meshfix(V: np.ndarray, F: np.ndarray) -> float | None:
    import pymeshfix

    mesh = trimesh.Trimesh(V, F, process=False)
    if mesh.is_watertight:
        return abs(float(mesh.volume))
    filled = mesh.copy()
    trimesh.repair.fill_holes(filled)
    if filled.is_watertight:
        return abs(float(filled.volume))
    fix = pymeshfix.MeshFix(V.astype(np.float64), F.astype(np.int32))
    fix.repair(joincomp=False, remove_smallest_components=False)
    fixed = trimesh.Trimesh(np.asarray(fix.points), np.asarray(fix.faces), process=True)
    return abs(float(fixed.volume)) if fixed.is_watertight and len(fixed.faces) else None


def _fpte(V: np.ndarray, F: np.ndarray) -> float | None:
    return make_solid(V, F).volume_m3


CANDIDATES: dict[str, Callable[[np.ndarray, np.ndarray], float | None]] = {
    "union": _union,
    "winding-remesh": _remesh,
    "pcu-watertight": _pcu,
    "meshfix": _meshfix,
    "fpte": _fpte,
}


def _ratio(volume: float | None, ref: float) -> str:
    return "-" if volume is None else f"{volume / ref:.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir")
    ap.add_argument("--json", default=None)
    ap.add_argument("--candidates", default=",".join(CANDIDATES))
    a = ap.parse_args()
    folder = Path(a.dir)
    manifest = json.loads((folder / "manifest.json").read_text())
    names = [c for c in a.candidates.split(",") if c]
    rows = []
    for file, info in manifest.items():
        row: dict[str, Any] = {"file": file, "kind": file.rsplit("_", 1)[0], "intended_m3": info["volume_m3"]}
        try:
            raw = read_mesh_file(folder / file)
        except FpteError as exc:
            row["read_error"] = str(exc)
            rows.append(row)
            print(f"{file:20s} refused on reading: {exc}")
            continue
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            ref = winding_volume(raw.vertices, raw.faces, cells=REFERENCE_CELLS)
            row["reference_m3"], row["reference_s"] = ref, time.perf_counter() - t0
            for c in names:
                t0 = time.perf_counter()
                try:
                    vol = CANDIDATES[c](raw.vertices, raw.faces)
                    err = None if vol is not None and vol > 0 else "no closed solid"
                except Exception as exc:  # a candidate library's own failure is a result here
                    vol, err = None, f"{type(exc).__name__}: {str(exc)[:80]}"
                row[c] = {"volume_m3": vol, "s": time.perf_counter() - t0, "error": err}
        rows.append(row)
        cells = " ".join(f"{c}={_ratio(row[c]['volume_m3'], ref)}({row[c]['s']:.1f}s)" for c in names)
        print(f"{file:20s} ref/intended {ref / info['volume_m3']:.3f} {cells}", flush=True)
    summary = {}
    for c in names:
        ok = [r for r in rows if c in r]
        ratios = [r[c]["volume_m3"] / r["reference_m3"] if r[c]["volume_m3"] else 0.0 for r in ok]
        within = sum(0.75 <= x <= 1.25 for x in ratios)
        summary[c] = {
            "meshes": len(ok),
            "within_0.75_1.25_of_reference": within,
            "no_solid": sum(r[c]["volume_m3"] is None for r in ok),
            "median_abs_log_ratio": float(np.median([abs(np.log(x)) if x > 0 else 10.0 for x in ratios])),
            "total_s": float(sum(r[c]["s"] for r in ok)),
            "max_s": float(max(r[c]["s"] for r in ok)),
        }
        print(c, summary[c])
    if a.json:
        Path(a.json).write_text(json.dumps({"summary": summary, "meshes": rows}, indent=1))


if __name__ == "__main__":
    main()
