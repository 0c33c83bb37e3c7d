"""The shared name -> class registry behind planners, models and strategies."""

from __future__ import annotations

import pytest

from fpte._jsonsafe import finite_json
from fpte._registry import Registry
from fpte.errors import ConfigError
from fpte.models import available_models
from fpte.pipeline import available_strategies
from fpte.planning import available_planners


def test_register_get_and_errors() -> None:
    reg: Registry[type] = Registry("widget")

    @reg.register("a")
    class A:
        name = ""

    assert A.name == "a" and reg.get("a") is A and reg.names() == ["a"]
    with pytest.raises(ConfigError, match="widget 'a' is registered twice"):
        reg.register("a")(type("B", (), {}))
    with pytest.raises(ConfigError, match="unknown widget 'b'; available: a"):
        reg.get("b")


def test_every_registry_is_populated() -> None:
    assert {"teleport", "fabrics", "trajopt", "rrt", "ompl-one-by-one"} <= set(available_planners())
    assert available_models() == ["cvae", "diffusion", "evaluator", "mdn"]
    assert available_strategies() == ["fpte", "plan-all-reached", "traditional"]


def test_finite_json() -> None:
    assert finite_json({"a": [1.0, float("nan")], "b": (float("inf"), "x")}) == {
        "a": [1.0, None],
        "b": [None, "x"],
    }


@pytest.mark.parametrize("name", available_planners())
def test_every_planner_config_takes_command_line_overrides(name: str) -> None:
    """`planner_config` (``--planner-option KEY=VALUE``): the defaults without items, typed
    overrides of scalar fields, and a ConfigError for unknown keys and ill-typed values."""
    import dataclasses

    from fpte.planning import make_planner
    from fpte.planning.planner import planner_config
    from fpte.robot import RobotModel

    cfg = planner_config(name, [])
    assert dataclasses.is_dataclass(cfg) and cfg == type(cfg)()
    fields = {f.name: f.default for f in dataclasses.fields(cfg) if type(f.default) in (int, float)}
    key, value = next((k, v) for k, v in fields.items() if v)  # a numeric field with a non-zero default
    over = planner_config(name, [f"{key}={value * 2}"])
    assert getattr(over, key) == type(value)(value * 2) and type(getattr(over, key)) is type(value)
    planner = make_planner(name, RobotModel.lbr4_allegro(), config=over)
    assert getattr(planner.config, key) == getattr(over, key)  # type: ignore[attr-defined]
    with pytest.raises(ConfigError, match="KEY one of"):
        planner_config(name, ["no_such_field=1"])
    with pytest.raises(ConfigError, match="takes a"):
        planner_config(name, [f"{key}=abc"])


def test_eval_refuses_a_bad_planner_option_before_any_episode() -> None:
    from fpte.experiments.evaluate import EvalConfig

    assert EvalConfig(planner_options=("brake_range=0.03",)).planner_options == ("brake_range=0.03",)
    with pytest.raises(ConfigError, match="--planner-option 'brake=1'"):
        EvalConfig(planner_options=("brake=1",))
