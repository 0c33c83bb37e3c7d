"""Hand-object friction per pair of materials (labels v3; sources in docs/physics.md).

The hand's geoms have contact priority over the table and the objects
(`fpte.robot.lbr4_allegro.ContactParams.priority`), so MuJoCo runs every hand contact at the
hand geom's friction, condim, solref and solimp. What a pad or a link grips with depends on
the surface it meets as well: each hand material has a range of published sliding
coefficients (fingertip pads 0.6-0.9, links and palm 0.3-0.5), and the object's own
coefficient, drawn per scene over ``OBJECT_FRICTION_SCALE``, says where in both ranges its
surface lies (the slipperiest surface gets the low end of both, the grippiest the high end).
`GraspExecutor` writes these pair coefficients into the hand geoms of each physics copy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpte.errors import ConfigError
from fpte.robot.lbr4_allegro import ContactParams
from fpte.scene.scene import Scene

# the range of object coefficients that scenes draw (fpte.scene.randomization): the low end is
# the slipperiest surface of the range, the high end the grippiest
OBJECT_FRICTION_SCALE = (0.3, 0.9)
TIP_GEOM_SUFFIX = "_tip_col"  # how fpte.robot.lbr4_allegro names the fingertip pads


@dataclass(frozen=True)
class HandMaterials:
    """The hand's fingertip-pad and link/palm geoms of a scene and their friction ranges."""

    tip_geoms: np.ndarray  # geom ids of the fingertip pads
    link_geoms: np.ndarray  # geom ids of the hand's other geoms (links, palm, mount)
    tip_friction: tuple[float, float]
    link_friction: tuple[float, float]
    object_scale: tuple[float, float] = OBJECT_FRICTION_SCALE

    @classmethod
    def of(cls, scene: Scene, contacts: ContactParams | None = None) -> HandMaterials:
        """The hand geoms of ``scene`` (`Scene.hand_geoms`), with the ranges of ``contacts``
        (default: the robot's `ContactParams`)."""
        c = contacts or ContactParams()
        m = scene.model
        hand = np.asarray(scene.hand_geoms)
        is_tip = np.array([m.geom(int(g)).name.endswith(TIP_GEOM_SUFFIX) for g in hand], bool)
        if is_tip.sum() != len(scene.robot.fingertip_sites):
            raise ConfigError(
                f"expected {len(scene.robot.fingertip_sites)} fingertip geoms named '*{TIP_GEOM_SUFFIX}' "
                f"in the hand, found {int(is_tip.sum())}"
            )
        return cls(hand[is_tip], hand[~is_tip], c.tip_friction, c.link_friction)

    @property
    def hand_geoms(self) -> np.ndarray:
        return np.concatenate([self.tip_geoms, self.link_geoms])

    def pair_friction(self, mu_object: float) -> tuple[float, float]:
        """The sliding coefficients (fingertip pad, link or palm) against an object whose own
        coefficient is ``mu_object``: its place in ``object_scale`` (clipped to it) is its
        place in each hand material's range."""
        lo, hi = self.object_scale
        s = float(np.clip((mu_object - lo) / (hi - lo), 0.0, 1.0))
        (t0, t1), (l0, l1) = self.tip_friction, self.link_friction
        return t0 + s * (t1 - t0), l0 + s * (l1 - l0)
