"""`fpte scene --out DIR`: pictures of the scene and the observed cloud."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from fpte.cli._common import seed_int


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scene", help="render the scene and the observed point cloud to PNGs")
    p.add_argument("--out", default="fpte-scene")
    p.add_argument(
        "--objects",
        default=None,
        help="comma-separated object names (default: box_01, or with --mesh-dir its first mesh)",
    )
    p.add_argument(
        "--mesh-dir",
        default=None,
        help="also load OBJ/STL/PLY meshes from here (their names join --objects')",
    )
    p.add_argument("--shelf", action="store_true", help="add the shelf obstacle preset")
    p.add_argument("--seed", type=seed_int, default=0)
    p.add_argument(
        "--list",
        action="store_true",
        help="list the built-in objects (with --mesh-dir every mesh, refused ones with their error); exit",
    )
    p.add_argument("--json", default=None, metavar="FILE", help="with --list: also write the listing as JSON")
    p.add_argument("--workers", type=int, default=None, help="mesh loading processes (default: one per core)")
    p.set_defaults(func=run)


def _list(args: argparse.Namespace) -> int:
    """Print the built-in objects and, with --mesh-dir, one line per mesh (refused ones too)."""
    from dataclasses import asdict

    from fpte.cli._common import write_json
    from fpte.scene.objects import get_object, list_objects, survey_mesh_directory

    listing: dict[str, object] = {}
    for split in ("train", "val", "test"):
        names = list_objects(split)
        ext = [100 * float(get_object(n).extents().max()) for n in names]
        mass = [1000 * get_object(n).mass() for n in names]
        listing[split] = names
        print(
            f"{split} ({len(names)}; largest extent {min(ext):.1f}-{max(ext):.1f} cm, "
            f"{min(mass):.0f}-{max(mass):.0f} g): {' '.join(names)}"
        )
    reports = survey_mesh_directory(args.mesh_dir, workers=args.workers) if args.mesh_dir else []
    for r in reports:
        if r.error is not None:
            print(f"mesh {r.name}: refused: {r.error}")
            continue
        e = 100 * np.asarray(r.extents_m)
        print(
            f"mesh {r.name}: {e.max():.1f} cm ({e[0]:.1f} x {e[1]:.1f} x {e[2]:.1f}), solid "
            f"{1e6 * (r.solid_volume_m3 or 0.0):.1f} cm^3 (hull {1e6 * (r.hull_volume_m3 or 0.0):.1f}), "
            f"{1000 * (r.mass_kg or 0.0):.0f} g, solid by {r.solid_method}, collision {r.collision} "
            f"({r.pieces} pieces)" + (f"; {len(r.warnings)} warnings" if r.warnings else "")
        )
        for w in r.warnings:
            print(f"  warning: {w}")
    if reports:
        n_ok = sum(r.ok for r in reports)
        print(f"{n_ok} of {len(reports)} meshes loaded, {len(reports) - n_ok} refused")
    if args.json:
        listing["meshes"] = [asdict(r) for r in reports]
        write_json(args.json, listing)
    return 0


def run(args: argparse.Namespace) -> int:
    from fpte.scene.camera import DepthCamera
    from fpte.scene.objects import load_mesh_directory
    from fpte.scene.render import camera_view, depth_to_png, render_rgb, save_png
    from fpte.scene.scene import build_scene
    from fpte.scene.scene_config import ObjectPlacement, SceneConfig, TableConfig, shelf_obstacles

    if args.list:
        return _list(args)
    user = load_mesh_directory(args.mesh_dir, workers=args.workers, progress=True) if args.mesh_dir else None
    default = next(iter(user)) if user else "box_01"  # a mesh directory's first mesh, by name
    names = [n for n in (args.objects or default).split(",") if n]
    obstacles = shelf_obstacles(TableConfig(), inner_size=(0.4, 0.6, 0.4)) if args.shelf else ()
    cfg = SceneConfig(objects=tuple(ObjectPlacement(n) for n in names), obstacles=obstacles, seed=args.seed)
    scene = build_scene(cfg, user_objects=user)
    d = scene.new_data()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    obs = DepthCamera(scene).observe(d, rng=np.random.default_rng(args.seed))
    save_png(render_rgb(scene, d), out / "scene.png")
    save_png(render_rgb(scene, d, points=obs.points_world), out / "scene_with_cloud.png")
    save_png(camera_view(scene, d), out / "camera_rgb.png")
    depth_to_png(obs.depth, out / "camera_depth.png")
    # the cloud alone, seen from the side
    save_png(
        render_rgb(
            scene,
            d,
            points=obs.points_world,
            view=(0.5, 160.0, -20.0),
            lookat=tuple(obs.points_world.mean(0)),
        ),
        out / "cloud_closeup.png",
    )
    print(f"scene: {', '.join(names)}, seed {args.seed}")
    print(f"wrote {out}/scene.png, scene_with_cloud.png, camera_rgb.png, camera_depth.png, cloud_closeup.png")
    return 0
