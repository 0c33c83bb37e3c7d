"""Shared helper of the library tests: drop objects on one big table and see where they end up."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from fpte.scene.objects import ObjectSpec

TABLE_TOP = 0.0


def settle_objects(
    objects: list[ObjectSpec],
    seconds: float = 1.5,
    spacing: float = 0.4,
    lift: float = 0.001,
    table_friction: float = 0.8,
) -> dict[str, tuple[float, float, float]]:
    """Release every object ``lift`` above one big table, far apart, at its identity pose; after
    ``seconds`` return (drift [m], dz [m], tilt [rad]) per name: the body-origin displacement,
    the final height minus ``table_top + resting_height`` and the rotation angle; a body whose
    state is not finite (a diverged simulation) reads (inf, inf, inf)."""
    cols = math.ceil(math.sqrt(len(objects)))
    rows = math.ceil(len(objects) / cols)
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    hx, hy = max(0.3, cols * spacing / 2), max(0.3, rows * spacing / 2)
    spec.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[hx, hy, 0.02],
        pos=[0.0, 0.0, TABLE_TOP - 0.02],
        friction=[table_friction, 0.005, 0.0001],
    )
    starts = {}
    for k, obj in enumerate(objects):
        r, c = divmod(k, cols)
        start = np.array(
            [
                (c - (cols - 1) / 2) * spacing,
                (r - (rows - 1) / 2) * spacing,
                TABLE_TOP + obj.resting_height() + lift,
            ]
        )
        obj.add_to_spec(spec, obj.name, start)
        starts[obj.name] = start
    model = spec.compile()
    data = mujoco.MjData(model)
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
    out = {}
    for name, start in starts.items():
        body = model.body(name).id
        pos, quat = data.xpos[body], data.xquat[body]
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))):
            out[name] = (math.inf, math.inf, math.inf)
            continue
        tilt = 2.0 * math.acos(min(1.0, abs(float(quat[0]))))
        out[name] = (float(np.linalg.norm(pos - start)), float(pos[2] - (start[2] - lift)), tilt)
    return out
