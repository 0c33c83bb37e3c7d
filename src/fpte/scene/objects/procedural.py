"""Builders for primitive and composite objects sized for the Allegro hand.

Every builder returns an :class:`ObjectSpec` whose body origin is the centre of its bounding box
and whose identity orientation is a stable resting pose on a flat table (flat or wide bottom
down, elongated rollers lying on their side). Sizes are in metres; "radius" and "height" are
full physical dimensions unless a name says ``half_``. Composites are built bottom-up in a frame
with the table at ``z = 0`` and recentred at the end.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from fpte._validate import as_array
from fpte.errors import ConfigError
from fpte.robot.rotations import quat_from_axis_angle, quat_mul, quat_wxyz_to_matrix
from fpte.scene.objects.object_spec import ObjectPart, ObjectSpec

Rgba = tuple[float, float, float, float]

_IDENTITY = (1.0, 0.0, 0.0, 0.0)
# Rotation taking the part z axis onto the body x axis (90 degrees about y).
_Z_TO_X = (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)
# Rotation taking the part z axis onto the body y axis (-90 degrees about x).
_Z_TO_Y = (math.cos(math.pi / 4), -math.sin(math.pi / 4), 0.0, 0.0)


def _positive(**values: float) -> None:
    for key, v in values.items():
        if not (math.isfinite(float(v)) and float(v) > 0.0):
            raise ConfigError(f"{key} must be a positive length/number, got {v!r}")


def _three(x: npt.ArrayLike, name: str) -> tuple[float, float, float]:
    a = as_array(x, (3,), name)
    return float(a[0]), float(a[1]), float(a[2])


def _finish(
    name: str,
    parts: list[ObjectPart],
    density: float,
    rgba: Rgba,
    condim: int = 4,
) -> ObjectSpec:
    return ObjectSpec(name=name, parts=tuple(parts), density=density, rgba=rgba, condim=condim).recentered()


def _wall_ring(
    n: int,
    r_bottom: float,
    r_top: float,
    height: float,
    wall: float,
    z0: float,
) -> list[ObjectPart]:
    """``n`` boxes approximating a (possibly flared) thin wall around the z axis.

    The wall's mid-surface runs from radius ``r_bottom`` at ``z0`` to ``r_top`` at
    ``z0 + height``; the lowest box corner sits exactly at ``z0``.
    """
    if n < 6:
        raise ConfigError(f"a wall ring needs at least 6 segments, got {n}")
    tilt = math.atan2(r_top - r_bottom, height)
    slant = math.hypot(height, r_top - r_bottom)
    r_out = max(r_bottom, r_top) + wall / 2.0
    half_w = r_out * math.tan(math.pi / n)
    lift = wall / 2.0 * abs(math.sin(tilt))
    r_mid = (r_bottom + r_top) / 2.0
    parts = []
    for k in range(n):
        phi = 2.0 * math.pi * k / n
        q = quat_mul(quat_from_axis_angle((0, 0, 1), phi), quat_from_axis_angle((0, 1, 0), tilt))
        pos = (r_mid * math.cos(phi), r_mid * math.sin(phi), z0 + lift + height / 2.0)
        parts.append(ObjectPart.box((wall / 2.0, half_w, slant / 2.0), pos, q))
    return parts


# --------------------------------------------------------------------------- primitives


def box(
    name: str,
    size: npt.ArrayLike = (0.06, 0.06, 0.10),
    *,
    density: float = 500.0,
    rgba: Rgba = (0.85, 0.55, 0.25, 1.0),
) -> ObjectSpec:
    """A box with full side lengths ``size`` (x, y, z)."""
    sx, sy, sz = _three(size, "size")
    _positive(sx=sx, sy=sy, sz=sz)
    return _finish(name, [ObjectPart.box((sx / 2, sy / 2, sz / 2))], density, rgba)


def cylinder(
    name: str,
    radius: float = 0.03,
    height: float = 0.12,
    *,
    density: float = 500.0,
    rgba: Rgba = (0.25, 0.55, 0.85, 1.0),
) -> ObjectSpec:
    """An upright cylinder."""
    _positive(radius=radius, height=height)
    return _finish(name, [ObjectPart.cylinder(radius, height / 2)], density, rgba)


def sphere(
    name: str,
    radius: float = 0.035,
    *,
    density: float = 500.0,
    rgba: Rgba = (0.85, 0.25, 0.25, 1.0),
) -> ObjectSpec:
    """A ball (condim 6: rolling friction keeps it from creeping on the table)."""
    _positive(radius=radius)
    return _finish(name, [ObjectPart.sphere(radius)], density, rgba, condim=6)


def ellipsoid(
    name: str,
    radii: npt.ArrayLike = (0.045, 0.035, 0.025),
    *,
    density: float = 500.0,
    rgba: Rgba = (0.6, 0.3, 0.8, 1.0),
) -> ObjectSpec:
    """An ellipsoid with semi-axes ``radii``; the vertical one must be the shortest (stable)."""
    rx, ry, rz = _three(radii, "radii")
    _positive(rx=rx, ry=ry, rz=rz)
    if rz > min(rx, ry):
        raise ConfigError(
            f"ellipsoid {name!r}: the vertical semi-axis ({rz}) must be the shortest, or the "
            "object does not rest stably on a table"
        )
    return _finish(name, [ObjectPart.ellipsoid((rx, ry, rz))], density, rgba, condim=6)


def capsule(
    name: str,
    radius: float = 0.025,
    length: float = 0.14,
    *,
    density: float = 500.0,
    rgba: Rgba = (0.3, 0.75, 0.4, 1.0),
) -> ObjectSpec:
    """A capsule lying along x; ``length`` is the total tip-to-tip length."""
    _positive(radius=radius, length=length)
    if length <= 2.0 * radius:
        raise ConfigError(f"capsule {name!r}: length {length} must exceed the diameter")
    part = ObjectPart.capsule(radius, length / 2.0 - radius, quat_wxyz=_Z_TO_X)
    return _finish(name, [part], density, rgba, condim=6)


def superquadric_points(
    radii: npt.ArrayLike,
    e1: float,
    e2: float,
    n_lon: int = 32,
    n_lat: int = 16,
) -> np.ndarray:
    """Surface points [N,3] of a superellipsoid, without its two poles.

    ``e1`` shapes the vertical profile and ``e2`` the horizontal cross-section (1 = ellipsoid,
    -> 0 = box, 2 = octahedron); the solid is convex for exponents in (0, 2].
    """
    a, b, c = _three(radii, "radii")
    lat = np.linspace(-math.pi / 2, math.pi / 2, n_lat + 1)[1:-1]
    lon = np.linspace(-math.pi, math.pi, n_lon, endpoint=False)
    eta, om = np.meshgrid(lat, lon, indexing="ij")

    def spow(x: np.ndarray, e: float) -> np.ndarray:
        return np.sign(x) * np.abs(x) ** e

    ce, se = spow(np.cos(eta), e1), spow(np.sin(eta), e1)
    co, so = spow(np.cos(om), e2), spow(np.sin(om), e2)
    # The poles are left out on purpose: the rings next to them close the hull with flat top and
    # bottom faces, so the object rests on a face instead of balancing on a vertex.
    return np.stack([a * ce * co, b * ce * so, c * se], axis=-1).reshape(-1, 3)


def superquadric(
    name: str,
    radii: npt.ArrayLike = (0.035, 0.03, 0.04),
    e1: float = 0.5,
    e2: float = 0.5,
    *,
    density: float = 500.0,
    rgba: Rgba = (0.9, 0.75, 0.2, 1.0),
) -> ObjectSpec:
    """A convex superellipsoid as one convex mesh part (exponents in [0.1, 2])."""
    _positive(e1=e1, e2=e2)
    if not (0.1 <= e1 <= 2.0 and 0.1 <= e2 <= 2.0):
        raise ConfigError(
            f"superquadric {name!r}: exponents must lie in [0.1, 2] to stay convex, got e1={e1}, e2={e2}"
        )
    a, b, c = _three(radii, "radii")
    _positive(a=a, b=b, c=c)
    part = ObjectPart.convex_mesh(superquadric_points((a, b, c), e1, e2))
    return _finish(name, [part], density, rgba)


# --------------------------------------------------------------------------- composites


def mug(
    name: str,
    radius: float = 0.04,
    height: float = 0.095,
    wall: float = 0.005,
    *,
    handle_reach: float = 0.025,
    handle_thickness: float = 0.008,
    handle_width: float = 0.014,
    n_segments: int = 16,
    density: float = 900.0,
    rgba: Rgba = (0.9, 0.9, 0.85, 1.0),
) -> ObjectSpec:
    """A mug: a ring of boxes as the wall, a bottom disc and a box handle on the +x side."""
    _positive(radius=radius, height=height, wall=wall, handle_reach=handle_reach)
    _positive(handle_thickness=handle_thickness, handle_width=handle_width)
    if wall >= radius / 2:
        raise ConfigError(f"mug {name!r}: wall {wall} is too thick for radius {radius}")
    bottom = max(wall, 0.006)
    parts = [ObjectPart.cylinder(radius - wall, bottom / 2, (0.0, 0.0, bottom / 2))]
    parts += _wall_ring(n_segments, radius - wall / 2, radius - wall / 2, height, wall, 0.0)
    t, hw = handle_thickness, handle_width / 2
    x_in = radius - wall / 2  # arms start inside the wall so the handle is attached
    x_out = radius + handle_reach
    z_lo, z_hi = 0.22 * height, 0.82 * height
    arm_len = x_out - x_in
    for z in (z_lo, z_hi):
        parts.append(ObjectPart.box((arm_len / 2, hw, t / 2), ((x_in + x_out) / 2, 0.0, z)))
    bar_len = z_hi - z_lo - t
    parts.append(ObjectPart.box((t / 2, hw, bar_len / 2), (x_out - t / 2, 0.0, (z_lo + z_hi) / 2)))
    return _finish(name, parts, density, rgba)


def cup(
    name: str,
    bottom_radius: float = 0.028,
    top_radius: float = 0.038,
    height: float = 0.10,
    wall: float = 0.004,
    *,
    n_segments: int = 16,
    density: float = 900.0,
    rgba: Rgba = (0.35, 0.7, 0.9, 1.0),
) -> ObjectSpec:
    """A tapered cup without handle: a flared ring of tilted boxes on a bottom disc."""
    _positive(bottom_radius=bottom_radius, top_radius=top_radius, height=height, wall=wall)
    if top_radius < bottom_radius:
        raise ConfigError(f"cup {name!r}: top_radius must be >= bottom_radius")
    bottom = max(wall, 0.005)
    parts = [ObjectPart.cylinder(bottom_radius - wall / 2, bottom / 2, (0.0, 0.0, bottom / 2))]
    parts += _wall_ring(n_segments, bottom_radius, top_radius, height, wall, 0.0)
    return _finish(name, parts, density, rgba)


def bowl(
    name: str,
    bottom_radius: float = 0.025,
    top_radius: float = 0.048,
    height: float = 0.045,
    wall: float = 0.005,
    *,
    foot_height: float = 0.006,
    n_segments: int = 18,
    density: float = 900.0,
    rgba: Rgba = (0.95, 0.6, 0.6, 1.0),
) -> ObjectSpec:
    """A small bowl: a foot ring, a bottom disc and a strongly flared ring of tilted boxes."""
    _positive(bottom_radius=bottom_radius, top_radius=top_radius, height=height, wall=wall)
    _positive(foot_height=foot_height)
    if top_radius <= bottom_radius:
        raise ConfigError(f"bowl {name!r}: top_radius must exceed bottom_radius")
    bottom = max(wall, 0.005)
    parts = [
        ObjectPart.cylinder(0.75 * bottom_radius, foot_height / 2, (0.0, 0.0, foot_height / 2)),
        ObjectPart.cylinder(bottom_radius - wall / 2, bottom / 2, (0.0, 0.0, foot_height + bottom / 2)),
    ]
    parts += _wall_ring(n_segments, bottom_radius, top_radius, height - foot_height, wall, foot_height)
    return _finish(name, parts, density, rgba)


def bottle(
    name: str,
    radius: float = 0.033,
    body_height: float = 0.13,
    neck_radius: float = 0.013,
    neck_height: float = 0.035,
    *,
    shoulder_height: float = 0.02,
    cap_height: float = 0.015,
    density: float = 350.0,
    rgba: Rgba = (0.2, 0.6, 0.3, 1.0),
) -> ObjectSpec:
    """A bottle: cylinder body, a shoulder step, a neck and a slightly wider cap."""
    _positive(radius=radius, body_height=body_height, neck_radius=neck_radius)
    _positive(neck_height=neck_height, shoulder_height=shoulder_height, cap_height=cap_height)
    if neck_radius >= radius:
        raise ConfigError(f"bottle {name!r}: neck_radius must be smaller than radius")
    cap_radius = min(1.15 * neck_radius, radius)
    shoulder_radius = (radius + neck_radius) / 2
    parts = []
    z = 0.0
    for r, h in (
        (radius, body_height),
        (shoulder_radius, shoulder_height),
        (neck_radius, neck_height),
        (cap_radius, cap_height),
    ):
        parts.append(ObjectPart.cylinder(r, h / 2, (0.0, 0.0, z + h / 2)))
        z += h
    return _finish(name, parts, density, rgba)


def can(
    name: str,
    radius: float = 0.033,
    height: float = 0.12,
    *,
    rim_height: float = 0.005,
    density: float = 600.0,
    rgba: Rgba = (0.75, 0.75, 0.8, 1.0),
) -> ObjectSpec:
    """A can: a cylinder body on a narrower bottom rim, with a narrower lid on top."""
    _positive(radius=radius, height=height, rim_height=rim_height)
    if height <= 3 * rim_height:
        raise ConfigError(f"can {name!r}: height must exceed three rim heights")
    body_h = height - 2 * rim_height
    parts = [
        ObjectPart.cylinder(0.88 * radius, rim_height / 2, (0.0, 0.0, rim_height / 2)),
        ObjectPart.cylinder(radius, body_h / 2, (0.0, 0.0, rim_height + body_h / 2)),
        ObjectPart.cylinder(0.92 * radius, rim_height / 2, (0.0, 0.0, height - rim_height / 2)),
    ]
    return _finish(name, parts, density, rgba)


def dumbbell(
    name: str,
    head_radius: float = 0.035,
    head_thickness: float = 0.018,
    bar_radius: float = 0.014,
    bar_length: float = 0.08,
    *,
    density: float = 700.0,
    rgba: Rgba = (0.3, 0.3, 0.35, 1.0),
) -> ObjectSpec:
    """An upright spool/dumbbell: two discs joined by a bar, graspable around the bar."""
    _positive(head_radius=head_radius, head_thickness=head_thickness)
    _positive(bar_radius=bar_radius, bar_length=bar_length)
    if bar_radius >= head_radius:
        raise ConfigError(f"dumbbell {name!r}: bar_radius must be smaller than head_radius")
    t, lb = head_thickness, bar_length
    parts = [
        ObjectPart.cylinder(head_radius, t / 2, (0.0, 0.0, t / 2)),
        ObjectPart.cylinder(bar_radius, lb / 2, (0.0, 0.0, t + lb / 2)),
        ObjectPart.cylinder(head_radius, t / 2, (0.0, 0.0, t + lb + t / 2)),
    ]
    return _finish(name, parts, density, rgba)


def t_handle(
    name: str,
    base_size: npt.ArrayLike = (0.11, 0.05, 0.02),
    stem_radius: float = 0.014,
    stem_height: float = 0.09,
    *,
    knob_radius: float = 0.02,
    density: float = 600.0,
    rgba: Rgba = (0.8, 0.3, 0.5, 1.0),
) -> ObjectSpec:
    """An inverted T (a lever/joystick): a flat base box, an upright stem and a ball knob."""
    bx, by, bz = _three(base_size, "base_size")
    _positive(bx=bx, by=by, bz=bz, stem_radius=stem_radius, stem_height=stem_height)
    _positive(knob_radius=knob_radius)
    if 2 * stem_radius > min(bx, by):
        raise ConfigError(f"t_handle {name!r}: the stem is wider than the base")
    knob_z = bz + stem_height + knob_radius * 0.6
    parts = [
        ObjectPart.box((bx / 2, by / 2, bz / 2), (0.0, 0.0, bz / 2)),
        ObjectPart.cylinder(stem_radius, stem_height / 2, (0.0, 0.0, bz + stem_height / 2)),
        ObjectPart.sphere(knob_radius, (0.0, 0.0, knob_z)),
    ]
    return _finish(name, parts, density, rgba)


def hammer(
    name: str,
    handle_length: float = 0.16,
    handle_radius: float = 0.012,
    head_size: npt.ArrayLike = (0.035, 0.10, 0.04),
    *,
    density: float = 500.0,
    rgba: Rgba = (0.55, 0.4, 0.25, 1.0),
) -> ObjectSpec:
    """A hammer lying on the table: a capsule handle along x and a box head along y.

    The handle's lowest line and the head's bottom face are level, so it rests on both.
    """
    hx, hy, hz = _three(head_size, "head_size")
    _positive(handle_length=handle_length, handle_radius=handle_radius, hx=hx, hy=hy, hz=hz)
    if 2 * handle_radius > hz:
        raise ConfigError(f"hammer {name!r}: the handle is thicker than the head")
    if handle_length <= 2 * handle_radius:
        raise ConfigError(f"hammer {name!r}: handle_length must exceed the handle diameter")
    head = ObjectPart.box((hx / 2, hy / 2, hz / 2), (0.0, 0.0, hz / 2))
    # The handle starts at the head's centre plane and reaches handle_length beyond the head.
    total = hx / 2 + handle_length
    half = total / 2 - handle_radius
    cx = total / 2
    handle = ObjectPart.capsule(handle_radius, half, (cx, 0.0, handle_radius), _Z_TO_X)
    return _finish(name, [head, handle], density, rgba)


def mallet(
    name: str,
    handle_length: float = 0.15,
    handle_radius: float = 0.012,
    head_radius: float = 0.022,
    head_length: float = 0.09,
    *,
    density: float = 550.0,
    rgba: Rgba = (0.6, 0.45, 0.3, 1.0),
) -> ObjectSpec:
    """A mallet lying on the table: a capsule handle along x and a cylinder head along y.

    The handle's lowest line and the head's lowest line are level, so it rests on both.
    """
    _positive(
        handle_length=handle_length,
        handle_radius=handle_radius,
        head_radius=head_radius,
        head_length=head_length,
    )
    if handle_radius >= head_radius:
        raise ConfigError(f"mallet {name!r}: the handle is thicker than the head")
    if handle_length <= 2 * handle_radius:
        raise ConfigError(f"mallet {name!r}: handle_length must exceed the handle diameter")
    head = ObjectPart.cylinder(head_radius, head_length / 2, (0.0, 0.0, head_radius), _Z_TO_Y)
    total = head_radius + handle_length
    handle = ObjectPart.capsule(
        handle_radius, total / 2 - handle_radius, (total / 2, 0.0, handle_radius), _Z_TO_X
    )
    return _finish(name, [head, handle], density, rgba)


def l_stack(
    name: str,
    base_size: npt.ArrayLike = (0.10, 0.05, 0.04),
    top_size: npt.ArrayLike = (0.04, 0.05, 0.06),
    *,
    density: float = 450.0,
    rgba: Rgba = (0.5, 0.7, 0.3, 1.0),
) -> ObjectSpec:
    """Two stacked boxes forming an L in side view: the top box sits on the base's -x end."""
    bx, by, bz = _three(base_size, "base_size")
    tx, ty, tz = _three(top_size, "top_size")
    _positive(bx=bx, by=by, bz=bz, tx=tx, ty=ty, tz=tz)
    if tx > bx or ty > by:
        raise ConfigError(f"l_stack {name!r}: the top box must fit on the base box")
    parts = [
        ObjectPart.box((bx / 2, by / 2, bz / 2), (0.0, 0.0, bz / 2)),
        ObjectPart.box((tx / 2, ty / 2, tz / 2), (-bx / 2 + tx / 2, 0.0, bz + tz / 2)),
    ]
    return _finish(name, parts, density, rgba)


# --------------------------------------------------------------------------- flat, open, thin, irregular


def coin(
    name: str,
    diameter: float = 0.025,
    thickness: float = 0.002,
    *,
    density: float = 8000.0,
    rgba: Rgba = (0.8, 0.65, 0.3, 1.0),
) -> ObjectSpec:
    """A coin, token or checker lying flat: a short upright cylinder."""
    _positive(diameter=diameter, thickness=thickness)
    if thickness >= diameter / 2:
        raise ConfigError(f"coin {name!r}: thickness {thickness} must be under half the diameter")
    return _finish(name, [ObjectPart.cylinder(diameter / 2, thickness / 2)], density, rgba)


def pebble(
    name: str,
    radii: npt.ArrayLike = (0.03, 0.022, 0.012),
    roughness: float = 0.12,
    seed: int = 0,
    *,
    flat_base: float = 0.8,
    n_points: int = 160,
    density: float = 2650.0,
    rgba: Rgba = (0.55, 0.53, 0.5, 1.0),
) -> ObjectSpec:
    """A stone: the convex hull of a bumpy ellipsoid (radial noise ``roughness``, a fraction of
    the radius) whose bottom is cut flat at ``flat_base`` times the vertical semi-axis, so it
    rests on a face. ``seed`` fixes the bumps. The vertical semi-axis must be the shortest."""
    a, b, c = _three(radii, "radii")
    _positive(a=a, b=b, c=c, flat_base=flat_base)
    if c > min(a, b):
        raise ConfigError(f"pebble {name!r}: the vertical semi-axis ({c}) must be the shortest")
    if not (0.0 <= roughness <= 0.4 and 0.3 <= flat_base <= 1.0):
        raise ConfigError(f"pebble {name!r}: roughness in [0, 0.4] and flat_base in [0.3, 1] needed")
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n_points, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = 1.0 + roughness * rng.uniform(-1.0, 1.0, size=(n_points, 1))
    pts = d * r * np.array([a, b, c])
    pts[:, 2] = np.maximum(pts[:, 2], -flat_base * c)
    return _finish(name, [ObjectPart.convex_mesh(pts)], density, rgba)


def open_box(
    name: str,
    size: npt.ArrayLike = (0.12, 0.09, 0.06),
    wall: float = 0.003,
    *,
    density: float = 700.0,
    rgba: Rgba = (0.75, 0.6, 0.4, 1.0),
) -> ObjectSpec:
    """A box without a lid (a tray, a carton with its top open): a floor and four walls."""
    sx, sy, sz = _three(size, "size")
    _positive(sx=sx, sy=sy, sz=sz, wall=wall)
    if 4 * wall >= min(sx, sy) or 2 * wall >= sz:
        raise ConfigError(f"open_box {name!r}: wall {wall} is too thick for size {(sx, sy, sz)}")
    t = wall / 2
    h = (sz - wall) / 2
    parts = [
        ObjectPart.box((sx / 2, sy / 2, t), (0.0, 0.0, t)),
        ObjectPart.box((t, sy / 2, h), (sx / 2 - t, 0.0, wall + h)),
        ObjectPart.box((t, sy / 2, h), (-sx / 2 + t, 0.0, wall + h)),
        ObjectPart.box((sx / 2 - wall, t, h), (0.0, sy / 2 - t, wall + h)),
        ObjectPart.box((sx / 2 - wall, t, h), (0.0, -sy / 2 + t, wall + h)),
    ]
    return _finish(name, parts, density, rgba)


def tube(
    name: str,
    radius: float = 0.02,
    length: float = 0.12,
    wall: float = 0.003,
    *,
    upright: bool = True,
    n_segments: int = 12,
    density: float = 900.0,
    rgba: Rgba = (0.6, 0.6, 0.65, 1.0),
) -> ObjectSpec:
    """A hollow tube open at both ends (a pipe, a paper roll core), standing or lying along x.

    Lying, the ring of ``n_segments`` wall boxes rests on the one facing down."""
    _positive(radius=radius, length=length, wall=wall)
    if wall >= radius / 2:
        raise ConfigError(f"tube {name!r}: wall {wall} is too thick for radius {radius}")
    ring = _wall_ring(n_segments, radius - wall / 2, radius - wall / 2, length, wall, 0.0)
    if upright:
        return _finish(name, ring, density, rgba)
    # the tube's axis onto x: the segment at phi = 0 (its normal +x) then faces -z
    q_down = _Z_TO_X
    parts = []
    R = quat_wxyz_to_matrix(np.asarray(q_down))
    for p in ring:
        pos = R @ np.asarray(p.pos)
        parts.append(ObjectPart.box(p.size, pos, quat_mul(q_down, p.quat_wxyz)))
    return _finish(name, parts, density, rgba)


def ring(
    name: str,
    radius: float = 0.04,
    thickness: float = 0.008,
    *,
    n_segments: int = 12,
    density: float = 1100.0,
    rgba: Rgba = (0.3, 0.3, 0.8, 1.0),
) -> ObjectSpec:
    """A ring (a torus: a bangle, a gasket, a key ring) lying flat: ``n_segments`` capsules of
    radius ``thickness / 2`` around a circle of ``radius`` (to the tube's centre line)."""
    _positive(radius=radius, thickness=thickness)
    if thickness >= radius:
        raise ConfigError(f"ring {name!r}: thickness {thickness} must be under the radius {radius}")
    rt = thickness / 2
    half = radius * math.sin(math.pi / n_segments)
    parts = []
    for k in range(n_segments):
        phi = 2.0 * math.pi * (k + 0.5) / n_segments
        r_mid = radius * math.cos(math.pi / n_segments)
        q = quat_mul(quat_from_axis_angle((0, 0, 1), phi), _Z_TO_Y)
        parts.append(ObjectPart.capsule(rt, half, (r_mid * math.cos(phi), r_mid * math.sin(phi), rt), q))
    return _finish(name, parts, density, rgba, condim=6)


def carry_handle(
    name: str,
    base_size: npt.ArrayLike = (0.12, 0.06, 0.03),
    bar_radius: float = 0.007,
    arch_height: float = 0.07,
    *,
    density: float = 700.0,
    rgba: Rgba = (0.7, 0.35, 0.2, 1.0),
) -> ObjectSpec:
    """A base block with a handle arched over it (a basket, a toolbox, a kettlebell-like weight):
    two posts at the base's x ends and a bar across their tops, grasped around the bar."""
    bx, by, bz = _three(base_size, "base_size")
    _positive(bx=bx, by=by, bz=bz, bar_radius=bar_radius, arch_height=arch_height)
    if 4 * bar_radius > min(bx, by) or arch_height <= 4 * bar_radius:
        raise ConfigError(f"handle {name!r}: the bar ({bar_radius}) does not fit the base or arch")
    r = bar_radius
    x_post = bx / 2 - r
    top = bz + arch_height
    parts = [ObjectPart.box((bx / 2, by / 2, bz / 2), (0.0, 0.0, bz / 2))]
    for sx in (-1.0, 1.0):
        parts.append(ObjectPart.cylinder(r, arch_height / 2, (sx * x_post, 0.0, bz + arch_height / 2)))
    parts.append(ObjectPart.capsule(r, x_post, (0.0, 0.0, top), _Z_TO_X))
    return _finish(name, parts, density, rgba)


def cone(
    name: str,
    bottom_radius: float = 0.04,
    top_radius: float = 0.0,
    height: float = 0.10,
    *,
    n_sides: int = 24,
    density: float = 600.0,
    rgba: Rgba = (0.95, 0.45, 0.1, 1.0),
) -> ObjectSpec:
    """An upright cone, or a frustum where ``top_radius`` > 0 (a traffic cone, a funnel-like
    solid, a lamp base), as one convex mesh part."""
    _positive(bottom_radius=bottom_radius, height=height)
    if not (0.0 <= top_radius < bottom_radius):
        raise ConfigError(f"cone {name!r}: top_radius must lie in [0, bottom_radius)")
    ang = np.linspace(0.0, 2.0 * math.pi, n_sides, endpoint=False)
    ring_b = np.stack([bottom_radius * np.cos(ang), bottom_radius * np.sin(ang), np.zeros_like(ang)], 1)
    if top_radius > 1e-4:
        ring_t = np.stack([top_radius * np.cos(ang), top_radius * np.sin(ang), np.full_like(ang, height)], 1)
    else:
        ring_t = np.array([[0.0, 0.0, height]])
    return _finish(name, [ObjectPart.convex_mesh(np.vstack([ring_b, ring_t]))], density, rgba)


def screwdriver(
    name: str,
    handle_radius: float = 0.014,
    handle_length: float = 0.09,
    shaft_radius: float = 0.003,
    shaft_length: float = 0.10,
    *,
    density: float = 1100.0,
    rgba: Rgba = (0.85, 0.15, 0.15, 1.0),
) -> ObjectSpec:
    """A long thin tool lying along x: a capsule handle and a thin cylinder shaft whose lowest
    lines are level (it rests on both)."""
    _positive(handle_radius=handle_radius, handle_length=handle_length)
    _positive(shaft_radius=shaft_radius, shaft_length=shaft_length)
    if shaft_radius >= handle_radius or handle_length <= 2 * handle_radius:
        raise ConfigError(f"screwdriver {name!r}: the shaft must be thinner and the handle long")
    handle = ObjectPart.capsule(
        handle_radius, handle_length / 2 - handle_radius, (handle_length / 2, 0.0, handle_radius), _Z_TO_X
    )
    x0 = handle_length - handle_radius / 2  # the shaft starts inside the handle
    shaft = ObjectPart.cylinder(
        shaft_radius, shaft_length / 2, (x0 + shaft_length / 2, 0.0, shaft_radius), _Z_TO_X
    )
    return _finish(name, [handle, shaft], density, rgba)


def spatula(
    name: str,
    blade_size: npt.ArrayLike = (0.08, 0.05, 0.003),
    handle_size: npt.ArrayLike = (0.14, 0.02, 0.012),
    *,
    density: float = 900.0,
    rgba: Rgba = (0.25, 0.25, 0.25, 1.0),
) -> ObjectSpec:
    """A flat long tool lying on the table (a spatula, a ruler with a grip, a paddle): a thin
    blade box and a thicker handle box end to end, both on the table."""
    lx, ly, lz = _three(blade_size, "blade_size")
    hx, hy, hz = _three(handle_size, "handle_size")
    _positive(lx=lx, ly=ly, lz=lz, hx=hx, hy=hy, hz=hz)
    parts = [
        ObjectPart.box((lx / 2, ly / 2, lz / 2), (lx / 2, 0.0, lz / 2)),
        ObjectPart.box((hx / 2, hy / 2, hz / 2), (-hx / 2 + 0.002, 0.0, hz / 2)),
    ]
    return _finish(name, parts, density, rgba)


def blob(
    name: str,
    size: float = 0.08,
    n_ground: int = 3,
    n_top: int = 1,
    seed: int = 0,
    *,
    density: float = 600.0,
    rgba: Rgba = (0.5, 0.75, 0.65, 1.0),
) -> ObjectSpec:
    """An irregular lump of overlapping ellipsoids (a potato, a toy, a lump of clay), about
    ``size`` across: ``n_ground`` flattened lobes spread around the centre all touch the table
    (so it stands on at least three of them) and ``n_top`` lobes sit over the centre."""
    _positive(size=size)
    if not (3 <= n_ground <= 6 and 0 <= n_top <= 3):
        raise ConfigError(f"blob {name!r}: 3-6 ground lobes and 0-3 top lobes, got {n_ground}, {n_top}")
    rng = np.random.default_rng(seed)
    parts = []
    spread = 0.22 * size
    phase = rng.uniform(0.0, 2.0 * math.pi)
    for k in range(n_ground):
        phi = phase + 2.0 * math.pi * (k + rng.uniform(-0.15, 0.15)) / n_ground
        rx, ry = size * rng.uniform(0.2, 0.3), size * rng.uniform(0.18, 0.27)
        rz = min(rx, ry) * rng.uniform(0.55, 0.85)
        d = spread * rng.uniform(0.8, 1.2)
        q = quat_from_axis_angle((0, 0, 1), rng.uniform(0.0, math.pi))
        parts.append(ObjectPart.ellipsoid((rx, ry, rz), (d * math.cos(phi), d * math.sin(phi), rz), q))
    z_base = max(p.size[2] for p in parts)
    for _ in range(n_top):
        r = size * rng.uniform(0.15, 0.22)
        off = rng.uniform(-0.08, 0.08, size=2) * size
        parts.append(ObjectPart.sphere(r, (off[0], off[1], z_base + 0.5 * r)))
    return _finish(name, parts, density, rgba, condim=6)


def jug(
    name: str,
    radius: float = 0.07,
    height: float = 0.22,
    *,
    neck_radius_frac: float = 0.3,
    handle_thickness: float = 0.014,
    density: float = 150.0,
    rgba: Rgba = (0.85, 0.85, 0.95, 1.0),
) -> ObjectSpec:
    """A large jug (a milk or water jug, a watering can's body): a cylinder body, a shoulder and
    a neck, with a loop handle on the +x side from the shoulder down the body. ``density`` is the
    bulk one (an empty plastic jug's mass over its volume)."""
    _positive(radius=radius, height=height, handle_thickness=handle_thickness)
    if not (0.15 <= neck_radius_frac <= 0.6):
        raise ConfigError(f"jug {name!r}: neck_radius_frac must lie in [0.15, 0.6]")
    body_h, shoulder_h = 0.72 * height, 0.12 * height
    neck_h = height - body_h - shoulder_h
    rn = neck_radius_frac * radius
    parts = [
        ObjectPart.cylinder(radius, body_h / 2, (0.0, 0.0, body_h / 2)),
        ObjectPart.cylinder((radius + rn) / 2, shoulder_h / 2, (0.0, 0.0, body_h + shoulder_h / 2)),
        ObjectPart.cylinder(rn, neck_h / 2, (0.0, 0.0, body_h + shoulder_h + neck_h / 2)),
    ]
    t = handle_thickness
    reach = max(0.35 * radius, 3 * t)
    z_hi, z_lo = body_h + 0.5 * shoulder_h, 0.45 * body_h
    x_in, x_out = radius - t, radius + reach
    hw = t * 0.9
    for z in (z_lo, z_hi):
        parts.append(ObjectPart.box(((x_out - x_in) / 2, hw, t / 2), ((x_in + x_out) / 2, 0.0, z)))
    parts.append(
        ObjectPart.box((t / 2, hw, (z_hi - z_lo) / 2 + t / 2), (x_out - t / 2, 0.0, (z_lo + z_hi) / 2))
    )
    return _finish(name, parts, density, rgba)
