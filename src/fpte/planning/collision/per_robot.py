"""What the collision core derives from a robot model alone, computed once per robot.

A checker is built for every plan (its world holds the observed object), but its self pairs,
their grouping by body pair, their sweep levers and the arm spheres' partner segments depend
only on the robot and on whether self collision is checked. `per_robot` keeps each such value,
keyed by the robot object (weakly: it goes with the robot) and a key naming what it is and the
settings it depends on. The values are shared between checkers and must not be mutated.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Hashable
from typing import TypeVar

T = TypeVar("T")

_CACHE: weakref.WeakKeyDictionary[object, dict[Hashable, object]] = weakref.WeakKeyDictionary()


def per_robot(robot: object, key: Hashable, make: Callable[[], T]) -> T:
    """``make()`` for this robot and key, computed on first use and shared afterwards."""
    cache = _CACHE.setdefault(robot, {})
    if key not in cache:
        cache[key] = make()
    return cache[key]  # type: ignore[return-value]
