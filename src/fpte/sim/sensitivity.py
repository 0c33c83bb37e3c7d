"""How much the positive rate depends on each key physics parameter, on a fixed set of attempts.

The attempts are those of the first ``n_scenes`` scenes of a data-generation job (heuristic
proposals planned by one planner, `SceneGenerator.prepare`): planned once, then executed again
with one parameter changed at a time. The scene (object, placement, randomized mass and
friction) and the trajectories stay fixed, so a change of the rate is the parameter's doing.

Besides the rate, each variant reports how many of the baseline's positives it keeps (the
harsh re-run should keep >= 90 % of them) and its positives per object family.

Run: ``python -m fpte.sim.sensitivity --planner fabrics --scenes 6 --grasps-per-scene 16 --json FILE``.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from fpte.robot.lbr4_allegro import HAND_JOINTS

# a variant edits the scene's compiled model and/or the execution config
ModelEdit = Callable[[Any], None]  # (Scene) -> None, on a copy of the scene's model


@dataclass(frozen=True)
class Variant:
    name: str
    parameter: str
    value: str
    model_edit: ModelEdit | None = None
    execution: tuple[tuple[str, Any], ...] = ()
    reference: str = ""  # the variant whose positives `kept` counts (default: the first)


def _torque(limit: float) -> ModelEdit:
    def edit(scene: Any) -> None:
        m = scene.model
        for j in HAND_JOINTS:
            m.jnt_actfrcrange[m.joint(j).id] = (-limit, limit)

    return edit


def _impratio(v: float) -> ModelEdit:
    def edit(scene: Any) -> None:
        scene.model.opt.impratio = v

    return edit


def _object_friction(factor: float) -> ModelEdit:
    def edit(scene: Any) -> None:
        scene.model.geom_friction[scene.object_geoms[0], 0] *= factor

    return edit


def _object_mass(factor: float) -> ModelEdit:
    def edit(scene: Any) -> None:
        b = scene.object_body_ids[0]
        scene.model.body_mass[b] *= factor
        scene.model.body_inertia[b] *= factor

    return edit


def _v2_friction(scene: Any) -> None:
    """Labels v2's hand-object friction: the robot without contact priority, so MuJoCo takes the
    larger coefficient of the pair (the object's, drawn over 0.4-1.0: this scene's draw + 0.1;
    the hand's are scaled to ~0 by the variant's friction_scale)."""
    from fpte.sim.materials import HandMaterials

    scene.model.geom_priority[HandMaterials.of(scene).hand_geoms] = 0
    scene.model.geom_friction[scene.object_geoms[0], 0] += 0.1


def _edits(*edits: ModelEdit) -> ModelEdit:
    def edit(scene: Any) -> None:
        for e in edits:
            e(scene)

    return edit


V2_EXECUTION = (
    ("friction_scale", 1e-3),
    ("margin_friction", 1.0),
    ("noslip_iterations", 0),
    ("disturb_accel", 5.0),
    ("disturb_step_time", 0.15),
    ("max_end_penetration", 0.01),
)
HARSH = "harsh"  # the re-run that a v3 positive should survive (docs/physics.md)


def default_variants() -> tuple[Variant, ...]:
    ex = Variant
    return (
        ex("baseline", "-", "labels v3 (defaults)"),
        ex("labels v2", "all of v2", "object's friction, 0.5 g, no margin", _v2_friction, V2_EXECUTION),
        ex("v2 friction", "hand-object friction", "object's (v2)", _v2_friction, (("friction_scale", 1e-3),)),
        ex("no margin", "margin_friction", "1 (v2)", execution=(("margin_friction", 1.0),)),
        ex("no noslip", "noslip_iterations", "0 (v2)", execution=(("noslip_iterations", 0),)),
        ex(
            "disturb 0.5 g",
            "disturbance",
            "0.5 g x 0.15 s (v2)",
            execution=(("disturb_accel", 5.0), ("disturb_step_time", 0.15)),
        ),
        ex("no disturbance", "disturb_accel [m/s^2]", "0", execution=(("disturb_accel", 0.0),)),
        ex(
            "overlap 1 cm", "max_end_penetration [m]", "0.01 (v2)", execution=(("max_end_penetration", 0.01),)
        ),
        ex("friction x0.7", "hand-object friction", "x0.7", execution=(("friction_scale", 0.7),)),
        ex("friction x1.3", "hand-object friction", "x1.3", execution=(("friction_scale", 1.3),)),
        ex("torque 0.35", "finger torque limit [N m]", "0.35", _torque(0.35)),
        ex("impratio 1", "impratio", "1", _impratio(1.0)),
        ex("mass x2", "object mass", "x2", _object_mass(2.0)),
        ex(HARSH, "0.5 N m, friction <= 0.5, 1 g", "harsh re-run", _torque(0.5), (("friction_cap", 0.5),)),
    )


def margin_variants() -> tuple[Variant, ...]:
    """The harsh re-run against labels v3 and against a stricter margin, and the harsh
    conditions as a review runs them (friction <= 0.5 throughout, no margin on top)."""
    ex = Variant
    harsh = (("friction_cap", 0.5),)
    m6 = (("margin_friction", 0.6),)
    return (
        ex("baseline", "-", "labels v3 (defaults)"),
        ex(HARSH, "0.5 N m, friction <= 0.5, 1 g", "and the 0.7x margin", _torque(0.5), harsh),
        ex(
            "harsh, no margin",
            "0.5 N m, friction <= 0.5, 1 g",
            "no margin on top",
            _torque(0.5),
            harsh + (("margin_friction", 1.0),),
        ),  # fmt: skip
        ex("margin 0.6", "margin_friction", "0.6", execution=m6),
        ex(
            "harsh vs 0.6",
            "0.5 N m, friction <= 0.5, 1 g",
            "and the 0.6x margin",
            _torque(0.5),
            harsh + m6,
            reference="margin 0.6",
        ),  # fmt: skip
    )


VARIANT_SETS = {"default": default_variants, "margins": margin_variants}


@dataclass(frozen=True)
class SensitivityRow:
    name: str
    parameter: str
    value: str
    attempts: int
    positives: int
    rate: float
    delta: float  # rate minus the baseline's
    kept: int  # of the reference's positives (the baseline's), how many are positive here too
    reference_positives: int
    by_family: dict[str, tuple[int, int]]  # object family -> (positives, attempts)


def _family(name: str) -> str:
    """An object's family: its name without the trailing number (``box_01`` -> ``box``)."""
    head, _, tail = name.rpartition("_")
    return head if head and tail.isdigit() else name


def measure(
    n_scenes: int = 6,
    grasps_per_scene: int = 16,
    planner: str = "teleport",
    objects: str = "train",
    seed: int = 0,
    variants: tuple[Variant, ...] | None = None,
) -> list[SensitivityRow]:
    """Positive rate of each variant on the same attempts (see the module doc)."""
    from fpte.data.generate import GenerationConfig, SceneGenerator
    from fpte.sim.execution import GraspExecutor

    variants = variants or default_variants()
    gen = SceneGenerator(
        GenerationConfig(objects=objects, grasps_per_scene=grasps_per_scene, planner=planner, seed=seed)
    )
    base_cfg = gen.execution_config()
    ok_of: dict[str, list[np.ndarray]] = {v.name: [] for v in variants}
    families: list[str] = []
    for i in range(n_scenes):
        p = gen.prepare(i)
        families += [_family(p.name)] * len(p.plan.trajectories)
        for v in variants:
            scene = dataclasses.replace(p.scene, model=copy.copy(p.scene.model))
            if v.model_edit is not None:
                v.model_edit(scene)
            cfg = dataclasses.replace(base_cfg, **dict(v.execution))
            res = GraspExecutor(scene, cfg).execute(
                p.plan.trajectories, p.plan.dt, p.grasps.thetas_grasp, start_index=p.start
            )
            ok_of[v.name].append(res.success)
    fam = np.array(families)
    base = np.concatenate(ok_of[variants[0].name]) if n_scenes else np.zeros(0, bool)
    rows = []
    for v in variants:
        ok = np.concatenate(ok_of[v.name]) if n_scenes else np.zeros(0, bool)
        n, k = len(ok), int(ok.sum())
        by_family = {f: (int(ok[fam == f].sum()), int((fam == f).sum())) for f in sorted(set(families))}
        rate = k / max(n, 1)
        delta = rate - base.sum() / max(len(base), 1)
        ref = np.concatenate(ok_of[v.reference]) if v.reference and n_scenes else base
        kept, n_ref = int((ok & ref).sum()), int(ref.sum())
        rows.append(SensitivityRow(v.name, v.parameter, v.value, n, k, rate, delta, kept, n_ref, by_family))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--grasps-per-scene", type=int, default=16)
    ap.add_argument("--planner", default="teleport")
    ap.add_argument("--objects", default="train")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variants", choices=sorted(VARIANT_SETS), default="default")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    rows = measure(a.scenes, a.grasps_per_scene, a.planner, a.objects, a.seed, VARIANT_SETS[a.variants]())
    print(f"{'variant':16s} {'parameter':30s} {'value':36s} {'pos/att':>9s} {'rate':>6s} {'delta':>7s} kept")
    for r in rows:
        print(
            f"{r.name:16s} {r.parameter:30s} {r.value:36s} {r.positives:4d}/{r.attempts:<4d} "
            f"{100 * r.rate:5.1f}% {100 * r.delta:+6.1f} {r.kept}/{r.reference_positives}"
        )
    print("per object family (positives/attempts):")
    for r in rows:
        if r.name in (rows[0].name, "labels v2") or r.name.startswith("harsh"):
            print(f"  {r.name:12s} " + ", ".join(f"{f} {k}/{n}" for f, (k, n) in r.by_family.items()))
    if a.json:
        with open(a.json, "w") as f:
            json.dump([dataclasses.asdict(r) for r in rows], f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
