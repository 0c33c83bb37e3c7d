"""Hand-object friction per pair of materials and the solver that makes it Coulomb friction."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from fpte.grasp.scripted import scripted_top_down
from fpte.robot import BatchKinematics
from fpte.robot.lbr4_allegro import ContactParams
from fpte.scene.scene import Scene, build_scene
from fpte.scene.scene_config import ObjectPlacement, SceneConfig
from fpte.sim.execution import ExecutionConfig, GraspExecutor
from fpte.sim.materials import OBJECT_FRICTION_SCALE, HandMaterials


@pytest.fixture(scope="module")
def scene() -> Scene:
    return build_scene(SceneConfig(objects=(ObjectPlacement("box_01", xy=(0.62, 0.0), yaw=0.0),)))


def test_pair_coefficients_span_each_materials_range(scene: Scene) -> None:
    mat = HandMaterials.of(scene)
    c = ContactParams()
    assert len(mat.tip_geoms) == 4 and len(mat.link_geoms) > 10  # the pads; links, palm, mount
    lo, hi = OBJECT_FRICTION_SCALE
    assert mat.pair_friction(lo) == pytest.approx((c.tip_friction[0], c.link_friction[0]))
    assert mat.pair_friction(hi) == pytest.approx((c.tip_friction[1], c.link_friction[1]))
    assert mat.pair_friction(0.6) == pytest.approx((0.75, 0.4))  # the middle of the scale
    assert mat.pair_friction(5.0) == mat.pair_friction(hi)  # clipped: no stickier than the range


def _hand_object_contacts(ex: GraspExecutor, scene: Scene) -> list[tuple[bool, mujoco._structs.MjContact]]:
    """(is a fingertip pad, contact) of every hand-object contact of copy 0, recomputed from
    its model and state."""
    b = ex._batch
    assert b is not None
    m, d = b.get_model(0), b.get_data(0)
    mujoco.mj_forward(m, d)
    obj, tips = set(scene.object_geoms[0].tolist()), set(ex.materials.tip_geoms.tolist())
    hand = set(ex.materials.hand_geoms.tolist())
    out = []
    for i in range(d.ncon):
        con = d.contact[i]
        g1, g2 = int(con.geom1), int(con.geom2)
        if (g1 in obj and g2 in hand) or (g2 in obj and g1 in hand):
            out.append(((g1 if g2 in obj else g2) in tips, con))
    return out


def test_hand_contacts_run_at_the_hand_materials(scene: Scene) -> None:
    """In a real grasp, a fingertip-object contact uses the pad's pair coefficient, condim 4
    and the tip solref/solimp of lbr4_allegro.py, and a link-object contact the link's pair
    coefficient (not the object's, which MuJoCo would take by priority or as the larger).
    From the hold on they are 0.7x (the margin)."""
    kin = BatchKinematics(scene.robot, scene.T_world_base)
    c = scene.new_data().xpos[scene.object_body_ids[0]].copy()
    g = scripted_top_down(kin, scene.robot.q_home, c)
    tip_mu, link_mu = HandMaterials.of(scene).pair_friction(
        float(scene.model.geom_friction[scene.object_geoms[0][0], 0])
    )
    cp = ContactParams()
    for margin in (1.0, 0.7):
        ex = GraspExecutor(scene, ExecutionConfig(margin_friction=margin))
        res = ex.execute(g.trajectory[None], g.traj_dt, g.theta_grasp[None])
        assert res.success[0]
        contacts = _hand_object_contacts(ex, scene)
        kinds = {is_tip for is_tip, _ in contacts}
        assert kinds == {True, False}  # pads and links both touch the box
        for is_tip, con in contacts:
            assert con.friction[0] == pytest.approx(margin * (tip_mu if is_tip else link_mu))
            assert con.dim == 4
            if is_tip:
                np.testing.assert_allclose(con.solref, cp.tip_solref)
                np.testing.assert_allclose(con.solimp[:3], cp.tip_solimp)


def _slope_slide(mu: float, noslip: int, tan_slope: float = 0.5) -> float:
    """How far (m) a 200 g box slides in 2 s on a slope of ``tan_slope`` whose surface has
    priority and coefficient mu (as a hand geom does), with the script's solver options."""
    th = np.arctan(tan_slope)
    c = ContactParams()
    xml = f"""<mujoco><option timestep="0.002" cone="elliptic" impratio="{c.impratio}"
      integrator="implicitfast" noslip_iterations="{noslip}"
      gravity="{9.81 * np.sin(th)} 0 {-9.81 * np.cos(th)}"/>
      <worldbody><geom type="plane" size="1 1 0.1" friction="{mu} 0.01 0.0001" priority="{c.priority}"
        condim="4"/><body pos="0 0 0.02"><freejoint/>
        <geom type="box" size="0.02 0.02 0.02" mass="0.2" friction="0.3 0.005 0.0001"/></body>
      </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d, nstep=100)  # settle onto the slope
    x0 = float(d.qpos[0])
    mujoco.mj_step(m, d, nstep=1000)
    return float(d.qpos[0]) - x0


def test_noslip_makes_friction_coulomb() -> None:
    """Coulomb: a block on a slope sticks when mu > tan(slope) and slides when mu < tan(slope).
    With the executor's noslip iterations it does exactly that at mu 0.52 / 0.48 on a slope of
    0.5; MuJoCo's soft friction alone lets it creep even at mu 0.7, well inside the cone, which
    in a grasp reads as slip that Coulomb friction would not produce."""
    ns = ExecutionConfig().noslip_iterations
    assert ns > 0
    assert abs(_slope_slide(0.52, ns)) < 1e-5
    assert abs(_slope_slide(0.7, ns)) < 1e-5
    assert _slope_slide(0.48, ns) > 0.1
    assert _slope_slide(0.7, 0) > 3e-4  # creep without noslip
