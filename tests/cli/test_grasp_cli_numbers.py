"""One rule for numbers on every command: seeds 0..2^32-1 (negative refused the same way by
each), K and scene counts bounded, scene ids integers; refused by the parser, before any work."""

from __future__ import annotations

import pytest

from fpte.cli.main import build_parser

SEEDED = [
    ["scene"],
    ["demo"],
    ["eval", "--objects", "train", "--scenes", "2"],
    ["datagen", "--out", "x"],
    ["experiment", "compare", "--generator", "heuristic", "--evaluator", "evaluator"],
    ["grasp", "--cloud", "c.npy", "--obstacles", "o.json", "--joints", "j.json", "--out", "o"],
    ["data", "replay", "d"],
]


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as e:
        build_parser().parse_args(argv)
    assert e.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize("cmd", SEEDED, ids=lambda c: " ".join(c[:2]))
def test_negative_and_huge_seeds_refused_by_every_command(
    cmd: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    for bad in ("-1", "4294967296", "1.5", "abc"):
        err = _refused([*cmd, "--seed", bad], capsys)
        assert "a seed must be" in err
    args = build_parser().parse_args([*cmd, "--seed", "4294967295"])
    assert args.seed == 2**32 - 1


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["demo", "--k", "100000"], "K (grasp targets) must be in 1..1,024"),
        (["demo", "--k", "0"], "K (grasp targets) must be in 1..1,024"),
        (["eval", "--objects", "train", "--scenes", "0"], "a scene count must be in"),
        (["eval", "--objects", "train", "--scenes", "2", "--k", "-3"], "K (grasp"),
        (["datagen", "--out", "x", "--scenes", "10000000"], "a scene count must be in 1..1,000,000"),
        (["datagen", "--out", "x", "--grasps-per-scene", "5000"], "K (grasp targets)"),
        (["data", "replay", "d", "--ids", "abc"], "comma-separated integers"),
        (["data", "replay", "d", "--ids", "1,-2"], "integers >= 0"),
        (["experiment", "compare", "--generator", "h", "--evaluator", "e", "--scenes", "-1"], "scene count"),
    ],
)
def test_counts_bounded(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert message in _refused(argv, capsys)


def test_ids_parsed() -> None:
    assert build_parser().parse_args(["data", "replay", "d", "--ids", "3,1,2"]).ids == [3, 1, 2]
