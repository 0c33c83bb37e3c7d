"""The numpy signed distances against MuJoCo's own geom distance and the torch box distance."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from fpte.planning.collision import box_signed_distance
from fpte.planning.sdf import box_signed_distance_np, geom_signed_distance_world

GEOMS = {
    "box": '<geom name="g" type="box" size="0.03 0.05 0.02"/>',
    "capsule": '<geom name="g" type="capsule" size="0.02 0.04"/>',
    "cylinder": '<geom name="g" type="cylinder" size="0.03 0.04"/>',
    "sphere": '<geom name="g" type="sphere" size="0.035"/>',
}


@pytest.mark.parametrize("kind", sorted(GEOMS))
def test_geom_distance_matches_mujoco(kind: str) -> None:
    """Outside the geom, the distance equals MuJoCo's mj_geomDistance to a 1 mm probe sphere
    (plus the probe's radius), at random points around a randomly posed geom."""
    xml = f"""<mujoco><worldbody>
      <body pos="0.1 -0.2 0.3" quat="0.8 0.2 -0.3 0.4">{GEOMS[kind]}</body>
      <body name="probe" mocap="true"><geom name="p" type="sphere" size="0.001"/></body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    g, p = m.geom("g").id, m.geom("p").id
    rng = np.random.default_rng(0)
    x = d.geom_xpos[g] + rng.uniform(-0.06, 0.06, size=(300, 3))
    ours = geom_signed_distance_world(m, d, g, x)
    theirs = np.empty(len(x))
    for i, xi in enumerate(x):
        d.mocap_pos[0] = xi
        mujoco.mj_forward(m, d)
        theirs[i] = mujoco.mj_geomDistance(m, d, p, g, 1.0, None) + 0.001
    out = ours > 0.002
    assert out.sum() > 100 and (~out).sum() > 10
    np.testing.assert_allclose(ours[out], theirs[out], atol=2e-4)
    assert np.all(theirs[ours < -0.002] < 0.0015)  # inside ours: touching or inside theirs


def test_box_distance_numpy_equals_torch() -> None:
    rng = np.random.default_rng(1)
    c = rng.normal(size=(4, 3)) * 0.2
    q = rng.normal(size=(4, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R = np.stack([_quat_to_matrix(qi) for qi in q])
    h = rng.uniform(0.01, 0.1, size=(4, 3))
    x = rng.normal(size=(5, 7, 3)) * 0.3
    ours = box_signed_distance_np(x, c, R, h)
    ref = box_signed_distance(*(torch.as_tensor(a, dtype=torch.float64) for a in (x, c, R, h))).numpy()
    assert ours.shape == (5, 7, 4)
    np.testing.assert_allclose(ours, ref, atol=1e-12)


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, q)
    return out.reshape(3, 3)
