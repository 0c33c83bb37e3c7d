"""The collision core's torch backend for planners: the distances they steer by, on a torch
device: the planning world's signed distances and surface normals in closed form, and each arm
sphere's nearest self partner.

Shared by fabrics (its obstacle and self-collision leaves) and trajopt (its collision cost,
through a custom autograd function); the yes/no verdicts of the same world are
`CollisionChecker`'s, which these agree with (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from fpte.planning.collision.checker import CollisionChecker
from fpte.planning.collision.per_robot import per_robot


def planning_checker(
    checker: CollisionChecker, world: object, device: torch.device, dtype: torch.dtype
) -> CollisionChecker:
    """The given checker if it lives on ``device`` in ``dtype``, else an equivalent one (same
    world, margin, self-collision and object rules) that does."""
    if checker.device == device and checker.dtype == dtype:
        return checker
    return CollisionChecker(
        checker.robot,
        world,  # type: ignore[arg-type]
        margin=checker.margin,
        self_collision=checker.self_collision,
        ignore_object_for_hand=checker.ignore_object_for_hand,
        T_world_base=checker.kinematics.T_world_base,
        dtype=dtype,
        device=device,
        backend="torch",
    )


def boxes_near(checker: CollisionChecker, x: torch.Tensor, reach: float | None) -> torch.Tensor | None:
    """Box indices [S, m] to compare each robot sphere column of x [K, S, 3] with: the m boxes
    nearest to the box around that sphere's K positions, m the most boxes any column comes
    within ``reach`` of (every box, in order, when ``reach`` is None; None without boxes).

    Conservative, O(K S + S Nb): a box left out of a column is >= ``reach`` from all its spheres."""
    nb = checker.world.n_boxes
    if not nb:
        return None
    S = x.shape[1]
    if reach is None:
        return torch.arange(nb, device=x.device).expand(S, nb)
    r = checker.sphere_radii[:, None]
    lo, hi = x.amin(0) - r, x.amax(0) + r  # [S, 3]
    ext = (checker.box_rotations.abs() @ checker.box_half_sizes[..., None])[..., 0]  # [Nb, 3]
    c = checker.box_centers
    gap = torch.maximum(c - ext - hi[:, None], lo[:, None] - c - ext).clamp(min=0.0).norm(dim=-1)
    m = max(1, int((gap < reach + checker.margin).sum(1).amax()))
    if m == nb:
        return torch.arange(nb, device=x.device).expand(S, nb)
    return gap.topk(m, dim=1, largest=False).indices


def world_distances(
    checker: CollisionChecker, x: torch.Tensor, reach: float | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Signed distances [K, S] of robot spheres x [K, S, 3] to the checker's world (boxes and
    object spheres, the checker's margin and object rule included) and the outward unit
    normals [K, S, 3] of the nearest item (the distances' gradients), in closed form.

    Agrees with ``CollisionChecker.signed_distances(x).sphere_world`` (tested); the normals are
    what autograd through it would give, without a graph. With ``reach`` only robot spheres
    within ``reach`` of the object's bounding sphere are compared with every object sphere
    (the others get the distance to that bounding sphere, a lower bound >= reach), and boxes
    that no sphere comes within ``reach`` of are left out: distances below ``reach`` are exact,
    larger ones are only known to be >= reach."""
    K, S, _ = x.shape
    r = checker.sphere_radii
    d = torch.full((K, S), 1e3, dtype=x.dtype, device=x.device)
    n = torch.zeros_like(x)
    n[..., 2] = 1.0
    boxes = boxes_near(checker, x, reach)  # [S, m]
    if boxes is not None:
        R = checker.box_rotations[boxes]  # [S, m, 3, 3]
        # the m box frames of each sphere: local = (x - c) R
        local = torch.einsum("ksi,smij->ksmj", x, R) - torch.einsum(
            "smi,smij->smj", checker.box_centers[boxes], R
        )
        q = local.abs() - checker.box_half_sizes[boxes]
        outside = q.clamp(min=0.0).norm(dim=-1)
        db = outside + q.amax(-1).clamp(max=0.0)  # [K, S, Nb]
        d_box, ib = db.min(-1)
        pick = ib[..., None, None].expand(K, S, 1, 3)
        loc = torch.gather(local, 2, pick)[:, :, 0]
        qb = torch.gather(q, 2, pick)[:, :, 0]
        sign = torch.where(loc < 0, -1.0, 1.0).to(x.dtype)
        qbp = qb.clamp(min=0.0)
        qn = qbp.norm(dim=-1, keepdim=True)
        face = torch.nn.functional.one_hot(qb.argmax(-1), 3).to(x.dtype)
        n_loc = sign * torch.where(qn > 1e-9, qbp / qn.clamp(min=1e-9), face)
        n = (R[torch.arange(S, device=x.device), ib] @ n_loc[..., None])[..., 0]
        d = d_box - r
    if checker.world.n_object_spheres:
        oc, orad = checker.obj_centers, checker.obj_radii
        checked = torch.ones(S, dtype=torch.bool, device=x.device)
        if checker.ignore_object_for_hand:
            checked = torch.as_tensor(~checker.hand_sphere_mask, device=x.device)
        c_b = oc.mean(0)  # a sphere around every object sphere
        r_b = ((oc - c_b).norm(dim=-1) + orad).amax()
        diff_b = x - c_b
        dist_b = diff_b.norm(dim=-1).clamp(min=1e-9)
        d_obj = dist_b - r_b - r  # a lower bound, [K, S]
        dir_obj = diff_b / dist_b[..., None]
        sel = checked.expand(K, S) & (True if reach is None else d_obj < reach)
        flat = sel.reshape(-1).nonzero()[:, 0]
        if flat.numel():
            xs = x.reshape(-1, 3)[flat]
            gap, io = (torch.cdist(xs, oc) - orad).min(-1)
            diff = xs - oc[io]
            dist = diff.norm(dim=-1).clamp(min=1e-9)
            d_obj = d_obj.reshape(-1).index_put((flat,), dist - orad[io] - r.repeat(K)[flat]).view(K, S)
            dir_obj = dir_obj.reshape(-1, 3).index_put((flat,), diff / dist[:, None]).view(K, S, 3)
        closer = checked & (d_obj < d)
        d = torch.where(closer, d_obj, d)
        n = torch.where(closer[..., None], dir_obj, n)
    return d - checker.margin, n


@dataclass(frozen=True)
class SelfPairs:
    """Each arm sphere against its nearest allowed self-collision partner (any robot sphere).

    Built from a checker's pair list; hand-vs-hand pairs are left out (the hand follows its
    joint-space targets; the checker's own verdict still covers them)."""

    arm: torch.Tensor  # [Sa] indices of the arm spheres that have an allowed partner
    offset: torch.Tensor  # [Sa, S] -(r_a + r_b) on allowed pairs, +inf elsewhere

    @classmethod
    def from_checker(
        cls, checker: CollisionChecker, dtype: torch.dtype, device: torch.device
    ) -> SelfPairs | None:
        """None when the checker ignores self collision or allows no pair (the robot's alone:
        made once per robot, dtype and device, `per_robot`)."""
        key = ("self_pairs", checker.self_collision, str(dtype), str(device))
        return per_robot(checker.robot, key, lambda: cls._make(checker, dtype, device))

    @classmethod
    def _make(cls, checker: CollisionChecker, dtype: torch.dtype, device: torch.device) -> SelfPairs | None:
        if not checker.self_collision or not len(checker.self_pairs):
            return None
        pairs = checker.self_pairs.cpu().numpy()
        r = checker.robot.collision_spheres.radii
        off = np.full((len(r), len(r)), np.inf)
        off[pairs[:, 0], pairs[:, 1]] = -(r[pairs[:, 0]] + r[pairs[:, 1]])
        off[pairs[:, 1], pairs[:, 0]] = off[pairs[:, 0], pairs[:, 1]]
        arm = np.flatnonzero(~checker.hand_sphere_mask & np.isfinite(off).any(1))
        if arm.size == 0:
            return None
        return cls(
            torch.as_tensor(arm, device=device),
            torch.as_tensor(off[arm], device=device).to(dtype),
        )

    def __len__(self) -> int:
        return int(self.arm.numel())

    def nearest(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Robot spheres x [N, S, 3] -> (signed distance [N, Sa] of each arm sphere to its
        nearest allowed partner, the partner's index [N, Sa], and the unit direction from the
        partner to the arm sphere [N, Sa, 3])."""
        xa = x.index_select(1, self.arm)
        d, partner = (torch.cdist(xa, x) + self.offset).min(-1)
        xb = torch.gather(x, 1, partner[..., None].expand(-1, -1, 3))
        n_ab = xa - xb
        n_ab = n_ab / n_ab.norm(dim=-1, keepdim=True).clamp(min=1e-9)
        return d.clamp(max=1e3), partner, n_ab
