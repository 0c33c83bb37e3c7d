"""Find the body pairs of a robot that touch structurally, to exclude them from collision.

A pair in contact in at least ``threshold`` of uniformly sampled configurations is treated as
a structural overlap (like a thumb base inside the palm) rather than a real self-collision, the
same rule a setup assistant uses to build an allowed-collision matrix; `allowed_self_pairs` is
the sphere-pair list the collision checker and the grasp heuristic test.
"""

from __future__ import annotations

import weakref
from collections import Counter
from typing import TYPE_CHECKING

import mujoco
import numpy as np

if TYPE_CHECKING:
    from fpte.robot.robot_model import RobotModel

_ALLOWED: weakref.WeakKeyDictionary[RobotModel, np.ndarray] = weakref.WeakKeyDictionary()


def structural_contact_pairs(
    model: mujoco.MjModel,
    n_samples: int = 300,
    threshold: float = 0.5,
    seed: int = 0,
) -> tuple[tuple[str, str], ...]:
    """Body-name pairs in contact in >= ``threshold`` of ``n_samples`` random configurations."""
    rng = np.random.default_rng(seed)
    d = mujoco.MjData(model)
    lo = np.where(model.jnt_limited, model.jnt_range[:, 0], -np.pi)
    hi = np.where(model.jnt_limited, model.jnt_range[:, 1], np.pi)
    counts: Counter[tuple[int, int]] = Counter()
    for _ in range(n_samples):
        d.qpos[model.jnt_qposadr] = rng.uniform(lo, hi)
        mujoco.mj_forward(model, d)
        seen = set()
        for c in d.contact[: d.ncon]:
            b1, b2 = sorted((int(model.geom_bodyid[c.geom1]), int(model.geom_bodyid[c.geom2])))
            seen.add((b1, b2))
        counts.update(seen)
    pairs = []
    for (b1, b2), n in sorted(counts.items()):
        if n >= threshold * n_samples:
            pairs.append(
                (
                    mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b1),
                    mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b2),
                )
            )
    return tuple(pairs)


def allowed_self_pairs(robot: RobotModel) -> np.ndarray:
    """The robot's self-collision sphere pairs [P, 2] (indices into its collision spheres,
    i < j), computed once per robot: spheres of bodies that are not welded together, not
    parent and child, not in ``robot.excluded_pairs``, and apart at the home configuration
    and at zero joints (pairs that touch by construction are not collisions)."""

    def make() -> np.ndarray:
        from fpte.robot.core import robot_core

        m = robot.mj_model
        weld, parent = m.body_weldid, m.body_parentid
        b = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in robot.collision_spheres.bodies],
            dtype=np.int64,
        )
        name = {int(x): n for x, n in zip(b, robot.collision_spheres.bodies, strict=True)}
        excluded = {frozenset(p) for p in robot.excluded_pairs}
        i, j = np.triu_indices(len(b), k=1)
        wi, wj = weld[b[i]], weld[b[j]]
        keep = (wi != wj) & (wi != weld[parent[wj]]) & (wj != weld[parent[wi]])
        keep &= np.array(
            [frozenset((name[x], name[y])) not in excluded for x, y in zip(b[i], b[j], strict=True)]
        )
        lo, hi = robot.joint_limits
        qs = np.stack([robot.q_home, np.clip(np.zeros(robot.n_joints), lo, hi)])
        _, _, c = robot_core(robot).packed.forward(qs)  # [2, S, 3] sphere centres
        r = robot.collision_spheres.radii
        d = np.linalg.norm(c[:, i] - c[:, j], axis=-1) - r[i] - r[j]
        keep &= np.all(d > 0, axis=0)
        return np.stack([i[keep], j[keep]], 1).astype(np.int64)

    if robot not in _ALLOWED:
        pairs = make()
        pairs.flags.writeable = False
        _ALLOWED[robot] = pairs
    return _ALLOWED[robot]
