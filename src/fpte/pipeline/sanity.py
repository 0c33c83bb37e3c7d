"""The safety gate: input that no real scene can produce is refused before anything is planned.

`fpte grasp`, `plan_grasp` and every strategy's `decide` run it first. Each check either passes
or refuses with one line naming the check and the value (`SanityError`, with the check's own
exit status for `fpte grasp`); docs/pipeline.md ("The safety gate") tabulates them. A check
marked waivable may be waived explicitly (`waiving`, `GraspRequest.waive`, `fpte grasp
--waive CHECK`); a waived check that would have refused still says so, as a
`SanityWaivedWarning`, and the command records it.

Thresholds (metres, world frame):
- the cloud: >= `MIN_CLOUD_POINTS` distinct finite points of a float dtype; an axis-aligned
  bounding box whose diagonal is in [`MIN_EXTENT`, `MAX_EXTENT`]; not a point or a line (the
  spread across its main axis at least `MIN_THICKNESS`; a plane is allowed: one face of a box,
  seen head-on, is flat to within a depth camera's noise); its centre within `REACH` of the
  arm's base; at most `BELOW_TABLE_FRACTION` of its points more than `TABLE_TOLERANCE` below the
  table top;
- `T_world_base`: finite, last row 0 0 0 1, rotation orthonormal to `ROTATION_TOLERANCE` with
  determinant +1;
- boxes and the table: finite, sizes > 0, rotations proper; centres within `WORKSPACE` of the
  base, half sizes at most `WORKSPACE`, the table top within `TABLE_HEIGHT_RANGE` of the base's z;
- the start state: finite, inside the joint limits.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable, Iterable, Iterator
from contextvars import ContextVar
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from fpte.errors import SanityError, SanityWaivedWarning

if TYPE_CHECKING:
    from fpte.robot import RobotModel

MIN_CLOUD_POINTS = 10  # distinct finite points (what `observation_from_cloud` needs)
MIN_EXTENT = 0.005  # m, bounding-box diagonal
MAX_EXTENT = 1.0  # m
MIN_THICKNESS = 0.001  # m, the spread across the cloud's main axis (below: a line or a point)
REACH = 1.45  # m, from the base: the farthest geom of the arm + hand (1.42 m over 20k random q)
TABLE_TOLERANCE = 0.02  # m below the table top still counted as on it (depth noise, segmentation)
BELOW_TABLE_FRACTION = 0.05  # of the points allowed further below (stray table points)
ROTATION_TOLERANCE = 1e-5  # max |R^T R - I| of T_world_base and box rotations
WORKSPACE = 5.0  # m from the base: box centres, half sizes
TABLE_HEIGHT_RANGE = 2.0  # m between the table top and the base's z


@dataclass(frozen=True)
class Check:
    name: str
    exit_code: int
    waivable: bool
    threshold: str  # for the docs table


CHECKS: tuple[Check, ...] = (
    Check("cloud-dtype", 10, True, "float16/32/64 (an integer or bool array is refused)"),
    Check("cloud-points", 11, False, f">= {MIN_CLOUD_POINTS} distinct finite points"),
    Check("cloud-extent", 12, True, f"bounding-box diagonal {MIN_EXTENT * 100:g} cm to {MAX_EXTENT:g} m"),
    Check(
        "cloud-shape",
        13,
        True,
        f"spread across the main axis >= {MIN_THICKNESS * 1000:g} mm (not a point/line)",
    ),
    Check("cloud-reach", 14, True, f"centre within {REACH:g} m of the arm's base"),
    Check(
        "cloud-table",
        15,
        True,
        f"<= {BELOW_TABLE_FRACTION:.0%} of points > {TABLE_TOLERANCE * 100:g} cm below the table top",
    ),
    Check(
        "base-transform",
        16,
        False,
        f"finite, orthonormal (to {ROTATION_TOLERANCE:g}), det +1, last row 0 0 0 1",
    ),
    Check("obstacles", 17, False, "finite, sizes > 0, proper rotations"),
    Check(
        "workspace",
        18,
        True,
        f"box centres and half sizes within {WORKSPACE:g} m of the base; table top within "
        f"{TABLE_HEIGHT_RANGE:g} m of its z",
    ),
    Check("start-joints", 19, False, "finite, inside the joint limits (1e-6 rad)"),
)
BY_NAME = {c.name: c for c in CHECKS}
WAIVABLE = tuple(c.name for c in CHECKS if c.waivable)

_WAIVED: ContextVar[tuple[frozenset[str], bool]] = ContextVar(
    "fpte_gate_waived", default=(frozenset(), False)
)


def check_waivers(names: Iterable[str]) -> frozenset[str]:
    """``names`` as a set of waivable checks, or `SanityError` naming the one that is not."""
    out = frozenset(names)
    for n in sorted(out):
        if n not in BY_NAME:
            raise SanityError("waive", f"no gate check is called {n!r}; waivable: {', '.join(WAIVABLE)}", 2)
        if not BY_NAME[n].waivable:
            raise SanityError(
                "waive", f"the gate check {n!r} cannot be waived; waivable: {', '.join(WAIVABLE)}", 2
            )
    return out


@contextlib.contextmanager
def waiving(names: Iterable[str], reported: bool = False) -> Iterator[None]:
    """Within the block, the gates of `Strategy.decide` waive ``names`` (``reported``: the
    caller has already warned about them, so the gates do not warn again)."""
    token = _WAIVED.set((check_waivers(names), reported))
    try:
        yield
    finally:
        _WAIVED.reset(token)


def _fmt_m(x: float) -> str:
    """A length for a message: '1,240 m', '3.2 cm', '0.4 mm'."""
    a = abs(x)
    if a >= 1e5 or not np.isfinite(a):
        return f"{x:.3g} m"
    if a >= 10:
        return f"{x:,.0f} m"
    if a >= 1:
        return f"{x:.2f} m"
    if a >= 0.01:
        return f"{x * 100:.1f} cm"
    return f"{x * 1000:.2g} mm"


def _refuse(check: str, message: str, waive: frozenset[str], quiet: bool, waived: list[str]) -> None:
    c = BY_NAME[check]
    if c.waivable and check in waive:
        line = f"gate check {check!r} waived: {message}"
        waived.append(line)
        if not quiet:
            warnings.warn(line, SanityWaivedWarning, stacklevel=3)
        return
    hint = f" (waive with --waive {check} if this is truly right)" if c.waivable else ""
    raise SanityError(check, f"{check}: {message}{hint}", c.exit_code)


def cloud_dtype_problem(points: object) -> str | None:
    """Why ``points`` is not an array of floats, or None."""
    dt = getattr(points, "dtype", None)
    if dt is None:
        try:
            dt = np.asarray(points).dtype
        except (TypeError, ValueError):
            return "the cloud is not an array of numbers"
    kind = np.dtype(dt).kind
    if kind == "f":
        return None
    hint = {
        "b": "a mask, not points?",
        "i": "integer depth units (mm, cm)? convert to float metres",
        "u": "integer depth units (mm, cm)? convert to float metres",
    }.get(kind, "the points must be float x y z in metres")
    return f"the cloud's dtype is {np.dtype(dt)}, not float: {hint}"


def check_cloud_dtype(points: object, waive: Iterable[str] = ()) -> list[str]:
    """The gate's dtype check alone (run where a cloud is first converted to float)."""
    waived: list[str] = []
    msg = cloud_dtype_problem(points)
    if msg is not None:
        _refuse("cloud-dtype", msg, frozenset(waive), False, waived)
    return waived


def _extent_hint(d: float) -> str:
    for unit, f in (("millimetres", 1000.0), ("centimetres", 100.0)):
        if MIN_EXTENT <= d / f <= MAX_EXTENT:
            return f"is it in {unit}?"
    return "is it segmented (the object alone)?"


def _cloud_checks(
    pts: np.ndarray, T_wb: np.ndarray, table_z: float | None, refuse: Callable[[str, str], None]
) -> None:
    """The checks of a finite [N, 3] float cloud."""
    n = len(np.unique(pts, axis=0)) if len(pts) else 0
    if n < MIN_CLOUD_POINTS:
        refuse(
            "cloud-points",
            f"the cloud holds {n} distinct finite points ({len(pts)} finite rows); at least "
            f"{MIN_CLOUD_POINTS} are needed (check the segmentation and that it is N x 3)",
        )
    if len(pts) == 0:
        return
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    with np.errstate(over="ignore", invalid="ignore"):
        diag = float(_norms((hi - lo)[None])[0])
    if not np.isfinite(diag) or diag > MAX_EXTENT:
        refuse(
            "cloud-extent",
            f"the cloud is {_fmt_m(diag)} across (at most {MAX_EXTENT:g} m): {_extent_hint(diag)}",
        )
    elif diag < MIN_EXTENT:
        refuse(
            "cloud-extent",
            f"the cloud is {_fmt_m(diag)} across (at least {MIN_EXTENT * 100:g} cm): a point, not an "
            "object; check the segmentation",
        )
    centre = pts.mean(axis=0)
    if np.isfinite(diag) and diag >= MIN_EXTENT and len(pts) >= 2:
        unit = (pts - centre) / diag  # the main axes of a cloud scaled to 1 (no overflow at 1e300)
        try:
            _, _, vt = np.linalg.svd(unit, full_matrices=False)
            across = unit @ vt[1]
            spread = float(across.max() - across.min()) * diag
        except np.linalg.LinAlgError:
            spread = 0.0
        if spread < MIN_THICKNESS:
            refuse(
                "cloud-shape",
                f"the cloud is a line: {_fmt_m(diag)} long but {_fmt_m(spread)} across its main axis "
                f"(at least {MIN_THICKNESS * 1000:g} mm); no camera sees an object so",
            )
    base = T_wb[:3, 3]
    dist = float(_norms((centre - base)[None])[0])
    if not np.isfinite(dist) or dist > REACH:
        refuse(
            "cloud-reach",
            f"the cloud's centre is {_fmt_m(dist)} from the arm's base (it reaches {REACH:g} m): "
            "is it in the robot's world frame, in metres?",
        )
    if table_z is not None and np.isfinite(table_z):
        below = pts[:, 2] < table_z - TABLE_TOLERANCE
        if below.mean() > BELOW_TABLE_FRACTION:
            depth = float(table_z - np.median(pts[below, 2]))
            refuse(
                "cloud-table",
                f"{below.mean():.0%} of the cloud lies below the table top (z = {table_z:g} m), "
                f"{_fmt_m(depth)} down at the median: is the table height or the frame wrong?",
            )


def _norms(v: np.ndarray) -> np.ndarray:
    """Row lengths of [M, 3] without overflow (1e308 stays 1e308, not inf)."""
    scale = np.abs(v).max(axis=1, initial=0.0) if len(v) else np.zeros(0)
    safe = np.where(scale > 0, scale, 1.0)
    with np.errstate(over="ignore", invalid="ignore"):
        return np.linalg.norm(v / safe[:, None], axis=1) * scale


def _rotation_problem(R: np.ndarray) -> str | None:
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if not err <= ROTATION_TOLERANCE:
        return f"its rotation is not orthonormal (|R^T R - I| = {err:.2g})"
    det = float(np.linalg.det(R))
    if det < 0:
        return f"its rotation has determinant {det:.3f}: a mirror, not a rigid transform"
    return None


def _base_problem(T: np.ndarray) -> str | None:
    if T.shape != (4, 4):
        return f"T_world_base has shape {T.shape}, expected (4, 4)"
    if not np.all(np.isfinite(T)):
        return "T_world_base holds NaN or infinite values"
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
        return f"T_world_base's last row is {T[3].tolist()}, expected [0, 0, 0, 1]"
    p = _rotation_problem(T[:3, :3])
    return None if p is None else f"T_world_base: {p}"


def _box_checks(
    centers: np.ndarray,
    half_sizes: np.ndarray,
    rotations: np.ndarray | None,
    table_z: float | None,
    T_wb: np.ndarray,
    refuse: Callable[[str, str], None],
) -> None:
    c, h = np.asarray(centers, dtype=float), np.asarray(half_sizes, dtype=float)
    if c.ndim != 2 or c.shape[1:] != (3,) or h.shape != c.shape:
        refuse("obstacles", f"box centres {c.shape} and half sizes {h.shape} must both be [Nb, 3]")
        return
    for name, a in (("centre", c), ("half size", h)):
        if not np.all(np.isfinite(a)):
            j = int(np.argwhere(~np.isfinite(a))[0, 0])
            refuse("obstacles", f"box {j}'s {name} holds NaN or infinite values: {a[j].tolist()}")
            return
    if np.any(h <= 0):
        j = int(np.argwhere(h <= 0)[0, 0])
        refuse("obstacles", f"box {j}'s size must be > 0 m, got {h[j].tolist()} as half sizes")
    if rotations is not None:
        R = np.asarray(rotations, dtype=float)
        if R.shape != (len(c), 3, 3) or not np.all(np.isfinite(R)):
            refuse("obstacles", f"box rotations must be {len(c)} finite 3 x 3 matrices, got shape {R.shape}")
        else:
            for j, Rj in enumerate(R):
                p = _rotation_problem(Rj)
                if p is not None:
                    refuse("obstacles", f"box {j}: {p}")
                    break
    if table_z is not None and not np.isfinite(table_z):
        refuse("obstacles", f"the table height is {table_z}")
        return
    base = T_wb[:3, 3] if np.all(np.isfinite(T_wb)) else np.zeros(3)
    dist = _norms(c - base)
    if len(c) and dist.max() > WORKSPACE:
        j = int(np.argmax(dist))
        refuse(
            "workspace",
            f"box {j}'s centre is {_fmt_m(float(dist[j]))} from the arm's base (at most {WORKSPACE:g} m)",
        )
    if len(c) and h.max() > WORKSPACE:
        j = int(np.argwhere(h > WORKSPACE)[0, 0])
        refuse(
            "workspace",
            f"box {j} reaches {_fmt_m(float(h[j].max()))} from its centre (at most {WORKSPACE:g} m)",
        )
    if table_z is not None and abs(table_z - base[2]) > TABLE_HEIGHT_RANGE:
        refuse(
            "workspace",
            f"the table top (z = {table_z:g} m) is {_fmt_m(abs(table_z - base[2]))} from the base's "
            f"height (at most {TABLE_HEIGHT_RANGE:g} m): is it in metres?",
        )


def gate(
    robot: RobotModel,
    points_world: npt.ArrayLike,
    q_start: npt.ArrayLike,
    T_world_base: npt.ArrayLike | None = None,
    table_z: float | None = None,
    box_centers: npt.ArrayLike | None = None,
    box_half_sizes: npt.ArrayLike | None = None,
    box_rotations: npt.ArrayLike | None = None,
    waive: Iterable[str] = (),
    quiet: bool = False,
) -> tuple[str, ...]:
    """Run every check; `SanityError` at the first that refuses. Returns one line per waived
    check that would have refused (each also warned as `SanityWaivedWarning` unless ``quiet``).
    NaN rows of the cloud are dropped first (as `observation_from_cloud` does); boxes are
    checked when given."""
    w = check_waivers(waive)
    waived: list[str] = []

    def refuse(check: str, message: str) -> None:
        _refuse(check, message, w, quiet, waived)

    msg = cloud_dtype_problem(points_world)
    if msg is not None:
        refuse("cloud-dtype", msg)
    try:
        raw = np.asarray(points_world, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SanityError("cloud-points", f"cloud-points: the cloud is not numbers ({exc})", 11) from exc
    if raw.ndim != 2 or raw.shape[1] != 3:
        raise SanityError(
            "cloud-points", f"cloud-points: the cloud has shape {raw.shape}, expected (N, 3)", 11
        )
    T = np.eye(4) if T_world_base is None else np.asarray(T_world_base, dtype=float)
    p = _base_problem(T)
    if p is not None:
        refuse("base-transform", p)
    q = np.asarray(q_start, dtype=float)
    if q.shape != (robot.n_joints,) or not np.all(np.isfinite(q)):
        refuse(
            "start-joints",
            f"the start state must be {robot.n_joints} finite joint values, got shape {q.shape}",
        )
    else:
        lo, hi = robot.joint_limits
        bad = (q < lo - 1e-6) | (q > hi + 1e-6)
        if bad.any():
            j = int(np.argmax(bad))
            refuse(
                "start-joints",
                f"joint {robot.joint_names[j]!r} is at {q[j]:.4f} rad, outside [{lo[j]:.4f}, {hi[j]:.4f}] "
                f"({int(bad.sum())} joints outside): is the joint order or unit (degrees?) wrong?",
            )
    if box_centers is not None and box_half_sizes is not None:
        _box_checks(
            np.asarray(box_centers, dtype=float),
            np.asarray(box_half_sizes, dtype=float),
            None if box_rotations is None else np.asarray(box_rotations, dtype=float),
            table_z,
            T,
            refuse,
        )
    elif table_z is not None and not np.isfinite(table_z):
        refuse("obstacles", f"the table height is {table_z}")
    pts = raw[np.isfinite(raw).all(axis=1)]
    _cloud_checks(pts, T, table_z if table_z is not None and np.isfinite(table_z) else None, refuse)
    return tuple(waived)


def gate_decision_inputs(
    robot: RobotModel,
    points_world: np.ndarray,
    q_start: npt.ArrayLike,
    T_world_base: npt.ArrayLike,
    table_z: float | None,
) -> None:
    """The gate at a strategy's `decide` (waivers from `waiving`)."""
    names, reported = _WAIVED.get()
    gate(robot, points_world, q_start, T_world_base, table_z, waive=names, quiet=reported)
