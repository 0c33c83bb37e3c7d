"""The grasp type: hand pose in the object frame plus pre-grasp and grasp hand joints.

The *hand frame* is the robot's palm site frame (``x`` = palm normal, pointing out of the palm;
``z`` = finger direction). ``T_object_hand`` is the pose of that palm site in the object frame
(see :func:`fpte.scene.pointcloud.object_frame_from_cloud` for how the object frame is chosen).
``theta_p`` (``thetas_pre``) is the open hand configuration the arm carries to the target;
``theta_g`` (``thetas_grasp``) is the closed configuration the fingers are driven to.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fpte._validate import as_array
from fpte.errors import ConfigError, DataError, ShapeError
from fpte.grasp.frames import (
    as_transform,
    compose,
    invert_transform,
    make_transform,
    matrix_from_rotation_6d,
    rotation_6d_from_matrix,
)

__all__ = ["Grasps"]

_KEYS = ("Ts_object_hand", "thetas_pre", "thetas_grasp")


def _frozen(a: np.ndarray) -> np.ndarray:
    out = np.array(a, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


def _object_pose(T_world_object: npt.ArrayLike, k: int) -> np.ndarray:
    """``T_world_object`` as ``[4, 4]`` or ``[K, 4, 4]``, validated as a rigid transform."""
    T_wo = as_transform(T_world_object, "T_world_object")
    if T_wo.shape not in ((4, 4), (k, 4, 4)):
        raise ShapeError(f"T_world_object: expected shape (4, 4) or ({k}, 4, 4), got {T_wo.shape}")
    return T_wo


@dataclass(frozen=True, eq=False)
class Grasps:
    """A batch of ``K`` grasps; arrays are float64 and read-only.

    Build with :meth:`create` (which validates), not with the bare constructor.

    Attributes:
        Ts_object_hand: ``[K, 4, 4]`` palm-site poses in the object frame.
        thetas_pre: ``[K, H]`` pre-grasp hand joints ``theta_p``.
        thetas_grasp: ``[K, H]`` grasp hand joints ``theta_g``.
    """

    Ts_object_hand: np.ndarray
    thetas_pre: np.ndarray
    thetas_grasp: np.ndarray

    @classmethod
    def create(
        cls,
        Ts_object_hand: npt.ArrayLike,
        thetas_pre: npt.ArrayLike,
        thetas_grasp: npt.ArrayLike,
    ) -> Grasps:
        """Validate shapes (``[K,4,4]``, ``[K,H]``, ``[K,H]``), finiteness and rigid transforms."""
        Ts = as_array(Ts_object_hand, (None, 4, 4), "Ts_object_hand")
        as_transform(Ts, "Ts_object_hand")
        k = Ts.shape[0]
        th_p = as_array(thetas_pre, (k, None), "thetas_pre")
        th_g = as_array(thetas_grasp, (k, th_p.shape[1]), "thetas_grasp")
        return cls(_frozen(Ts), _frozen(th_p), _frozen(th_g))

    @property
    def n_hand_joints(self) -> int:
        """``H``, the number of hand joints per configuration."""
        return int(self.thetas_pre.shape[1])

    def __len__(self) -> int:
        return int(self.Ts_object_hand.shape[0])

    def __getitem__(self, index: int | slice | npt.ArrayLike) -> Grasps:
        """Select grasps by int, slice, integer array or boolean mask; always returns Grasps.

        An int keeps the batch dimension (``len(g[3]) == 1``).
        """
        idx = np.arange(len(self))[index]  # type: ignore[index]
        idx = np.atleast_1d(idx)
        return Grasps(
            _frozen(self.Ts_object_hand[idx]),
            _frozen(self.thetas_pre[idx]),
            _frozen(self.thetas_grasp[idx]),
        )

    def to_world(self, T_world_object: npt.ArrayLike) -> np.ndarray:
        """Palm-site poses in the world, ``Ts_world_hand[K, 4, 4] = T_world_object @ T_o_h``.

        ``T_world_object`` is ``[4, 4]`` (one object for all grasps) or ``[K, 4, 4]``.
        """
        T_wo = _object_pose(T_world_object, len(self))
        return compose(T_wo, self.Ts_object_hand)

    @classmethod
    def from_world(
        cls,
        Ts_world_hand: npt.ArrayLike,
        T_world_object: npt.ArrayLike,
        thetas_pre: npt.ArrayLike,
        thetas_grasp: npt.ArrayLike,
    ) -> Grasps:
        """Inverse of :meth:`to_world`: ``T_object_hand = inv(T_world_object) @ T_world_hand``."""
        Ts_wh = as_array(Ts_world_hand, (None, 4, 4), "Ts_world_hand")
        as_transform(Ts_wh, "Ts_world_hand")
        T_wo = _object_pose(T_world_object, Ts_wh.shape[0])
        Ts_oh = compose(invert_transform(T_wo), Ts_wh)
        return cls.create(Ts_oh, thetas_pre, thetas_grasp)

    @classmethod
    def concat(cls, parts: Sequence[Grasps]) -> Grasps:
        """Concatenate batches along ``K``; all parts must share ``H``."""
        if len(parts) == 0:
            raise ConfigError("Grasps.concat: need at least one Grasps to concatenate")
        hs = {p.n_hand_joints for p in parts}
        if len(hs) != 1:
            raise ShapeError(f"Grasps.concat: parts have different hand joint counts H {hs}")
        return cls(
            _frozen(np.concatenate([p.Ts_object_hand for p in parts], axis=0)),
            _frozen(np.concatenate([p.thetas_pre for p in parts], axis=0)),
            _frozen(np.concatenate([p.thetas_grasp for p in parts], axis=0)),
        )

    def to_vector(self) -> np.ndarray:
        """Flat ``[K, 3 + 6 + 2H]``: position, 6D rotation, ``theta_p``, ``theta_g``.

        The 6D rotation is ``rotation_6d_from_matrix`` (first two columns of ``R``, stacked).
        :meth:`from_vector` is its exact inverse.
        """
        pos = self.Ts_object_hand[:, :3, 3]
        r6 = rotation_6d_from_matrix(self.Ts_object_hand[:, :3, :3])
        return np.concatenate([pos, r6, self.thetas_pre, self.thetas_grasp], axis=1)

    @classmethod
    def from_vector(cls, v: npt.ArrayLike, n_hand_joints: int) -> Grasps:
        """Inverse of :meth:`to_vector`; the 6D part is re-orthonormalized by Gram-Schmidt.

        So it also accepts a generative model's raw output, whose 6D part is not orthonormal.
        """
        if isinstance(n_hand_joints, bool) or not isinstance(n_hand_joints, int | np.integer):
            raise ConfigError(f"n_hand_joints must be an int, got {n_hand_joints!r}")
        h = int(n_hand_joints)
        if h < 0:
            raise ConfigError(f"n_hand_joints must be >= 0, got {h}")
        arr = as_array(v, (None, 9 + 2 * h), "v")
        R = matrix_from_rotation_6d(arr[:, 3:9])
        Ts = make_transform(arr[:, :3], R)
        return cls.create(Ts, arr[:, 9 : 9 + h], arr[:, 9 + h :])

    def as_dict(self) -> dict[str, np.ndarray]:
        """``{"Ts_object_hand", "thetas_pre", "thetas_grasp"}`` -> writable numpy copies."""
        return {k: np.array(getattr(self, k), copy=True) for k in _KEYS}

    @classmethod
    def from_dict(cls, d: Mapping[str, npt.ArrayLike]) -> Grasps:
        """Inverse of :meth:`as_dict`; validated. Keys other than the three are ignored.

        A missing key raises :class:`DataError`.
        """
        missing = [k for k in _KEYS if k not in d]
        if missing:
            raise DataError(
                f"Grasps.from_dict: missing keys {missing}; expected {list(_KEYS)}, got {sorted(d)}"
            )
        return cls.create(d["Ts_object_hand"], d["thetas_pre"], d["thetas_grasp"])
