"""The data engine's positive rate per object family, through its own scene pipeline.

    python scripts/proposer_by_family.py coin,domino,pebble [--scenes 4] [--k 16]
        [--pinch on|off] [--heuristic "pinch_squeeze=0.02"] [--camera-refine none|table|robot]
        [--seed 0] [--verbose] [--json FILE]

Each family's scenes are `fpte datagen`'s (`SceneGenerator.prepare` + `label`: randomized
object, table and camera, the heuristic, fabrics, physics and labels v3), drawn from the
family's train objects of the library (``--split new``: the v4 families; ``train``: any train
family) only, so every family gets ``--scenes`` scenes whatever the others do (the datagen job
draws objects from all families and redraws one it finds no grasp on). Scene ``i`` of a family
uses the job seed ``--seed`` and scene id ``i``, so two runs with other heuristic settings see the
same objects, placements and cameras where no redraw intervenes. A scene on which the heuristic
finds no grasp in datagen's 8 draws counts as a scene without attempts.

``--verbose`` prints, per attempt, its family (pinch or other), whether fabrics reached it,
hand-table contact, the fingers touching at the end (thumb last), the slip and the object rise.
"""

from __future__ import annotations

import argparse
import json
import re
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

import fpte.grasp.heuristic as heuristic
from fpte.data.generate import GenerationConfig, SceneGenerator
from fpte.errors import FpteError
from fpte.scene.objects import list_objects


def _family(name: str) -> str:
    return re.sub(r"_v?\d+$", "", name)


def _overrides(text: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in filter(None, (t.strip() for t in text.split(";"))):
        key, value = item.split("=")
        out[key] = json.loads(value.replace("(", "[").replace(")", "]"))
        if isinstance(out[key], list):
            out[key] = tuple(out[key])
    return out


def _patch_heuristic(over: dict[str, Any]) -> None:
    """Datagen builds its HeuristicConfig itself: apply ``over`` on top of it."""
    if not over:
        return
    inner = heuristic.propose_grasps_detailed

    def propose(points, T, robot, cfg=None, table_z=None, hand=None):  # type: ignore[no-untyped-def]
        cfg = replace(cfg or heuristic.HeuristicConfig(), **over)
        return inner(points, T, robot, cfg, table_z, hand)

    heuristic.propose_grasps_detailed = propose  # type: ignore[assignment]


def run(
    families: list[str],
    split: str,
    scenes: int,
    k: int,
    pinch: bool,
    seed: int,
    verbose: bool,
    camera_refine: str = "none",
) -> dict[str, Any]:
    cfg = GenerationConfig(
        objects=split, library_version=4, grasps_per_scene=k, pinch_grasps=pinch, seed=seed, n_scenes=scenes,
        camera_refine=camera_refine,
    )  # fmt: skip
    gen = SceneGenerator(cfg)
    names = list_objects(split, 4)
    out: dict[str, Any] = {}
    for fam in families:
        gen.object_names = [n for n in names if _family(n) == fam]
        if not gen.object_names:
            raise SystemExit(f"no {split} objects of family {fam!r}")
        row = {
            "scenes": 0,
            "no_grasp_scenes": 0,
            "attempts": 0,
            "pinch_attempts": 0,
            "reached": 0,
            "positives": 0,
            "pinch_positives": 0,
            "objects": [],
        }
        for i in range(scenes):
            t0 = time.perf_counter()
            try:
                p = gen.prepare(i)
            except FpteError as exc:
                row["no_grasp_scenes"] += 1
                if verbose:
                    print(f"{fam} scene {i}: no attempts ({type(exc).__name__})", flush=True)
                continue
            _, atts, _ = gen.label(p)
            is_pinch = np.asarray(p.proposals.is_pinch, bool)
            row["scenes"] += 1
            row["objects"].append(p.name)
            row["attempts"] += len(atts)
            row["pinch_attempts"] += int(is_pinch.sum())
            row["reached"] += sum(a.reached for a in atts)
            row["positives"] += sum(a.label for a in atts)
            row["pinch_positives"] += sum(a.label for a, q in zip(atts, is_pinch, strict=True) if q)
            if verbose:
                mass = float(p.scene.model.body_mass[p.scene.object_body_ids[0]])
                ext = np.round(100 * np.asarray(p.spec.extents()), 1).tolist()
                print(
                    f"{fam} scene {i}: {p.name} {ext} cm {1000 * mass:.0f} g, {len(atts)} attempts "
                    f"({int(is_pinch.sum())} pinch), {sum(a.label for a in atts)} positive "
                    f"({time.perf_counter() - t0:.0f} s)",
                    flush=True,
                )
                for a, q in zip(atts, is_pinch, strict=True):
                    print(
                        f"   {'pinch' if q else 'other'} reached={int(a.reached)} "
                        f"err={100 * a.position_error:.1f}cm "
                        f"table={int(a.hand_table_contact)} fingers={a.finger_contacts:04b} "
                        f"slip={a.slip:.3f} rise={a.object_rise:.3f} held={int(a.held_before_disturbance)} "
                        f"pen={1000 * a.max_penetration:.1f}mm label={int(a.label)}"
                    )
        row["positive_rate"] = row["positives"] / row["attempts"] if row["attempts"] else 0.0
        out[fam] = row
        print(
            f"{fam:12s} scenes {row['scenes']} (+{row['no_grasp_scenes']} without), attempts "
            f"{row['attempts']} ({row['pinch_attempts']} pinch), reached {row['reached']}, positive "
            f"{row['positives']} ({row['pinch_positives']} pinch)",
            flush=True,
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("families")
    ap.add_argument("--split", default="new", choices=("new", "train"))
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--k", type=int, default=16)
    ap.add_argument("--pinch", choices=("on", "off"), default="on")
    ap.add_argument("--heuristic", default="", help="HeuristicConfig overrides 'a=1;b=(0,1)' (JSON values)")
    ap.add_argument("--camera-refine", choices=("none", "table", "robot"), default="none")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    over = _overrides(a.heuristic)
    _patch_heuristic(over)
    res = run(a.families.split(","), a.split, a.scenes, a.k, a.pinch == "on", a.seed, a.verbose, a.camera_refine)
    tot = {key: sum(r[key] for r in res.values()) for key in ("scenes", "attempts", "positives")}
    print(f"total: {tot}")
    if a.json is not None:
        doc = {
            "command": "python scripts/proposer_by_family.py "
            + " ".join(f"{x}" for x in __import__("sys").argv[1:]),
            "heuristic_overrides": over,
            "pinch": a.pinch,
            "camera_refine": a.camera_refine,
            "per_family": res,
            **tot,
        }
        a.json.write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
