"""The safety gate: every impossible input of the issue refused with its check's line and exit
code, valid clouds (and planes) let through, waivers never silent, the docs table the code's;
property tests: random arrays raise nothing but `SanityError`, clouds the gate must refuse are
refused, clouds it must accept are accepted."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from gate_helpers import T_WORLD_BASE, TABLE_Z, bad_clouds, box_cloud
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fpte.errors import SanityError, SanityWaivedWarning
from fpte.pipeline.robot_files import Obstacles
from fpte.pipeline.sanity import BY_NAME, CHECKS, REACH, WAIVABLE, gate, waiving
from fpte.robot import RobotModel

DOCS = Path(__file__).resolve().parents[2] / "docs" / "pipeline.md"


def _boxes() -> Obstacles:
    c = np.array([[0.9, 0.3, 0.8], [0.65, 0.0, TABLE_Z - 0.02]])
    h = np.array([[0.05, 0.1, 0.15], [0.4, 0.5, 0.02]])
    return Obstacles(c, h, np.stack([np.eye(3)] * 2), TABLE_Z, T_WORLD_BASE)


def _gate(robot: RobotModel, cloud: object, **kw: object) -> tuple[str, ...]:
    b = _boxes()
    args: dict = dict(
        points_world=cloud,
        q_start=robot.q_home,
        T_world_base=T_WORLD_BASE,
        table_z=TABLE_Z,
        box_centers=b.box_centers,
        box_half_sizes=b.box_half_sizes,
        box_rotations=b.box_rotations,
    )
    args.update(kw)
    return gate(robot, **args)


def test_a_valid_cloud_and_a_plane_pass(robot: RobotModel) -> None:
    cloud = box_cloud()
    assert _gate(robot, cloud) == ()
    flat = cloud.copy()
    flat[:, 0] = 0.65  # one face seen head-on, no noise: flat, and still a real object's view
    assert _gate(robot, flat) == ()
    assert _gate(robot, cloud.astype(np.float32)) == ()


@pytest.mark.parametrize("name", list(bad_clouds(box_cloud())))
def test_the_issues_impossible_clouds_are_refused(robot: RobotModel, name: str) -> None:
    cloud, check = bad_clouds(box_cloud())[name]
    with pytest.raises(SanityError) as e:
        _gate(robot, cloud)
    assert e.value.check == check and e.value.exit_code == BY_NAME[check].exit_code
    msg = str(e.value)
    assert msg.startswith(f"{check}: ") and "\n" not in msg


def test_messages_name_the_value(robot: RobotModel) -> None:
    with pytest.raises(SanityError, match=r"the cloud is 1\d\d m across .*millimetres"):
        _gate(robot, box_cloud() * 1000)
    with pytest.raises(SanityError, match=r"10\.\d\d m from the arm's base|1\d m from"):
        _gate(robot, box_cloud() + [10.0, 0, 0])
    with pytest.raises(SanityError, match="int64, not float"):
        _gate(robot, np.round(box_cloud() * 100).astype(np.int64))


def test_base_obstacles_and_joints(robot: RobotModel) -> None:
    mirrored = T_WORLD_BASE @ np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(SanityError, match="determinant -1") as e:
        _gate(robot, box_cloud(), T_world_base=mirrored)
    assert e.value.check == "base-transform" and e.value.exit_code == 16
    sheared = T_WORLD_BASE.copy()
    sheared[0, 1] = 0.1
    with pytest.raises(SanityError, match="not orthonormal"):
        _gate(robot, box_cloud(), T_world_base=sheared)
    b = _boxes()
    far_table = b.box_centers.copy()
    far_table[1, 2] = 1e308 - 0.02  # the issue's table height of 1e308
    with pytest.raises(SanityError, match=r"centre is 1e\+308 m from the arm's base") as e:
        _gate(robot, box_cloud(), table_z=1e308, box_centers=far_table)
    assert e.value.check == "workspace" and e.value.exit_code == 18
    nan_box = b.box_centers.copy()
    nan_box[0, 1] = np.nan
    with pytest.raises(SanityError, match="NaN") as e:
        _gate(robot, box_cloud(), box_centers=nan_box)
    assert e.value.check == "obstacles"
    q = robot.q_home.copy()
    q[2] = 10.0
    with pytest.raises(SanityError, match="outside") as e:
        _gate(robot, box_cloud(), q_start=q)
    assert e.value.check == "start-joints" and e.value.exit_code == 19


def test_a_waiver_is_explicit_and_never_silent(robot: RobotModel) -> None:
    far = box_cloud() + [1.0, 0, 0]  # 1.6 m from the base
    with pytest.raises(SanityError, match="--waive cloud-reach"):
        _gate(robot, far)
    with pytest.warns(SanityWaivedWarning, match="'cloud-reach' waived"):
        lines = _gate(robot, far, waive=["cloud-reach"])
    assert len(lines) == 1 and "reaches" in lines[0]
    with pytest.raises(SanityError, match="cannot be waived"):
        _gate(robot, box_cloud(), waive=["start-joints"])
    with pytest.raises(SanityError, match="no gate check is called"):
        _gate(robot, box_cloud(), waive=["everything"])
    with waiving(["cloud-reach"]), pytest.warns(SanityWaivedWarning):
        from fpte.pipeline.sanity import gate_decision_inputs

        gate_decision_inputs(robot, far, robot.q_home, T_WORLD_BASE, TABLE_Z)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _gate(robot, box_cloud(), waive=["cloud-reach"]) == ()  # waived, nothing to report


def test_the_docs_table_is_the_codes() -> None:
    text = DOCS.read_text()
    assert "## The safety gate" in text
    section = text.split("## The safety gate", 1)[1]
    for c in CHECKS:
        row = re.search(rf"^\| `{re.escape(c.name)}` \|(.*)\|\s*$", section, re.M)
        assert row, f"docs/pipeline.md lacks the row of {c.name}"
        cells = [x.strip() for x in row.group(1).split("|")]
        assert str(c.exit_code) in cells and ("yes" if c.waivable else "no") in cells
    codes = [c.exit_code for c in CHECKS]
    assert len(set(codes)) == len(codes) and not {0, 1, 2, 3} & set(codes)
    from fpte.cli.grasp import WAIVABLE as CLI_WAIVABLE

    assert CLI_WAIVABLE == WAIVABLE


# ---------------------------------------------------------------- property tests

_DTYPES = st.sampled_from(["f2", "f4", "f8", "i4", "i8", "u1", "?", "c8"])
_FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)


@st.composite
def _any_request(draw: st.DrawFn) -> dict:
    shape = draw(hnp.array_shapes(min_dims=1, max_dims=3, min_side=0, max_side=40))
    if draw(st.booleans()):
        shape = (draw(st.integers(0, 60)), 3)
    dtype = np.dtype(draw(_DTYPES))
    if dtype.kind == "f":
        cloud = draw(hnp.arrays(dtype, shape, elements=st.floats(width=dtype.itemsize * 8)))
    else:
        cloud = draw(hnp.arrays(dtype, shape))
    if draw(st.booleans()):  # near a real cloud: scaled, shifted, with bad rows
        base = box_cloud(draw(st.integers(10, 80)), seed=draw(st.integers(0, 5)))
        cloud = base * draw(st.sampled_from([1.0, 1e-3, 1e3, 0.0, -1.0])) + draw(
            hnp.arrays("f8", 3, elements=st.floats(-20, 20))
        )
    T = draw(st.one_of(st.just(T_WORLD_BASE), hnp.arrays("f8", (4, 4), elements=_FLOATS)))
    return {
        "cloud": cloud,
        "T": T,
        "table_z": draw(st.one_of(st.none(), _FLOATS)),
        "q": draw(st.one_of(st.none(), hnp.arrays("f8", draw(st.integers(0, 30)), elements=_FLOATS))),
        "boxes": draw(hnp.arrays("f8", (draw(st.integers(0, 3)), 2, 3), elements=_FLOATS)),
    }


def _gate_only_refuses(robot: RobotModel, r: dict) -> None:
    q = robot.q_home if r["q"] is None else r["q"]
    try:
        gate(robot, r["cloud"], q, r["T"], r["table_z"], r["boxes"][:, 0], r["boxes"][:, 1], quiet=True)
    except SanityError as exc:
        assert "\n" not in str(exc) and exc.exit_code in {c.exit_code for c in CHECKS}


@st.composite
def _judged_cloud(draw: st.DrawFn) -> tuple[np.ndarray, bool]:
    """(cloud, must the gate refuse it): a real view moved as a real one may move, or one of the
    impossible families (wrong units, far away, under the table, a point, a line, integers)."""
    cloud = box_cloud(draw(st.integers(12, 400)), seed=draw(st.integers(0, 1000)))
    if draw(st.booleans()):
        foot = np.array([*cloud[:, :2].mean(axis=0), TABLE_Z])  # scale about its footprint
        cloud = foot + (cloud - foot) * draw(st.floats(0.4, 2.5))
        a = draw(st.floats(-np.pi, np.pi))
        Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        shift = np.array([draw(st.floats(-0.2, 0.2)), draw(st.floats(-0.3, 0.3)), draw(st.floats(0, 0.1))])
        cloud = (cloud - foot) @ Rz.T + foot + shift
        return cloud.astype(draw(st.sampled_from(["f4", "f8"]))), False
    family = draw(st.sampled_from(["units", "far", "below", "point", "line", "integer"]))
    c = cloud.mean(axis=0)
    if family == "units":
        cloud = cloud * draw(st.floats(30, 5000))
    elif family == "far":
        d = draw(hnp.arrays("f8", 3, elements=st.floats(-1, 1)))
        d = d / (np.linalg.norm(d) or 1.0) if np.linalg.norm(d) > 0.1 else np.array([1.0, 0, 0])
        cloud = cloud + d * draw(st.floats(REACH + 1.0, 1e4))
    elif family == "below":
        cloud = cloud - np.array([0, 0, draw(st.floats(0.15, 0.55))])
    elif family == "point":
        cloud = c + (cloud - c) * draw(st.floats(0, 1e-2))
    elif family == "line":
        t = draw(st.floats(0.01, 0.5)) * np.linspace(-0.5, 0.5, len(cloud))[:, None]
        cloud = c + t * draw(st.sampled_from([[1.0, 0, 0], [0, 0.6, 0.8], [0.3, 0.3, 0.9]]))
    else:
        cloud = np.round(cloud * draw(st.sampled_from([1, 100, 1000]))).astype(
            draw(st.sampled_from(["i4", "i8", "u2"]))
        )
    return cloud, True


def _judged(robot: RobotModel, case: tuple[np.ndarray, bool]) -> None:
    cloud, must_refuse = case
    if must_refuse:
        with pytest.raises(SanityError):
            _gate(robot, cloud, quiet=True)
    else:
        assert _gate(robot, cloud, quiet=True) == ()


_FAST = settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
_SLOW = settings(max_examples=1000, deadline=None, suppress_health_check=list(HealthCheck))


@_FAST
@given(r=_any_request())
def test_property_random_input_raises_only_sanity_errors(robot: RobotModel, r: dict) -> None:
    _gate_only_refuses(robot, r)


@_FAST
@given(case=_judged_cloud())
def test_property_the_gate_refuses_what_it_must_and_keeps_real_views(
    robot: RobotModel, case: tuple[np.ndarray, bool]
) -> None:
    _judged(robot, case)


@pytest.mark.slow
@_SLOW
@given(r=_any_request())
def test_property_random_input_slow(robot: RobotModel, r: dict) -> None:
    _gate_only_refuses(robot, r)


@pytest.mark.slow
@_SLOW
@given(case=_judged_cloud())
def test_property_judged_clouds_slow(robot: RobotModel, case: tuple[np.ndarray, bool]) -> None:
    _judged(robot, case)
