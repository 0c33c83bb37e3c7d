"""The robot core: one kinematic tree per (robot, base pose), and its two compute backends.

`RobotCore` reads the robot's `KinematicTree` once from the compiled MuJoCo model (the MJCF
that `lbr4_allegro.py` writes) and derives from that one tree what each backend of the
planners computes with:

* ``packed``: the tree as flat arrays for the compiled numba kernels (CPU backend): palm poses,
  the palm IK (``palm_ik``), the collision verdicts, the fabrics and trajopt kernels;
* ``torch(dtype, device)``: the differentiable tensor FK (torch backend: autograd, CUDA).

A planner asks `robot_core` for the core of its robot and base and computes everything of one
plan with one of the two: a plan on the CPU backend never runs MuJoCo's or torch's FK, a plan
on the torch backend never runs the numba FK except in goal IK, which is CPU-only.
`BatchKinematics` (mujoco.batch) stays the simulation-side FK (and the oracle in tests).
"""

from __future__ import annotations

import weakref
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from fpte._validate import as_array
from fpte.robot.chain import KinematicTree
from fpte.robot.numba_kinematics import HAVE_NUMBA, PackedTree
from fpte.robot.robot_model import RobotModel

if TYPE_CHECKING:
    import torch

    from fpte.robot.numba_ik import CompiledPalmIk
    from fpte.robot.torch_kinematics import TorchKinematics


class RobotCore:
    """A robot with its base at ``T_world_base``: the tree and the backends built from it."""

    def __init__(self, robot: RobotModel, T_world_base: np.ndarray | None = None) -> None:
        self.robot = robot
        self.T_world_base = (
            np.eye(4) if T_world_base is None else as_array(T_world_base, (4, 4), "T_world_base").copy()
        )
        self.T_world_base.flags.writeable = False
        self.tree = KinematicTree(robot, T_world_base=self.T_world_base)
        self._torch: dict[tuple[str, str], TorchKinematics] = {}

    @cached_property
    def packed(self) -> PackedTree:
        """The tree as the compiled kernels' arrays (CPU backend)."""
        return PackedTree.from_tree(self.tree)

    @property
    def compiled(self) -> bool:
        """Whether the compiled kernels can serve this robot (numba installed, one hinge per
        body: every fpte robot)."""
        return HAVE_NUMBA and PackedTree.supported(self.tree)

    @cached_property
    def palm_ik(self) -> CompiledPalmIk:
        """The compiled palm IK of this tree (`fpte.robot.numba_ik`)."""
        from fpte.robot.numba_ik import CompiledPalmIk

        return CompiledPalmIk(self.packed)

    def torch(self, dtype: torch.dtype, device: torch.device | str = "cpu") -> TorchKinematics:
        """The tensor FK of this tree in ``dtype`` on ``device`` (one per pair, shared)."""
        import torch as _torch

        from fpte.robot.torch_kinematics import TorchKinematics

        dev = _torch.device(device)
        key = (str(dtype), str(dev))
        if key not in self._torch:
            kin = TorchKinematics(self.robot, self.T_world_base, dtype=dtype, device=dev, tree=self.tree)
            self._torch[key] = kin
        return self._torch[key]

    def palm_poses(self, q: np.ndarray) -> np.ndarray:
        """q [B, J] -> T_world_palm [B, 4, 4] through the compiled FK (float64)."""
        return self.packed.palm_poses(np.asarray(q, dtype=np.float64).reshape(-1, self.robot.n_joints))


_CORES: weakref.WeakKeyDictionary[RobotModel, dict[bytes, RobotCore]] = weakref.WeakKeyDictionary()


def robot_core(robot: RobotModel, T_world_base: np.ndarray | None = None) -> RobotCore:
    """The `RobotCore` of ``robot`` with its base at ``T_world_base``, built once per pose."""
    T = np.eye(4) if T_world_base is None else np.asarray(T_world_base, dtype=np.float64)
    per_robot = _CORES.setdefault(robot, {})
    key = np.ascontiguousarray(T).tobytes()
    if key not in per_robot:
        per_robot[key] = RobotCore(robot, T)
    return per_robot[key]
