"""`Environment`: where a scene stands (the table's height, a shelf around the objects,
clutter, box obstacles), as `fpte eval`, the env study and `fpte datagen --environments` name it.

`Environment.parse` reads the names the command line takes: ``table`` (0.60 m), ``table:H``
(a table H metres high), ``shelf:NAME`` (`fpte.scene.scene_config.SHELVES`), ``clutter:N``, and
their combinations joined by ``+`` (``table:0.75+clutter:3``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fpte.errors import ConfigError


@dataclass(frozen=True)
class Environment:
    """Where the scenes are: the table's height, a shelf by name (`fpte.scene.scene_config.SHELVES`)
    around the objects, clutter (the target plus ``clutter - 1`` other objects of the set) and
    ``boxes`` box obstacles beside them.

    The planner sees the table, shelf and boxes, the target's cloud and every other object's
    cloud seen (`fpte.pipeline.observe_world`); the robot starts at the posture chosen for the
    table and the shelf (`fpte.scene.start_posture`).
    """

    name: str = "table"
    table_height: float = 0.6
    shelf: str | None = None
    clutter: int = 1
    boxes: int = 0

    def __post_init__(self) -> None:
        from fpte.scene.scene_config import get_shelf

        if not 0.3 <= self.table_height <= 1.0 or not 1 <= self.clutter <= 6 or not 0 <= self.boxes <= 4:
            raise ConfigError(
                f"Environment {self.name!r}: table_height in [0.3, 1.0] m, clutter 1..6, boxes 0..4; got "
                f"{self.table_height}, {self.clutter}, {self.boxes}"
            )
        if self.shelf is not None:
            get_shelf(self.shelf)

    @classmethod
    def named(
        cls, table_height: float = 0.6, shelf: str | None = None, clutter: int = 1, boxes: int = 0
    ) -> Environment:
        """An environment named by what differs from the default table."""
        plain = table_height == 0.6 and shelf is None and clutter == 1 and boxes == 0
        parts = [f"table {table_height:.2f} m"] if table_height != 0.6 or plain else []
        parts += [f"shelf {shelf}"] if shelf else []
        parts += [f"clutter {clutter}"] if clutter > 1 else []
        parts += [f"{boxes} boxes"] if boxes else []
        return cls(", ".join(parts), table_height, shelf, clutter, boxes)

    @classmethod
    def parse(cls, text: str) -> Environment:
        """The environment a name means (the module doc); `ConfigError` for anything else."""
        height, shelf, clutter = 0.6, None, 1
        for part in text.strip().split("+"):
            kind, _, value = part.strip().partition(":")
            try:
                if kind == "table":
                    height = float(value) if value else 0.6
                elif kind == "shelf" and value:
                    shelf = value
                elif kind == "clutter" and value:
                    clutter = int(value)
                else:
                    raise ValueError(part)
            except ValueError:
                raise ConfigError(
                    f"unknown environment {text!r}: use table, table:H, shelf:NAME or clutter:N, "
                    "joined by '+'"
                ) from None
        return cls.named(height, shelf, clutter)

    @property
    def spec(self) -> str:
        """The name `parse` reads back as this environment (boxes are not part of it)."""
        parts = [f"table:{self.table_height:g}"]
        parts += [f"shelf:{self.shelf}"] if self.shelf else []
        parts += [f"clutter:{self.clutter}"] if self.clutter > 1 else []
        return "+".join(parts)

    def scene_config(self, names: Sequence[str], target: str, seed: int) -> Any:
        """The `SceneConfig` of one scene: ``target`` first (the object the camera segments)."""
        from fpte.scene.scene_config import (
            BoxObstacle,
            CameraConfig,
            ObjectPlacement,
            PlacementConfig,
            SceneConfig,
            TableConfig,
            get_shelf,
        )

        rng = np.random.default_rng(seed)
        h = self.table_height
        table = TableConfig(height=h)
        objects = [ObjectPlacement(target)]
        objects += [ObjectPlacement(names[int(j)]) for j in rng.integers(len(names), size=self.clutter - 1)]
        obstacles: list[Any] = []
        placement, camera = (
            PlacementConfig(),
            CameraConfig(pos=(1.25, 0.0, h + 0.55), lookat=(0.62, 0.0, h + 0.02)),
        )
        if self.clutter > 3:  # room for more objects: the table's width beside the default area
            placement = PlacementConfig(x_range=(0.46, 0.76), y_range=(-0.22, 0.22))
        if self.shelf is not None:
            shelf = get_shelf(self.shelf)
            obstacles += shelf.obstacles(table)
            placement = shelf.placement()
            x_mid = 0.5 * sum(placement.x_range)
            camera = CameraConfig(
                pos=(shelf.front_x - 0.33, 0.45, h + min(0.45, shelf.board_height + 0.17)),
                lookat=(x_mid, 0.0, h + 0.05),
            )  # into the open side, under the top board
        for b in range(self.boxes):
            side = 1.0 if b % 2 == 0 else -1.0
            half = (0.04, 0.04, float(rng.uniform(0.05, 0.12)))
            xy = (float(rng.uniform(0.5, 0.8)), side * 0.36)
            obstacles.append(BoxObstacle(f"box{b}", (xy[0], xy[1], h + half[2]), half))
        return SceneConfig(
            table=table, obstacles=tuple(obstacles), objects=tuple(objects), placement=placement,
            camera=camera, seed=seed,
        )  # fmt: skip
