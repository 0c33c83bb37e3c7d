"""Body-level bounds that prune the robot's self-collision pairs, exactly.

The robot's allowed self pairs (`CollisionChecker.self_pairs`, ~10,500 sphere pairs on the
LBR4 + Allegro) group into ~250 *body pairs*. Every body's spheres lie within a radius ``R_b``
of one of them, its *anchor* (distances inside a rigid body are constant), so

    |c_i - c_j| - r_i - r_j  >=  |a_b - a_b'| - R_b - R_b'      for sphere i on b, j on b'.

One distance per body pair is therefore a lower bound for all of its sphere pairs. A yes/no
check computes the exact sphere-pair distances only for the body pairs whose bound is below
the threshold it cares about (about 23 of 244 along a typical fabrics trajectory); the answer
is exact wherever the true minimum is below that threshold and a lower bound above it.

Along a joint-space segment the bound is certified the same way as a sphere pair: the anchors'
distance changes by at most the joints that move one body and not the other times their lever
arms (`sphere_lever_arms`), so a body pair whose end bounds add up to more than that cannot
touch on the way.
"""

from __future__ import annotations

import numpy as np
import torch

_CHUNK = 256  # configurations per block of exact pair distances
_BOUND_SLACK = 1e-6  # m: float32 rounding of the bounds and distances


class SelfPairTable:
    """The allowed sphere pairs [P, 2] of a robot, grouped by body pair, on one device."""

    def __init__(
        self,
        pairs: np.ndarray,
        body_of_sphere: np.ndarray,
        centers_body: np.ndarray,
        radii: np.ndarray,
        lever: np.ndarray,
        dtype: torch.dtype,
        device: torch.device,
    ) -> None:
        """``pairs`` [P, 2] sphere indices, ``body_of_sphere`` [S] body ids, ``centers_body``
        [S, 3] sphere centres in their bodies, ``radii`` [S], ``lever`` [J, S] lever arms."""
        t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64), device=device).to(dtype)  # noqa: E731
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        self.n_pairs = len(pairs)
        anchor: dict[int, int] = {}
        reach: dict[int, float] = {}
        for b in np.unique(body_of_sphere):
            own = np.flatnonzero(body_of_sphere == b)
            d = np.linalg.norm(centers_body[own][:, None] - centers_body[own][None], axis=-1) + radii[own]
            best = int(np.argmin(d.max(1)))  # the sphere whose enclosing radius is smallest
            anchor[int(b)], reach[int(b)] = int(own[best]), float(d[best].max())
        bi, bj = body_of_sphere[pairs[:, 0]], body_of_sphere[pairs[:, 1]]
        key = np.stack([np.minimum(bi, bj), np.maximum(bi, bj)], 1)
        body_pairs, pair_bp = np.unique(key, axis=0, return_inverse=True) if len(key) else (key, key[:, 0])
        self.n_body_pairs = len(body_pairs)
        ai = np.array([anchor[int(b)] for b in body_pairs[:, 0]], dtype=np.int64)
        aj = np.array([anchor[int(b)] for b in body_pairs[:, 1]], dtype=np.int64)
        self._ai, self._aj = torch.as_tensor(ai, device=device), torch.as_tensor(aj, device=device)
        self._reach = t([reach[int(a)] + reach[int(b)] for a, b in body_pairs])  # [BP]
        self.pair_body_pair = torch.as_tensor(np.asarray(pair_bp).reshape(-1), device=device)  # [P]
        self.i = torch.as_tensor(pairs[:, 0].copy(), device=device)
        self.j = torch.as_tensor(pairs[:, 1].copy(), device=device)
        self.radius_sum = t(radii[pairs[:, 0]] + radii[pairs[:, 1]])  # [P]
        # a distance changes only through the joints that move one end and not the other
        moves = lever > 0
        self.lever = t(_relative_lever(lever, moves, pairs[:, 0], pairs[:, 1]))  # [J, P]
        self.body_lever = t(_relative_lever(lever, moves, ai, aj))  # [J, BP]

    # ------------------------------------------------------------------ distances
    # Both gather whole sphere rows of x^T [S, 3, B] (contiguous copies): gathering along
    # dim 1 of x [B, S, 3] is ~10x slower on CPU.

    def bounds(self, x: torch.Tensor) -> torch.Tensor:
        """Robot spheres x [B, S, 3] -> [B, BP] lower bounds of every body pair's sphere pairs."""
        xt = x.permute(1, 2, 0).contiguous()
        d = xt.index_select(0, self._ai) - xt.index_select(0, self._aj)  # [BP, 3, B]
        return ((d * d).sum(1).sqrt() - self._reach[:, None]).T

    def distances(self, x: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
        """Exact signed distances [B, n] of the sphere pairs ``cols`` [n] (indices into the
        pair list) at x [B, S, 3]."""
        xt = x.permute(1, 2, 0).contiguous()
        d = xt.index_select(0, self.i[cols]) - xt.index_select(0, self.j[cols])  # [n, 3, B]
        return ((d * d).sum(1).clamp(min=1e-18).sqrt() - self.radius_sum[cols][:, None]).T

    def columns(self, body_pairs: torch.Tensor) -> torch.Tensor:
        """The sphere pairs [n] of the body pairs selected by the bool mask [BP]."""
        return body_pairs[self.pair_body_pair].nonzero()[:, 0]

    def min_below(self, x: torch.Tensor, tau: float) -> torch.Tensor:
        """x [B, S, 3] -> [B] the minimum signed distance over the allowed pairs: exact where
        it is below ``tau``, a lower bound >= ``tau`` elsewhere (+inf without pairs)."""
        B = x.shape[0]
        if not self.n_pairs or not B:
            return torch.full((B,), float("inf"), dtype=x.dtype, device=x.device)
        out = []
        for k in range(0, B, _CHUNK):
            xb = x[k : k + _CHUNK]
            lb = self.bounds(xb)  # [b, BP]
            close = (lb < tau + _BOUND_SLACK).any(0)
            far = lb[:, ~close]
            m = far.amin(-1) if far.shape[1] else torch.full_like(lb[:, 0], float("inf"))
            cols = self.columns(close)
            if len(cols):
                m = torch.minimum(m, self.distances(xb, cols).amin(-1))
            out.append(m)
        return torch.cat(out)

    def segments_free(
        self,
        x: torch.Tensor,
        row_a: torch.Tensor,
        row_b: torch.Tensor,
        steps: torch.Tensor,
        slack: float = 0.0,
    ) -> torch.Tensor:
        """Segments from waypoint rows ``row_a`` to ``row_b`` [n] of x [W, S, 3], joint steps
        ``steps`` [n, J] -> bool [n]: True where no allowed pair can touch along the straight
        joint-space segment (certified from the end distances and the levers), False where
        samples must decide. ``slack`` (m) is subtracted from each end distance."""
        n = len(row_a)
        if not self.n_pairs or not n:
            return torch.ones(n, dtype=torch.bool, device=x.device)
        lb = self.bounds(x)  # [W, BP]
        dq = steps.abs().to(x.dtype)
        body_ok = lb[row_a] + lb[row_b] - 2 * slack > dq @ self.body_lever  # [n, BP]
        open_bp = ~body_ok.all(0)
        cols = self.columns(open_bp)
        if not len(cols):
            return torch.ones(n, dtype=torch.bool, device=x.device)
        d = self.distances(x, cols)  # [W, m]
        pair_ok = d[row_a] + d[row_b] - 2 * slack > dq @ self.lever[:, cols]  # [n, m]
        return (pair_ok | body_ok[:, self.pair_body_pair[cols]]).all(-1)


def _relative_lever(lever: np.ndarray, moves: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[J, n] the lever of each joint on the distance between points a [n] and b [n]: the
    lever of the end it moves when it moves only one of them, 0 when it carries both."""
    only_a, only_b = moves[:, a] & ~moves[:, b], moves[:, b] & ~moves[:, a]
    return np.where(only_a, lever[:, a], 0.0) + np.where(only_b, lever[:, b], 0.0)
