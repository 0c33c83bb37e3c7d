"""Find the body pairs of a robot that touch structurally, to exclude them from collision.

A pair in contact in at least ``threshold`` of uniformly sampled configurations is treated as
a structural overlap (like a thumb base inside the palm) rather than a real self-collision, the
same rule a setup assistant uses to build an allowed-collision matrix.
"""

from __future__ import annotations

from collections import Counter

import mujoco
import numpy as np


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
