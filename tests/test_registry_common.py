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
