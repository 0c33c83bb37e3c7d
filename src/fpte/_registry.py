"""One name -> class registry, shared by planners, models and strategies."""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

from fpte.errors import ConfigError

T = TypeVar("T", bound=type)


class Registry(Generic[T]):
    """Classes registered by name; ``kind`` ("planner", "model", ...) goes into the messages."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._classes: dict[str, T] = {}

    def register(self, name: str) -> Callable[[T], T]:
        """Class decorator: registers the class and sets its ``name`` attribute."""

        def deco(cls: T) -> T:
            if name in self._classes:
                raise ConfigError(f"{self.kind} {name!r} is registered twice")
            cls.name = name  # type: ignore[attr-defined]
            self._classes[name] = cls
            return cls

        return deco

    def names(self) -> list[str]:
        return sorted(self._classes)

    def items(self) -> list[tuple[str, T]]:
        return sorted(self._classes.items())

    def get(self, name: str) -> T:
        if name not in self._classes:
            raise ConfigError(f"unknown {self.kind} {name!r}; available: {', '.join(self.names())}")
        return self._classes[name]
