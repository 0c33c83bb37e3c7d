"""Which backend runs a planning algorithm: the one rule, for every planner.

Each algorithm with two implementations (``planning/collision``, ``planning/fabrics``,
``planning/trajopt``) keeps them behind one boundary: ``cpu.py`` holds the compiled numba
kernels (float64, one copy of the robot per loop, the copies spread over the CPU's cores) and
``torch.py`` the batched tensor code (autograd, CUDA). Which one runs is decided here, from the
planner config's ``device`` and ``backend``, and nowhere else:

* the device is what the config names: ``"cpu"`` (the default of every planner), ``"cuda"``,
  or ``"auto"`` (CUDA where torch sees a GPU, else the CPU). The default never depends on the
  machine, so a plan is the same computation on a machine with a GPU as on one without;
* ``backend="auto"`` (the default) runs the compiled kernels on the CPU and the tensor code on
  CUDA: ``"cpu"`` on the device ``cpu``, ``"torch"`` on ``cuda``;
* ``backend="torch"`` forces the tensor code, also on the CPU (the reference the compiled
  kernels are tested against); ``backend="cpu"`` on a CUDA device is a `ConfigError`;
* numba is a dependency; in an install without it ``auto`` falls back to the tensor code.

The backend a plan ran on is recorded in `PlanResult.backend`.
"""

from __future__ import annotations

from typing import Literal

import torch

from fpte.errors import ConfigError
from fpte.robot.numba_kinematics import HAVE_NUMBA

Backend = Literal["cpu", "torch"]
BACKENDS = ("auto", "cpu", "torch")
DEVICES = ("cpu", "cuda", "auto")


def resolve_device(device: str) -> torch.device:
    """'auto' -> cuda if available else cpu; 'cuda' without a GPU is a ConfigError."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device {device!r} asked for, but torch sees no CUDA device; use 'auto'")
    return torch.device(device)


def check_backend_fields(owner: str, backend: str, device: str) -> None:
    """Validate a config's ``backend`` and ``device`` strings (ConfigError naming ``owner``)."""
    if backend not in BACKENDS:
        raise ConfigError(f"{owner}.backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if device not in DEVICES:
        raise ConfigError(f"{owner}.device must be one of {', '.join(DEVICES)}, got {device!r}")


def resolve_backend(backend: str, device: str) -> tuple[Backend, torch.device]:
    """(backend, device) of a planner config by the module's rule."""
    dev = resolve_device(device)
    if backend == "auto":
        return ("cpu" if dev.type == "cpu" and HAVE_NUMBA else "torch"), dev
    if backend == "cpu":
        if not HAVE_NUMBA:
            raise ConfigError("backend 'cpu' needs numba, which is not installed; use 'torch' or 'auto'")
        if dev.type != "cpu":
            raise ConfigError(
                f"backend 'cpu' (the compiled kernels) runs on the CPU only, not on {dev}; "
                "use backend 'torch' or 'auto'"
            )
        return "cpu", dev
    if backend == "torch":
        return "torch", dev
    raise ConfigError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
