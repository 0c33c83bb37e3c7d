"""`CollisionChecker`: sphere-based collision checking of the robot against a `WorldModel`.

The checker holds the world and the robot's spheres as tensors and answers tensor callers
(and CUDA) with them; numpy callers on a CPU get their verdicts from the compiled kernels of
`fpte.planning.collision.cpu` (see `fpte.planning.backend` for the rule).

Every robot collision sphere (`RobotModel.collision_spheres`, placed by `TorchKinematics`) is
tested against the world boxes (exact signed distance to an oriented box minus the radius), the
object spheres (centre distance minus both radii) and, for self-collision, against the other
robot spheres of an *allowed pair list* fixed at construction. Everything is batched over B
configurations and differentiable, so trajectory optimisers can use the same code as the
yes/no check used by sampling planners.

Sign convention: a distance is > 0 when apart, < 0 when penetrating. ``margin`` inflates every
robot sphere against the world (boxes and object), not against itself.

Self-collision pairs. A sphere pair (a, b) is checked only if all of these hold:

1. the bodies differ and are not welded together (``body_weldid``: bodies joined without a
   joint, e.g. a finger's base on the palm, count as one rigid body);
2. neither rigid body is the direct parent of the other (MuJoCo's ``filterparent`` rule), so
   a finger's first link is never checked against the palm it hangs from;
3. the body pair is not in ``robot.excluded_pairs`` (structural contacts);
4. the two spheres do not already overlap at ``robot.q_home`` or at the zero configuration
   (clipped to the joint limits): such overlaps are artefacts of the sphere approximation.

Accuracy: box and sphere distances are exact for the spheres; the spheres themselves are the
approximation. Sphere chains along a capsule dip inside it between centres (up to ~9 mm on
the LBR4's first link at ``sphere_spacing = 1``), box geoms are over-covered; use ``margin``
(e.g. 0.01) where a planner must never graze.

Numpy callers on a CPU get the verdicts (`in_collision`, `in_collision_path`) from the compiled
kernels of `fpte.planning.collision.cpu` (the same rules in float64, with exact body-level bounds); tensors
stay here.

Size: over 500 lines because one collision core: the yes/no checks, signed distances and the
certified path check share the sphere tables and lever arms.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import overload

import mujoco
import numpy as np
import torch

from fpte.errors import ConfigError, NonFiniteError, ShapeError
from fpte.planning.backend import resolve_backend
from fpte.planning.collision.cpu import FusedChecker
from fpte.planning.collision.per_robot import per_robot
from fpte.planning.world_model import WorldModel
from fpte.robot.core import robot_core
from fpte.robot.robot_model import RobotModel
from fpte.robot.self_collision import allowed_self_pairs
from fpte.robot.self_pairs import SelfPairTable


def _no_autograd(numpy_caller: bool) -> torch.autograd.grad_mode.no_grad | torch.inference_mode:
    """The autograd-free context for a checker entry point. A numpy caller gets its results as
    numpy copies, so the cheaper inference mode is safe (same kernels, same bits, less per-op
    overhead); a tensor caller may feed the result to autograd later, so it gets ``no_grad``."""
    return torch.inference_mode() if numpy_caller else torch.no_grad()


_CHUNK_ROWS = 4096  # robot spheres per block of the nearest-object search
_CHUNK_CONFIGS = 64  # configurations per block of the self-collision table
_MM = "use_mm_for_euclid_dist"  # |a|^2 + |b|^2 - 2ab: fast, ~1e-5 m off near contact in float32
_BOUND_SLACK = 1e-5  # m: what the certified path bounds allow for float32 rounding


@dataclass(frozen=True)
class SignedDistances:
    """Signed distances for B configurations (+inf where there is nothing to hit)."""

    world_min: torch.Tensor  # [B] min over robot spheres and world items, margin included
    self_min: torch.Tensor  # [B] min over the allowed self-collision pairs
    sphere_world: torch.Tensor  # [B, S] per robot sphere, min over the world


def check_tensor(x: torch.Tensor, shape: tuple[int | None, ...], name: str) -> None:
    """Raise ShapeError / NonFiniteError unless x is a tensor of ``shape`` (None = any)."""
    if not isinstance(x, torch.Tensor):
        raise ShapeError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")
    if x.ndim != len(shape) or any(w is not None and g != w for g, w in zip(x.shape, shape, strict=True)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ShapeError(f"{name}: expected shape {want}, got {tuple(x.shape)}")
    if not bool(torch.isfinite(x).all()):
        raise NonFiniteError(f"{name}: holds NaN or infinite values")


def box_signed_distance(
    points: torch.Tensor, centers: torch.Tensor, rotations: torch.Tensor, half_sizes: torch.Tensor
) -> torch.Tensor:
    """Exact signed distance of points [..., 3] to Nb oriented boxes -> [..., Nb].

    ``rotations`` [Nb,3,3] is R_world_box; differentiable everywhere except on the medial
    surfaces of the box (where any subgradient is returned)."""
    nb = centers.shape[0]
    R_cat = rotations.permute(1, 0, 2).reshape(3, 3 * nb)  # x @ R_k = R_k^T x for every box
    local = (points.reshape(-1, 3) @ R_cat).reshape(*points.shape[:-1], nb, 3)
    local = local - (centers[:, None, :] @ rotations)[:, 0]
    q = local.abs() - half_sizes
    qp = q.clamp(min=0.0)
    n2 = (qp * qp).sum(-1)
    pos = n2 > 0
    outside = torch.where(pos, torch.where(pos, n2, torch.ones_like(n2)).sqrt(), torch.zeros_like(n2))
    return outside + q.amax(-1).clamp(max=0.0)


def _per_robot(robot: RobotModel, key: str, make: Callable[[], np.ndarray]) -> np.ndarray:
    """A read-only array derived from the robot alone (`per_robot`)."""

    def frozen() -> np.ndarray:
        arr = np.array(make())
        arr.flags.writeable = False
        return arr

    return per_robot(robot, key, frozen)


PATH_RESOLUTION_RAD = 0.002  # segments moving less than this are checked at their endpoints


def sphere_lever_arms(robot: RobotModel) -> np.ndarray:
    """[J, S] upper bounds on the distance from joint j's axis to the centre of robot sphere s,
    over all configurations (0 where joint j does not move sphere s).

    By the triangle inequality along the kinematic chain: |anchor -> first child| + the body
    offsets below it + the sphere's offset in its body. A joint-space segment dq then moves
    sphere s by at most ``sum_j |dq_j| L[j, s]`` (hinge joints)."""
    m = robot.mj_model
    spheres = robot.collision_spheres
    J, S = robot.n_joints, len(spheres)
    out = np.zeros((J, S))
    for j, jname in enumerate(robot.joint_names):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jname)
        jbody, anchor = int(m.jnt_bodyid[jid]), np.asarray(m.jnt_pos[jid], dtype=float)
        for s, bname in enumerate(spheres.bodies):
            chain = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, bname)]
            while chain[-1] != jbody and chain[-1] > 0:
                chain.append(int(m.body_parentid[chain[-1]]))
            if chain[-1] != jbody:
                continue  # joint j is not above sphere s
            chain = chain[::-1]  # jbody ... sphere's body
            if len(chain) == 1:
                out[j, s] = np.linalg.norm(spheres.centers_body[s] - anchor)
                continue
            length = np.linalg.norm(m.body_pos[chain[1]] - anchor)
            length += sum(np.linalg.norm(m.body_pos[b]) for b in chain[2:])
            out[j, s] = length + np.linalg.norm(spheres.centers_body[s])
    return out


class CollisionChecker:
    """Robot-vs-world and self collision for batches of configurations."""

    def __init__(
        self,
        robot: RobotModel,
        world: WorldModel,
        margin: float = 0.0,
        self_collision: bool = True,
        ignore_object_for_hand: bool = False,
        T_world_base: np.ndarray | None = None,
        dtype: torch.dtype = torch.float32,
        device: str | torch.device = "cpu",
        backend: str = "auto",
    ) -> None:
        """``backend`` answers numpy callers: ``"auto"`` by the rule of `fpte.planning.backend`
        (the compiled kernels on a CPU), ``"cpu"`` or ``"torch"`` (this checker's tensors)."""
        if not np.isfinite(margin):
            raise ConfigError(f"margin must be finite, got {margin}")
        self.robot, self.world, self.margin = robot, world, float(margin)
        self.self_collision, self.ignore_object_for_hand = self_collision, ignore_object_for_hand
        self.dtype, self.device = dtype, torch.device(device)
        self.backend, _ = resolve_backend(backend, str(self.device))
        self.core = robot_core(robot, T_world_base)
        self.kinematics = self.core.torch(dtype, self.device)
        t = self._t
        self.sphere_radii = t(robot.collision_spheres.radii)
        self.box_centers, self.box_rotations = t(world.box_centers), t(world.box_rotations)
        self.box_half_sizes = t(world.box_half_sizes)
        self.obj_centers, self.obj_radii = (
            t(world.object_spheres_centers),
            t(world.object_spheres_radii),
        )
        m = robot.mj_model
        bid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in robot.collision_spheres.bodies]
        self.sphere_body_ids = np.array(bid, dtype=np.int64)
        hand = _subtree(m, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.hand_root_body))
        self.hand_sphere_mask = np.isin(self.sphere_body_ids, hand)  # [S]
        idx = np.flatnonzero(
            ~self.hand_sphere_mask if ignore_object_for_hand else np.ones_like(self.hand_sphere_mask)
        )
        self._obj_checked = torch.as_tensor(idx, device=self.device)
        self._obj_checked_mask = torch.zeros(len(self.hand_sphere_mask), dtype=torch.bool, device=self.device)
        self._obj_checked_mask[self._obj_checked] = True
        oc, orad = world.object_spheres_centers, world.object_spheres_radii
        mid = oc.mean(0) if len(oc) else np.zeros(3)
        self._obj_bound_center = t(mid)  # a sphere enclosing every object sphere
        self._obj_bound_radius = float(np.max(np.linalg.norm(oc - mid, axis=1) + orad)) if len(oc) else 0.0
        equal = len(orad) > 0 and bool(np.all(orad == orad[0]))
        self._obj_aug = t(np.vstack([-2.0 * oc.T, (oc * oc).sum(1)])) if equal else None  # [4, No]
        pairs = allowed_self_pairs(robot)
        self.self_pairs = torch.as_tensor(pairs.copy(), device=self.device)  # [P, 2] sphere indices
        # [S, S] offset added to centre distances: -(r_a + r_b) on allowed pairs, +inf elsewhere
        # (one dense cdist is ~8x faster on CPU than gathering the P pairs)
        r = robot.collision_spheres.radii
        off = np.full((len(r), len(r)), np.inf)
        off[pairs[:, 0], pairs[:, 1]] = -(r[pairs[:, 0]] + r[pairs[:, 1]])
        self._self_offset = t(off)
        lever = _per_robot(robot, "lever_arms", lambda: sphere_lever_arms(robot))
        self._lever = t(lever)  # [J, S]
        self._lever_np = np.ascontiguousarray(lever, dtype=np.float64)
        # the pairs grouped by body pair, for the verdicts and the path check (`self_pairs.py`);
        # its per-pair sweep levers [J, P] count only the joints that move one sphere and not
        # the other (the joints above both carry the pair rigidly)
        spheres = robot.collision_spheres
        self._pair_table = per_robot(
            robot,
            ("self_pair_table", self_collision, str(self.dtype), str(self.device)),
            lambda: SelfPairTable(
                pairs if self_collision else pairs[:0],
                self.sphere_body_ids,
                spheres.centers_body,
                r,
                lever,
                self.dtype,
                self.device,
            ),
        )
        self._lever_pairs = self._pair_table.lever

    def _t(self, x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.array(x, dtype=np.float64), device=self.device).to(self.dtype)

    @functools.cached_property
    def fused(self) -> FusedChecker | None:
        """The compiled verdicts of this checker (`collision.cpu`), used for numpy inputs
        on a CPU when numba is installed; None otherwise."""
        if self.backend != "cpu" or not self.core.compiled:
            return None
        return FusedChecker.from_checker(self)

    # ----------------------------------------------------------------- distances
    def signed_distances(self, spheres: torch.Tensor) -> SignedDistances:
        """spheres [B, S, 3] (robot sphere centres, world frame) -> SignedDistances (exact)."""
        x = self._as_spheres(spheres)
        d_sph = self._sphere_world(x, prefilter=False)
        return SignedDistances(world_min=d_sph.amin(-1), self_min=self._self_min(x), sphere_world=d_sph)

    def _as_spheres(self, spheres: torch.Tensor) -> torch.Tensor:
        check_tensor(spheres, (None, len(self.sphere_radii), 3), "spheres")
        return spheres.to(device=self.device, dtype=self.dtype)

    def _sphere_world(self, x: torch.Tensor, prefilter: bool) -> torch.Tensor:
        """[B, S] min signed distance of each robot sphere to the world, margin included.

        With ``prefilter`` the distance to the object is exact only where the sphere is within
        ``margin`` of the object's bounding sphere (a lower bound elsewhere): the sign, all a
        yes/no check needs, is unchanged."""
        B, S = x.shape[:2]
        d_sph = torch.full((B, S), float("inf"), dtype=self.dtype, device=self.device)
        if self.world.n_boxes:
            d_box = box_signed_distance(x, self.box_centers, self.box_rotations, self.box_half_sizes)
            d_sph = torch.minimum(d_sph, d_box.amin(-1) - self.sphere_radii)
        d_obj = self._object_min(x, prefilter)
        if d_obj is not None:
            k = self._obj_checked
            d_sph = d_sph.index_copy(1, k, torch.minimum(d_sph[:, k], d_obj))
        return d_sph - self.margin

    # The big [B, S, No] and [B, S, S] distance tables are built without autograd (and with the
    # fast matrix-product form of cdist, ~1e-5 m off in float32); only the entries that decide
    # the result (nearest object sphere, closest or active self pairs) are recomputed exactly
    # with gradients. Values and gradients equal those of the dense expression (autograd of a
    # min flows to its argmin anyway) at a fraction of the cost.

    def _self_table(self, x: torch.Tensor) -> torch.Tensor:
        """[B, S, S] approximate pair distances (no gradient); +inf off the allowed list."""
        with torch.no_grad():
            return torch.cdist(x.detach(), x.detach(), compute_mode=_MM) + self._self_offset

    def _self_min(self, x: torch.Tensor) -> torch.Tensor:
        """x [B, S, 3] -> [B] min signed distance over the allowed self pairs, exact everywhere
        (at the pair the fast table finds closest; +inf without pairs), one table per block."""
        B, S = x.shape[:2]
        if not (self.self_collision and len(self.self_pairs)):
            return torch.full((B,), float("inf"), dtype=self.dtype, device=self.device)
        flat = [
            self._self_table(x[k : k + _CHUNK_CONFIGS]).flatten(1).min(-1).indices
            for k in range(0, B, _CHUNK_CONFIGS)
        ]
        idx = torch.cat(flat)
        b = torch.arange(B, device=self.device)
        return self._pair_distances(x, b, idx // S, idx % S)

    def _self_below(self, x: torch.Tensor, tau: float) -> torch.Tensor:
        """[B] min over the allowed self pairs, exact where below ``tau`` (a lower bound >= tau
        elsewhere), computed only for the body pairs whose bound says they may be that close."""
        return self._pair_table.min_below(x, tau)

    def _self_active(self, x: torch.Tensor, eta: float) -> tuple[torch.Tensor, ...]:
        """(b, i, j) of the allowed pairs closer than eta (approximately; no gradient)."""
        parts = []
        for k in range(0, x.shape[0], _CHUNK_CONFIGS):
            table = self._self_table(x[k : k + _CHUNK_CONFIGS])
            rows = (table.flatten(1).amin(-1) < eta).nonzero()[:, 0]
            if len(rows):
                b, i, j = (table[rows] < eta).nonzero(as_tuple=True)
                parts.append(torch.stack([rows[b] + k, i, j]))
        if not parts:
            return tuple(torch.zeros(0, dtype=torch.long, device=self.device) for _ in range(3))
        return tuple(torch.cat(parts, 1))

    def _pair_distances(
        self, x: torch.Tensor, b: torch.Tensor, i: torch.Tensor, j: torch.Tensor
    ) -> torch.Tensor:
        diff = x[b, i] - x[b, j]
        dist = (diff * diff).sum(-1).clamp(min=1e-18).sqrt()
        return dist - self.sphere_radii[i] - self.sphere_radii[j]

    def _object_min(self, x: torch.Tensor, prefilter: bool = False) -> torch.Tensor | None:
        """[B, S'] distance of each checked robot sphere to its nearest object sphere (no margin);
        None when there is no object or every sphere ignores it.

        With ``prefilter`` (verdicts only) the distance is exact where the sphere is within
        ``margin`` of the object's bounding sphere, and a lower bound elsewhere."""
        if not self.world.n_object_spheres or not len(self._obj_checked):
            return None
        xs = x[:, self._obj_checked]  # [B, S', 3]
        r = self.sphere_radii[self._obj_checked]
        if prefilter:
            with torch.no_grad():
                out = (xs - self._obj_bound_center).norm(dim=-1) - self._obj_bound_radius - r
                near = out < self.margin
                if bool(near.any()):
                    out[near] = self._nearest_object(xs[near]) - r.expand_as(out)[near]
            return out
        return self._nearest_object(xs) - r

    def _nearest_object(self, xs: torch.Tensor) -> torch.Tensor:
        """xs [..., 3] -> [...] exact distance to the nearest object sphere's surface."""
        with torch.no_grad():
            flat = xs.detach().reshape(-1, 3)
            idx = []
            for k in range(0, flat.shape[0], _CHUNK_ROWS):  # chunks stay in cache: ~3x faster
                f = flat[k : k + _CHUNK_ROWS]
                if self._obj_aug is not None:  # equal radii: argmin |x - c|^2 = argmin |c|^2 - 2 x.c
                    score = torch.addmm(self._obj_aug[3], f, self._obj_aug[:3])
                else:
                    score = torch.cdist(f, self.obj_centers, compute_mode=_MM) - self.obj_radii
                idx.append(score.min(-1).indices)
            nearest = torch.cat(idx).reshape(xs.shape[:-1])
        diff = xs - self.obj_centers[nearest]
        return (diff * diff).sum(-1).clamp(min=1e-18).sqrt() - self.obj_radii[nearest]

    def collision_cost(
        self,
        spheres: torch.Tensor,
        activation_distance: float = 0.02,
        self_activation_distance: float = 0.0,
    ) -> torch.Tensor:
        """Smooth (C1) penalty [B]: sum of squared hinges max(0, eta - d)^2 over

        * every (robot sphere, box) pair, with eta = activation_distance (margin included);
        * every robot sphere's nearest object sphere (nearest only, so the cost does not grow
          with the cloud's density), same eta;
        * every allowed self pair, with eta = self_activation_distance.
        Zero when everything is farther than its activation distance."""
        x = self._as_spheres(spheres)
        B = x.shape[0]
        eta = activation_distance + self.margin
        cost = torch.zeros(B, dtype=self.dtype, device=self.device)
        if self.world.n_boxes:
            d_box = box_signed_distance(x, self.box_centers, self.box_rotations, self.box_half_sizes)
            cost = cost + ((eta - (d_box - self.sphere_radii[:, None])).clamp(min=0) ** 2).sum((1, 2))
        d_obj = self._object_min(x)
        if d_obj is not None:
            cost = cost + ((eta - d_obj).clamp(min=0) ** 2).sum(-1)
        if self.self_collision and len(self.self_pairs):
            b, i, j = self._self_active(x, self_activation_distance)
            hinge = (self_activation_distance - self._pair_distances(x, b, i, j)).clamp(min=0) ** 2
            cost = cost.index_add(0, b, hinge)
        return cost

    # ----------------------------------------------------------------- verdicts
    @overload
    def in_collision(self, q: np.ndarray) -> np.ndarray: ...
    @overload
    def in_collision(self, q: torch.Tensor) -> torch.Tensor: ...
    def in_collision(self, q: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
        """q [B, J] -> bool [B], True where the robot hits the world or itself.

        Returns a numpy array for a numpy input, a tensor (on this device) for a tensor."""
        is_np = not isinstance(q, torch.Tensor)
        if is_np and self.fused is not None:
            return self.fused.in_collision(self._as_np(q, 2))
        qt = self._as_q(q, 2)
        with _no_autograd(is_np):
            out = self._verdict(qt)
        return out.cpu().numpy() if is_np else out

    def clearance(self, q: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
        """q [B, J] -> [B] a lower bound on the robot's distance to the world and to itself
        (margin included; negative in collision). Exact wherever it is below the margin."""
        is_np = not isinstance(q, torch.Tensor)
        with _no_autograd(is_np):
            d_world, d_self = self._clearances(self._as_q(q, 2))
            out = torch.minimum(d_world, d_self)
        return out.cpu().numpy() if is_np else out

    def _clearances(self, q: torch.Tensor, chunk: int = 4096) -> tuple[torch.Tensor, torch.Tensor]:
        """q [B, J] -> (world [B], self [B]) lower bounds (exact below the margin)."""
        world, self_ = [], []
        for k in range(0, q.shape[0], chunk):
            x = self.kinematics.forward(q[k : k + chunk]).spheres
            world.append(self._sphere_world(x, prefilter=True).amin(-1))
            self_.append(self._self_below(x, self.margin))
        if not world:
            empty = torch.zeros(0, dtype=self.dtype, device=self.device)
            return empty, empty
        return torch.cat(world), torch.cat(self_)

    def sweep_bound(self, steps: torch.Tensor) -> torch.Tensor:
        """steps [..., J] joint-space segments -> [..., S]: the most each robot sphere centre
        moves along the straight-line interpolation (see `sphere_lever_arms`)."""
        return steps.abs().to(self.dtype) @ self._lever

    @overload
    def in_collision_path(self, qs: np.ndarray, substeps: int = ...) -> np.ndarray: ...
    @overload
    def in_collision_path(self, qs: torch.Tensor, substeps: int = ...) -> torch.Tensor: ...
    def in_collision_path(
        self, qs: np.ndarray | torch.Tensor, substeps: int = 4
    ) -> np.ndarray | torch.Tensor:
        """qs [B, T, J] waypoints -> bool [B]: True if any waypoint or any of ``substeps - 1``
        linearly interpolated configurations between consecutive waypoints collides.

        Work that cannot change the verdict is skipped: the waypoints' clearances are computed
        first, per robot sphere and per self pair, and a segment along which no sphere (pair)
        can move farther than its two end clearances add up to (`sweep_bound`, and the pair
        levers for self pairs) is free along its whole length, so its in-between samples are
        not checked; neither are those of segments shorter than PATH_RESOLUTION_RAD or of
        trajectories already found colliding at a waypoint. The samples of the other segments
        test only what the ends do not certify: the world for the uncertified spheres, self
        collision where the pairs are not certified."""
        if substeps < 1:
            raise ConfigError(f"substeps must be >= 1, got {substeps}")
        is_np = not isinstance(qs, torch.Tensor)
        if is_np and self.fused is not None:
            return self.fused.in_collision_path(self._as_np(qs, 3), substeps, PATH_RESOLUTION_RAD)
        qt = self._as_q(qs, 3)
        B, T, J = qt.shape
        rows = max(1, 1024 // T)  # trajectories per block
        with _no_autograd(is_np):
            out = torch.cat([self._path_hits(qt[k : k + rows], substeps) for k in range(0, B, rows)])
        return out.cpu().numpy() if is_np else out

    def _path_hits(self, qt: torch.Tensor, substeps: int) -> torch.Tensor:
        """qt [b, T, J] -> bool [b], the verdict of `in_collision_path` for a block."""
        b, T, J = qt.shape
        step = qt[:, 1:] - qt[:, :-1]  # [b, T-1, J]
        # a waypoint that repeats the one before it (a held terminal state) is computed once
        first = torch.ones(b, T, dtype=torch.bool, device=self.device)
        first[:, 1:] = step.abs().amax(-1) > 1e-12
        x = self.kinematics.forward(qt[first]).spheres  # [n, S, 3], n unique waypoints
        row = first.reshape(-1).cumsum(0).view(b, T) - 1  # row in x of each new waypoint
        src = torch.where(first, torch.arange(T, device=self.device), 0).cummax(-1).values
        row = row.gather(1, src)  # [b, T] row in x of every waypoint
        d_world = self._sphere_world(x, prefilter=True)[row]  # [b, T, S] lower bounds
        d_self = self._self_below(x, 0.0)
        out = (d_world.amin(-1) < 0).any(-1) | (d_self[row] < 0).any(-1)
        if T == 1 or substeps == 1:
            return out
        # the segments whose in-between samples can change the verdict
        todo = (step.abs().amax(-1) > PATH_RESOLUTION_RAD) & ~out[:, None]
        if not bool(todo.any()):
            return out
        k, i = todo.nonzero(as_tuple=True)
        # certified free: the end clearances add up to more than the most the sphere (pair)
        # can move along the segment; per sphere for the world, for all pairs at once for self
        world_ok = d_world[k, i] + d_world[k, i + 1] > self.sweep_bound(step[k, i])  # [n, S]
        self_ok = self._pair_table.segments_free(x, row[k, i], row[k, i + 1], step[k, i], _BOUND_SLACK)
        need = ~world_ok.all(-1) | ~self_ok
        if not bool(need.any()):
            return out
        # sample the rest, testing only what the ends did not certify: the uncertified spheres
        # against the world, the self pairs only where they were not certified
        k, i, world_ok, self_ok = k[need], i[need], world_ok[need], self_ok[need]
        n, m = len(k), substeps - 1
        u = torch.arange(1, substeps, dtype=self.dtype, device=self.device) / substeps
        inner = qt[k, i][:, None] + u[:, None] * step[k, i][:, None]  # [n, m, J]
        xs = self.kinematics.forward(inner.reshape(-1, J)).spheres.view(n, m, -1, 3)
        hit = torch.zeros(n, dtype=torch.bool, device=self.device)
        sn, ss = (~world_ok).nonzero(as_tuple=True)
        if len(sn):
            d = self._point_world(xs[sn, :, ss].reshape(-1, 3), ss.repeat_interleave(m))
            hit = hit.index_fill(0, sn[(d.view(-1, m) < 0).any(-1)], True)
        rs = (~self_ok).nonzero()[:, 0]
        if len(rs):
            d = self._self_below(xs[rs].reshape(len(rs) * m, -1, 3), 0.0).view(-1, m)
            hit = hit.index_fill(0, rs[(d < 0).any(-1)], True)
        return out.index_fill(0, k[hit], True)

    def _point_world(self, pts: torch.Tensor, sph: torch.Tensor) -> torch.Tensor:
        """pts [p, 3] centres of the robot spheres sph [p] -> [p] their signed distances to the
        world, margin included: `_sphere_world` with ``prefilter`` sphere by sphere (exact where
        below the margin, a lower bound elsewhere)."""
        r = self.sphere_radii[sph]
        d = torch.full_like(r, float("inf"))
        if self.world.n_boxes:
            box = box_signed_distance(pts, self.box_centers, self.box_rotations, self.box_half_sizes)
            d = box.amin(-1) - r
        if self.world.n_object_spheres and len(self._obj_checked):
            checked = self._obj_checked_mask[sph]
            obj = (pts - self._obj_bound_center).norm(dim=-1) - self._obj_bound_radius - r
            near = checked & (obj < self.margin)
            if bool(near.any()):
                obj[near] = self._nearest_object(pts[near]) - r[near]
            d = torch.where(checked, torch.minimum(d, obj), d)
        return d - self.margin

    def clear_prefix(
        self, qs: np.ndarray, clearance: float, compiled: bool | None = None, max_split: int = 1
    ) -> np.ndarray:
        """qs [B, T, J] -> [B] ints: the last waypoint index up to which each path stays at
        least ``clearance`` (beyond the margin) from the world (self collision not counted),
        waypoints and the segments between them (certified by `sweep_bound`); 0 when even
        the first segment comes closer. A sphere that starts closer than ``clearance`` (the
        arm's base on its pedestal) is held to its starting distance instead.

        ``compiled`` (default: where `fused` exists) answers with the compiled kernel, the same
        test in float64 that stops at a path's first failing waypoint; False: the tensors.
        ``max_split`` > 1 (compiled only): a segment
        the whole-segment bound does not certify is cut into up to that many pieces, each
        certified the same way (`collision.cpu.clear_prefix_kernel`): the same guarantee, a
        longer prefix. The bound alone is loose for the fast first segments of a plan
        (~12 cm for a fingertip that moves 0.6 cm), so without pieces the data engine's
        prefixes ended after 0-5 of ~85 waypoints."""
        if not np.isfinite(clearance) or clearance < 0:
            raise ConfigError(f"clearance must be a finite number >= 0, got {clearance}")
        if (compiled is None or compiled) and self.fused is not None and not isinstance(qs, torch.Tensor):
            return self.fused.clear_prefix(self._as_np(qs, 3), clearance, self._lever_np, max_split)
        qt = self._as_q(qs, 3)
        if max_split != 1:
            raise ConfigError(
                "clear_prefix: max_split > 1 needs the compiled kernel (numba, numpy input, CPU)"
            )
        B, T, J = qt.shape
        rows = max(1, 1024 // T)
        out = []
        with torch.inference_mode():  # numpy out
            for k in range(0, B, rows):
                q = qt[k : k + rows]
                x = self.kinematics.forward(q.reshape(-1, J)).spheres
                d = self._sphere_world(x, prefilter=True).view(len(q), T, -1)
                d = d - torch.minimum(d[:, :1], torch.full_like(d[:, :1], clearance))
                ok = torch.ones(len(q), T, dtype=torch.bool, device=self.device)
                ok[:, 0] = d[:, 0].amin(-1) >= 0
                if T > 1:
                    sweep = self.sweep_bound(q[:, 1:] - q[:, :-1])
                    ok[:, 1:] = (d[:, 1:].amin(-1) >= 0) & (d[:, :-1] + d[:, 1:] > sweep).all(-1)
                # index of the last waypoint of the leading run of ok ones
                run = ok.to(torch.long).cumprod(-1).sum(-1)
                out.append((run - 1).clamp(min=0))
        return torch.cat(out).cpu().numpy()

    def _as_np(self, q: object, ndim: int) -> np.ndarray:
        """A numpy input for the compiled kernels as float64, validated as `_as_q` validates
        (the same errors), without a detour through a tensor."""
        J = self.robot.n_joints
        try:
            arr = np.asarray(q, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ShapeError(f"q: cannot convert to an array ({exc})") from exc
        if arr.ndim != ndim or arr.shape[-1] != J:
            want = "(" + ", ".join(["*"] * (ndim - 1) + [str(J)]) + ")"
            raise ShapeError(f"q: expected shape {want}, got {tuple(arr.shape)}")
        if not np.isfinite(arr).all():
            raise NonFiniteError("q: holds NaN or infinite values")
        return arr

    def _as_q(self, q: np.ndarray | torch.Tensor, ndim: int) -> torch.Tensor:
        J = self.robot.n_joints
        shape = (None,) * (ndim - 1) + (J,)
        if not isinstance(q, torch.Tensor):
            try:
                q = torch.as_tensor(np.asarray(q, dtype=np.float64))
            except (TypeError, ValueError) as exc:
                raise ShapeError(f"q: cannot convert to an array ({exc})") from exc
        check_tensor(q, shape, "q")
        return q.to(device=self.device, dtype=self.dtype)

    def _verdict(self, q: torch.Tensor, chunk: int = 4096) -> torch.Tensor:
        outs = []
        for k in range(0, q.shape[0], chunk):
            x = self.kinematics.forward(q[k : k + chunk]).spheres
            outs.append((self._sphere_world(x, prefilter=True).amin(-1) < 0) | (self._self_below(x, 0.0) < 0))
        if not outs:
            return torch.zeros(0, dtype=torch.bool, device=self.device)
        return torch.cat(outs)


def _subtree(m: mujoco.MjModel, root: int) -> np.ndarray:
    """Body ids of root and all its descendants."""
    ids = {root}
    for b in range(root + 1, m.nbody):  # MuJoCo orders parents before children
        if int(m.body_parentid[b]) in ids:
            ids.add(b)
    return np.array(sorted(ids), dtype=np.int64)
