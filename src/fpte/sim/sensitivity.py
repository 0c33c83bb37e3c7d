"""How much the positive rate depends on each key physics parameter, on a fixed set of attempts.

The attempts are those of the first ``n_scenes`` scenes of a data-generation job (heuristic
proposals planned by one planner, `SceneGenerator.prepare`): planned once, then executed again
with one parameter changed at a time. The scene (object, placement, randomized mass and
friction) and the trajectories stay fixed, so a change of the rate is the parameter's doing.

Run: ``python -m fpte.sim.sensitivity --scenes 6 --grasps-per-scene 16 --json FILE``.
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


def default_variants() -> tuple[Variant, ...]:
    ex = Variant
    return (
        ex("baseline", "-", "defaults"),
        ex("torque 0.35", "finger torque limit [N m]", "0.35", _torque(0.35)),
        ex("torque 1.5", "finger torque limit [N m]", "1.5 (v1)", _torque(1.5)),
        ex("impratio 1", "impratio", "1", _impratio(1.0)),
        ex("impratio 10", "impratio", "10 (v1)", _impratio(10.0)),
        ex("friction x0.7", "object friction", "x0.7", _object_friction(0.7)),
        ex("friction x1.3", "object friction", "x1.3", _object_friction(1.3)),
        ex("mass x0.5", "object mass", "x0.5", _object_mass(0.5)),
        ex("mass x2", "object mass", "x2", _object_mass(2.0)),
        ex("stiffen x1", "stiffness_gain", "1", execution=(("stiffness_gain", 1.0),)),
        ex("stiffen x8", "stiffness_gain", "8", execution=(("stiffness_gain", 8.0),)),
        ex("no disturbance", "disturb_accel [m/s^2]", "0", execution=(("disturb_accel", 0.0),)),
        ex("disturb 1 g", "disturb_accel [m/s^2]", "9.81", execution=(("disturb_accel", 9.81),)),
        ex("fingers >= 1", "min_finger_contacts", "1", execution=(("min_finger_contacts", 1),)),
        ex("fingers >= 3", "min_finger_contacts", "3", execution=(("min_finger_contacts", 3),)),
        ex("slip 1 cm", "max_slip [m]", "0.01", execution=(("max_slip", 0.01),)),
        ex("old test", "success test", "v1: rise + touch after hold", None, (("disturb_accel", 0.0),)),
    )


@dataclass(frozen=True)
class SensitivityRow:
    name: str
    parameter: str
    value: str
    attempts: int
    positives: int
    rate: float
    delta: float  # rate minus the baseline's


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
    prepared = [gen.prepare(i) for i in range(n_scenes)]
    base_cfg = gen.execution_config()
    counts: dict[str, list[int]] = {v.name: [0, 0] for v in variants}
    for p in prepared:
        for v in variants:
            scene = dataclasses.replace(p.scene, model=copy.copy(p.scene.model))
            if v.model_edit is not None:
                v.model_edit(scene)
            cfg = dataclasses.replace(base_cfg, **dict(v.execution))
            res = GraspExecutor(scene, cfg).execute(
                p.plan.trajectories, p.plan.dt, p.proposals.grasps.thetas_grasp, start_index=p.start
            )
            if v.name == "old test":  # v1's test: 10 cm up and touching the hand after the hold
                ok = res.object_in_hand & (np.nan_to_num(res.object_rise, nan=-1) >= 0.10) & ~res.diverged
            else:
                ok = res.success
            counts[v.name][0] += len(ok)
            counts[v.name][1] += int(ok.sum())
    base = counts[variants[0].name]
    base_rate = base[1] / max(base[0], 1)
    rows = []
    for v in variants:
        n, k = counts[v.name]
        rate = k / max(n, 1)
        rows.append(SensitivityRow(v.name, v.parameter, v.value, n, k, rate, rate - base_rate))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--grasps-per-scene", type=int, default=16)
    ap.add_argument("--planner", default="teleport")
    ap.add_argument("--objects", default="train")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    rows = measure(a.scenes, a.grasps_per_scene, a.planner, a.objects, a.seed)
    print(f"{'variant':16s} {'parameter':28s} {'value':28s} {'pos/att':>9s} {'rate':>6s} {'delta':>7s}")
    for r in rows:
        print(
            f"{r.name:16s} {r.parameter:28s} {r.value:28s} {r.positives:4d}/{r.attempts:<4d} "
            f"{100 * r.rate:5.1f}% {100 * r.delta:+6.1f}"
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump([dataclasses.asdict(r) for r in rows], f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
