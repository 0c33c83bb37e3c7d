"""The robot-file readers raise only `FpteError`s with one-line messages: the issue's bad
files as regressions, and property tests of random bytes, truncations and byte flips of valid
cloud (.npy/.csv/.xyz/.ply), obstacles and joints (.json/.npy) files."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import trimesh
from gate_helpers import OBSTACLES, box_cloud
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fpte.errors import ConfigError, DataError, FpteError, PerceptionError
from fpte.pipeline.robot_files import read_cloud, read_joints, read_obstacles
from fpte.robot import RobotModel


def _one_line(exc: BaseException) -> None:
    assert isinstance(exc, FpteError), f"{type(exc).__name__}: {exc}"
    assert "\n" not in str(exc) and len(str(exc)) < 600


def _valid_files(d: Path, robot: RobotModel) -> dict[str, bytes]:
    cloud = box_cloud(60)
    np.save(d / "c.npy", cloud)
    np.savetxt(d / "c.csv", cloud, delimiter=",", header="x,y,z", comments="")
    np.savetxt(d / "c.xyz", cloud)
    trimesh.PointCloud(cloud).export(d / "c.ply")
    (d / "o.json").write_text(json.dumps(OBSTACLES))
    (d / "j.json").write_text(json.dumps({"q": robot.q_home.tolist()}))
    np.save(d / "j.npy", robot.q_home)
    return {p.name: p.read_bytes() for p in d.iterdir()}


def _reader(name: str, robot: RobotModel) -> Callable[[Path], object]:
    if name.startswith("c."):
        return read_cloud
    if name == "o.json":
        return read_obstacles
    return lambda p: read_joints(p, robot)


def _read(path: Path, name: str, robot: RobotModel) -> None:
    try:
        _reader(name, robot)(path)
    except Exception as exc:
        _one_line(exc)


@pytest.fixture(scope="module")
def valid(robot: RobotModel, tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    return _valid_files(tmp_path_factory.mktemp("valid"), robot)


def test_the_valid_files_read(valid: dict[str, bytes], robot: RobotModel, tmp_path: Path) -> None:
    for name, data in valid.items():
        (tmp_path / name).write_bytes(data)
        assert _reader(name, robot)(tmp_path / name) is not None


def _write(tmp_path: Path, name: str, data: bytes | str) -> Path:
    p = tmp_path / name
    p.write_bytes(data.encode() if isinstance(data, str) else data)
    return p


def test_the_issues_bad_files(tmp_path: Path, robot: RobotModel, valid: dict[str, bytes]) -> None:
    npy = bytearray(valid["c.npy"])
    npy[20:40] = b"{'descr': '<f8', 'fo"  # a corrupted header: tokenize.TokenError before
    with pytest.raises(PerceptionError, match="damaged .npy") as e:
        read_cloud(_write(tmp_path, "h.npy", bytes(npy)))
    _one_line(e.value)
    with pytest.raises(PerceptionError, match="no NumPy header"):  # was called "pickled"
        read_cloud(_write(tmp_path, "t.npy", "0.1 0.2 0.3\n"))
    with pytest.raises(DataError, match="not valid JSON text"):  # UnicodeDecodeError before
        read_obstacles(_write(tmp_path, "b.json", bytes(range(256))))
    with pytest.raises(ConfigError, match="'boxes' must be a list"):  # TypeError before
        read_obstacles(_write(tmp_path, "n.json", '{"boxes": null, "table": {"height": 0.6}}'))
    np.save(tmp_path / "obj.npy", np.array([None] * 23, dtype=object), allow_pickle=True)
    with pytest.raises(DataError, match="object values, not numbers"):  # ValueError before
        read_joints(tmp_path / "obj.npy", robot)
    with pytest.raises(FpteError):
        read_obstacles(_write(tmp_path, "deep.json", "[" * 100_000))
    with pytest.raises(FpteError):
        read_joints(_write(tmp_path, "big.json", "[" + ",".join(["1" + "0" * 400] * 23) + "]"), robot)
    with pytest.raises(ConfigError, match="not a rotation"):
        read_obstacles(
            _write(
                tmp_path, "q0.json", '[{"center": [1, 0, 0], "size": [1, 1, 1], "quat_wxyz": [0, 0, 0, 0]}]'
            )
        )
    for text in ("1,2\n3,4\n", "a,b,c\nx,y,z\n"):  # (an empty file: the gate's cloud-points)
        with pytest.raises(PerceptionError):
            read_cloud(_write(tmp_path, "bad.csv", text))


@st.composite
def _damaged(draw: st.DrawFn, valid: dict[str, bytes]) -> tuple[str, bytes]:
    name = draw(st.sampled_from(sorted(valid)))
    data = bytearray(valid[name])
    how = draw(st.sampled_from(["truncate", "flip", "random", "splice"]))
    if how == "truncate":
        data = data[: draw(st.integers(0, len(data)))]
    elif how == "flip":
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] = draw(st.integers(0, 255))
    elif how == "random":
        data = bytearray(draw(st.binary(max_size=400)))
    else:
        i = draw(st.integers(0, len(data)))
        data[i:i] = draw(st.binary(min_size=1, max_size=40))
    return name, bytes(data)


def _check_damaged(tmp_path: Path, robot: RobotModel, case: tuple[str, bytes]) -> None:
    name, data = case
    _read(_write(tmp_path, name, data), name, robot)


VALID: dict[str, bytes] = {}


def _valid_once() -> dict[str, bytes]:
    if not VALID:
        import tempfile

        with tempfile.TemporaryDirectory() as d:
            VALID.update(_valid_files(Path(d), RobotModel.lbr4_allegro()))
    return VALID


@settings(max_examples=80, deadline=None, suppress_health_check=list(HealthCheck))
@given(case=st.deferred(lambda: _damaged(_valid_once())))
def test_property_damaged_files_raise_only_fpte_errors(tmp_path: Path, robot: RobotModel, case) -> None:  # type: ignore[no-untyped-def]
    _check_damaged(tmp_path, robot, case)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["c.npy", "c.csv", "c.xyz", "c.ply", "o.json", "j.json", "j.npy"])
def test_property_damaged_files_slow(tmp_path: Path, robot: RobotModel, name: str) -> None:
    """1,000 damaged versions of each reader's valid file."""
    one = {name: _valid_once()[name]}
    seen: list[int] = []

    @settings(max_examples=1000, deadline=None, suppress_health_check=list(HealthCheck))
    @given(case=_damaged(one))
    def run(case: tuple[str, bytes]) -> None:
        seen.append(1)
        _check_damaged(tmp_path, robot, case)

    run()
    assert len(seen) >= 1000


_JSONISH = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
    lambda c: (
        st.lists(c, max_size=5)
        | st.dictionaries(
            st.sampled_from(
                [
                    "boxes",
                    "table",
                    "T_world_base",
                    "center",
                    "size",
                    "quat_wxyz",
                    "height",
                    "q",
                    "joints",
                    "x",
                ]
            ),
            c,
            max_size=4,
        )
    ),
    max_leaves=20,
)


def _check_json(tmp_path: Path, robot: RobotModel, doc: object) -> None:
    text = json.dumps(doc)
    _read(_write(tmp_path, "o.json", text), "o.json", robot)
    _read(_write(tmp_path, "j.json", text), "j.json", robot)


@settings(max_examples=80, deadline=None, suppress_health_check=list(HealthCheck))
@given(doc=_JSONISH)
def test_property_random_json_documents(tmp_path: Path, robot: RobotModel, doc: object) -> None:
    _check_json(tmp_path, robot, doc)


@pytest.mark.slow
@settings(max_examples=1000, deadline=None, suppress_health_check=list(HealthCheck))
@given(doc=_JSONISH)
def test_property_random_json_documents_slow(tmp_path: Path, robot: RobotModel, doc: object) -> None:
    _check_json(tmp_path, robot, doc)
