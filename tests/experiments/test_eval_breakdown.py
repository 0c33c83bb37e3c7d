"""The eval breakdown (size, kind, calibration, abstention) on a synthetic eval report whose
answers are worked out by hand."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fpte.errors import ConfigError, DataError
from fpte.experiments.eval_breakdown import (
    ObjectInfo,
    breakdown,
    kind_of,
    main,
    object_info,
    rows_from_json,
    size_bucket,
)

INFO = {
    "a_1": {"extent_m": 0.03, "kind": "a"},  # <5 cm
    "b_1": {"extent_m": 0.07, "kind": "b"},  # 5-10 cm
    "c_2": {"extent_m": 0.25, "kind": "c"},  # 20-30 cm
}


def _row(scene: int, obj: str, strategy: str, executed: bool, success: bool, score: float | None) -> dict:
    return {
        "scene": scene, "object": obj, "scene_seed": scene, "strategy": strategy, "executed": executed,
        "success": success, "diverged": False, "abstained": False, "score": score, "reached": executed,
        "plan_calls": 1, "reason": "", "decide_s": 0.1, "wall_s": 1.0, "error": "",
        "camera": [0.0] * 19,  # a key the rows carry that the breakdown does not read
    }  # fmt: skip


def synthetic_report() -> dict:
    """FPTE: 8 grasps scored 0.99 that all lift (a_1), 2 at 0.95 of which one lifts (b_1), 10
    at 0.25 of which 2 lift (c_2), and 2 episodes with nothing executed (a_1). Traditional on
    the same scenes lifts exactly the c_2 ones."""
    spec = [("a_1", True, True, 0.99)] * 8 + [("b_1", True, True, 0.95), ("b_1", True, False, 0.95)]
    spec += [("c_2", True, k < 2, 0.25) for k in range(10)] + [("a_1", False, False, None)] * 2
    rows = []
    for i, (obj, ex, ok, score) in enumerate(spec):
        rows.append(_row(i, obj, "fpte", ex, ok, score))
        rows.append(_row(i, obj, "traditional", True, obj == "c_2", 0.5))
    return {"config": {"objects": "a_1,b_1,c_2"}, "rows": rows}


def test_size_buckets_and_kinds() -> None:
    assert [size_bucket(x) for x in (0.0, 0.049, 0.05, 0.1, 0.1999, 0.2, 0.299, 0.3, 0.45)] == [
        "<5 cm", "<5 cm", "5-10 cm", "10-15 cm", "15-20 cm", "20-30 cm", "20-30 cm", ">=30 cm", ">=30 cm",
    ]  # fmt: skip
    assert [kind_of(n) for n in ("bottle_04", "l_stack_03", "pebble12", "domino", "mug-7")] == [
        "bottle", "l_stack", "pebble", "domino", "mug",
    ]  # fmt: skip
    with pytest.raises(DataError):
        size_bucket(float("nan"))


def test_the_breakdown_of_a_known_report(tmp_path: Path) -> None:
    f, info = tmp_path / "eval.json", tmp_path / "info.json"
    f.write_text(json.dumps(synthetic_report()))
    info.write_text(json.dumps(INFO))
    assert (
        main(
            [
                str(f),
                "--objects-info",
                str(info),
                "--out",
                str(tmp_path / "out"),
                "--json",
                str(tmp_path / "b.json"),
            ]
        )
        == 0
    )
    b = json.loads((tmp_path / "b.json").read_text())
    cells = {g: {s: (c["successes"], c["episodes"]) for s, c in v.items()} for g, v in b["by_size"].items()}
    assert list(cells) == ["<5 cm", "5-10 cm", "20-30 cm"]  # size order, empty buckets left out
    assert cells == {
        "<5 cm": {"fpte": (8, 10), "traditional": (0, 10)},
        "5-10 cm": {"fpte": (1, 2), "traditional": (0, 2)},
        "20-30 cm": {"fpte": (2, 10), "traditional": (10, 10)},
    }
    assert {g: v["fpte"]["successes"] for g, v in b["by_kind"].items()} == {"a": 8, "b": 1, "c": 2}
    # ECE over 10 bins: [0.9, 1.0] holds 10 grasps of mean score (8 x 0.99 + 2 x 0.95) / 10 =
    # 0.982 and success 0.9; [0.2, 0.3) 10 grasps of 0.25 and success 0.2
    assert b["ece"] == pytest.approx((10 * 0.082 + 10 * 0.05) / 20)
    assert sum(b["reliability"]["counts"]) == 20  # executed grasps only
    curve = [v for p in b["abstention"] for v in (p["threshold"], p["coverage"], p["success_when_covered"])]
    assert curve == pytest.approx([0.25, 20 / 22, 11 / 20, 0.95, 10 / 22, 9 / 10, 0.99, 8 / 22, 1.0])
    assert b["best_coverage_at_target"] == pytest.approx(8 / 22) and b["threshold_at_target"] == 0.99
    assert (tmp_path / "out" / "breakdown.json").exists()
    for png in ("reliability.png", "abstention.png"):
        assert (tmp_path / "out" / png).read_bytes()[:4] == b"\x89PNG"
    # a lower target is met at a wider coverage
    rows = rows_from_json(synthetic_report())
    objs = {n: ObjectInfo(v["extent_m"], v["kind"]) for n, v in INFO.items()}  # type: ignore[arg-type]
    low = breakdown(rows, objs, target=0.9)
    assert low.best_coverage_at_target == pytest.approx(10 / 22) and low.threshold_at_target == 0.95
    none = breakdown(rows, objs, strategy="traditional", target=0.97)
    assert none.best_coverage_at_target == 0.0 and none.ece == pytest.approx(abs(0.5 - 10 / 22))


def test_object_info_of_built_in_objects_and_bad_input() -> None:
    from fpte.scene.objects import get_object

    rep = {"config": {"objects": "test"}, "rows": [_row(0, "bottle_04", "fpte", False, False, None)]}
    info = object_info(rep)
    assert info["bottle_04"] == ObjectInfo(float(get_object("bottle_04").extents().max()), "bottle")
    rows = rows_from_json(synthetic_report())
    with pytest.raises(ConfigError):
        breakdown(rows, {}, strategy="nope")
    with pytest.raises(DataError):
        breakdown(rows, {})  # no sizes for the objects
    with pytest.raises(DataError):
        rows_from_json({"summary": {}})
