"""Typed configuration of a grasping scene: table, obstacles, objects, camera."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class TableConfig:
    """A static table; its top surface is at z = ``height`` in the world frame."""

    height: float = 0.6
    center_xy: tuple[float, float] = (0.65, 0.0)
    size_xy: tuple[float, float] = (0.8, 1.0)
    thickness: float = 0.04
    friction: float = 0.8


@dataclass(frozen=True)
class BoxObstacle:
    """A static box: center in the world frame, half extents, yaw about z (radians)."""

    name: str
    center: tuple[float, float, float]
    half_size: tuple[float, float, float]
    yaw: float = 0.0


@dataclass(frozen=True)
class PlacementConfig:
    """Where objects may be placed on the table (world x/y, metres), and how."""

    x_range: tuple[float, float] = (0.50, 0.72)
    y_range: tuple[float, float] = (-0.2, 0.2)
    random_yaw: bool = True
    min_separation: float = 0.02  # between object footprints when placing several
    # a placement is accepted only once every object is at rest: after the settle, another
    # rest_check_time of physics, then the object must have tilted less than max_tilt_deg and
    # slid less than max_drift since it was placed, and move slower than max_speed (m/s, and
    # rad/s x the object's reach: half its largest extent, at most 0.1 m).
    # A sampled placement that fails is redrawn up to max_redraws times.
    rest_check_time: float = 0.3
    max_tilt_deg: float = 10.0
    max_drift: float = 0.015
    max_speed: float = 0.01
    max_redraws: int = 5


@dataclass(frozen=True)
class CameraConfig:
    """A fixed pinhole depth camera looking from ``pos`` at ``lookat`` (world frame)."""

    pos: tuple[float, float, float] = (1.25, 0.0, 1.15)
    lookat: tuple[float, float, float] = (0.62, 0.0, 0.62)
    fovy_deg: float = 50.0
    width: int = 320
    height: int = 240
    depth_noise_std: float = 0.0  # metres, along each ray
    max_range: float = 3.0


@dataclass(frozen=True)
class ObjectPlacement:
    """Place object ``name`` (a library name or a key of a user mesh dict).

    ``xy``/``yaw`` given -> that pose; None -> sampled from the seeded placement config.
    """

    name: str
    xy: tuple[float, float] | None = None
    yaw: float | None = None
    scale: float = 1.0


@dataclass(frozen=True)
class SceneConfig:
    table: TableConfig = field(default_factory=TableConfig)
    obstacles: tuple[BoxObstacle, ...] = ()
    objects: tuple[ObjectPlacement, ...] = (ObjectPlacement("box_01"),)
    placement: PlacementConfig = field(default_factory=PlacementConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    robot_base_xyz: tuple[float, float, float] = (0.0, 0.0, 0.6)
    # the robot's start posture [J] (arm + hand joints); None: chosen for the table and the
    # obstacles by `fpte.scene.start_posture.choose_start` (q_home where it clears them)
    robot_start: tuple[float, ...] | None = None
    seed: int = 0
    settle_time: float = 0.3  # seconds of physics to let objects come to rest when built

    def with_objects(self, *placements: ObjectPlacement) -> SceneConfig:
        from dataclasses import replace

        return replace(self, objects=tuple(placements))


def shelf_obstacles(
    table: TableConfig,
    center_xy: tuple[float, float] = (0.8, 0.0),
    inner_size: tuple[float, float, float] = (0.34, 0.6, 0.36),
    board: float = 0.02,
) -> tuple[BoxObstacle, ...]:
    """A shelf preset: top board, back wall and two side walls around ``center_xy``.

    The open side faces the robot (-x). ``inner_size`` = (depth x, width y, clear height z).
    """
    cx, cy = center_xy
    dx, dy, dz = inner_size
    z0 = table.height
    return (
        BoxObstacle("shelf_top", (cx, cy, z0 + dz + board / 2), (dx / 2 + board, dy / 2 + board, board / 2)),
        BoxObstacle(
            "shelf_back",
            (cx + dx / 2 + board / 2, cy, z0 + dz / 2),
            (board / 2, dy / 2 + board, dz / 2),
        ),
        BoxObstacle("shelf_left", (cx, cy + dy / 2 + board / 2, z0 + dz / 2), (dx / 2, board / 2, dz / 2)),
        BoxObstacle("shelf_right", (cx, cy - dy / 2 - board / 2, z0 + dz / 2), (dx / 2, board / 2, dz / 2)),
    )


@dataclass(frozen=True)
class ShelfConfig:
    """A shelf standing on the table, open towards the robot (-x): a top board ``board_height``
    above the table top (the clear height under it), ``depth`` deep (x) and ``width`` wide (y)
    inside, centred at ``center_xy``; boards ``board`` thick."""

    name: str
    board_height: float
    depth: float
    width: float = 0.6
    center_xy: tuple[float, float] = (0.8, 0.0)
    board: float = 0.02

    def __post_init__(self) -> None:
        from fpte.errors import ConfigError

        if min(self.board_height, self.depth, self.width, self.board) <= 0:
            raise ConfigError(f"shelf {self.name!r}: board height, depth, width and board must be > 0")

    @property
    def front_x(self) -> float:
        """World x of the open side's plane (the front edge of the side walls)."""
        return self.center_xy[0] - self.depth / 2

    def obstacles(self, table: TableConfig) -> tuple[BoxObstacle, ...]:
        return shelf_obstacles(table, self.center_xy, (self.depth, self.width, self.board_height), self.board)

    def placement(self) -> PlacementConfig:
        """Where objects stand inside: 0.07 to 0.21 m behind the open side (at most 0.08 m off
        the back wall), 0.16 m off the side walls."""
        x0 = self.front_x + 0.07
        x1 = max(x0, self.front_x + min(0.21, self.depth - 0.08))
        half_y = max(0.02, self.width / 2 - 0.16)
        cy = self.center_xy[1]
        return PlacementConfig(x_range=(x0, x1), y_range=(cy - half_y, cy + half_y))


# the shelves fpte knows by name (board height = the clear height under the top board)
SHELVES: dict[str, ShelfConfig] = {
    "tall": ShelfConfig("tall", board_height=0.36, depth=0.34),
    "low-deep": ShelfConfig("low-deep", board_height=0.28, depth=0.42, center_xy=(0.82, 0.0)),
}


SHELF_FRONT_X = 0.62  # m: where a shelf given by its size (``HxD``) has its open side


def get_shelf(name: str) -> ShelfConfig:
    """The shelf named ``name`` (`SHELVES`), or one given by its size ``HxD``: a top board H
    metres over the table, D metres deep, 0.6 m wide, its open side at `SHELF_FRONT_X`; a
    `ConfigError` for anything else."""
    from fpte.errors import ConfigError

    if name in SHELVES:
        return SHELVES[name]
    h, sep, d = name.partition("x")
    try:
        height, depth = float(h), float(d)
    except ValueError:
        height = depth = float("nan")
    if not sep or not (0.15 <= height <= 1.0 and 0.25 <= depth <= 0.8):
        raise ConfigError(
            f"unknown shelf {name!r}; known shelves: {', '.join(SHELVES)}, or HxD (board height 0.15-1 m "
            "x depth 0.25-0.8 m, e.g. 0.32x0.38)"
        )
    return ShelfConfig(name, board_height=height, depth=depth, center_xy=(SHELF_FRONT_X + depth / 2, 0.0))
