"""The pipeline's parts from the names a user types: a shipped model's name or a .safetensors
file for the generator and the evaluator ('heuristic' for the data generator's proposals), a
registered planner's name. Checked up front, so that a typo fails before any scene is built."""

from __future__ import annotations

from pathlib import Path

from fpte.errors import ConfigError, ModelError
from fpte.models.base import GraspModel, ModelKind
from fpte.models.evaluator import GraspEvaluator
from fpte.models.generator import GraspGenerator
from fpte.pipeline.proposers import (
    EvaluatorGuidedProposer,
    EvaluatorRefinedProposer,
    GeneratorProposer,
    HeuristicProposer,
    MixtureProposer,
    Proposer,
    RefineConfig,
)
from fpte.robot import RobotModel

HEURISTIC = "heuristic"
# the heuristic with its table pinch family for small objects (`fpte.grasp.pinch`, off in HEURISTIC)
HEURISTIC_PINCH = "heuristic-pinch"


def load_model_spec(spec: str, kind: ModelKind) -> GraspModel:
    """``spec``: a path to a .safetensors file, or the name of a shipped model
    (`fpte.models.available_pretrained`)."""
    from fpte.models.pretrained import available_pretrained, load_pretrained
    from fpte.models.weights import load_model

    p = Path(spec)
    if p.suffix == ".safetensors" or p.is_file():
        if not p.is_file():
            raise ModelError(f"{kind} file {spec!r} does not exist; check the path")
        return load_model(p, kind=kind)
    shipped = available_pretrained()
    if spec not in shipped:
        # the shipped models of the kind asked for (the evaluator is the one of its kind)
        same = [n for n in shipped if (n == "evaluator") == (kind == "evaluator")]
        extra = ", or 'heuristic' / 'heuristic-pinch'" if kind == "generator" else ""
        raise ModelError(
            f"unknown {kind} {spec!r}: not a file and not a shipped {kind} (shipped: "
            f"{', '.join(same) or 'none'}{extra}); pass a .safetensors file written by `fpte train`"
        )
    return load_pretrained(spec, kind=kind)


def model_spec_file(spec: str) -> Path | None:
    """The file a generator or evaluator ``spec`` names (None for 'heuristic'); not loaded."""
    from fpte.models.pretrained import pretrained_path

    if spec in (HEURISTIC, HEURISTIC_PINCH):
        return None
    p = Path(spec)
    return p if p.suffix == ".safetensors" or p.is_file() else pretrained_path(spec)


def make_proposer(
    spec: str,
    robot: RobotModel,
    evaluator: GraspEvaluator | None = None,
    oversample: int = 1,
    refine_steps: int = 0,
) -> Proposer:
    """A generator's proposer from ``spec`` (see `load_model_spec`), or the heuristic's for
    ``'heuristic'``; with ``oversample`` > 1, evaluator-guided (`EvaluatorGuidedProposer`);
    with ``refine_steps`` > 0 the kept proposals are then refined by the evaluator
    (`EvaluatorRefinedProposer`).

    A ``spec`` of parts joined by ``+`` is a `MixtureProposer`: ``'diffusion_d8+cvae'``
    draws half of K from each, ``'diffusion_d8:3+cvae:1'`` three quarters and one quarter;
    each part is evaluator-guided on its own share."""
    parts = mixture_parts(spec)
    if len(parts) > 1:
        inner: Proposer = MixtureProposer(
            [(_sampling_proposer(s, robot, evaluator, oversample), w) for s, w in parts]
        )
    else:
        inner = _sampling_proposer(spec, robot, evaluator, oversample)
    if refine_steps == 0:
        return inner
    if evaluator is None:
        raise ConfigError("refinement needs an evaluator")
    return EvaluatorRefinedProposer(inner, evaluator, robot, RefineConfig(steps=refine_steps))


def mixture_parts(spec: str) -> list[tuple[str, float]]:
    """``'a:3+b:1'`` -> ``[('a', 3.0), ('b', 1.0)]``; a spec without ``+`` (or an existing file
    whose name holds one) is one part of weight 1."""
    if "+" not in spec or Path(spec).is_file():
        return [(spec, 1.0)]
    out: list[tuple[str, float]] = []
    for part in spec.split("+"):
        name, sep, weight = part.rpartition(":") if ":" in part else (part, "", "1")
        try:
            w = float(weight)
        except ValueError:
            raise ConfigError(
                f"generator mixture {spec!r}: weight {weight!r} of {part!r} is not a number"
            ) from None
        if not name or not (w > 0 and w < float("inf")):
            raise ConfigError(f"generator mixture {spec!r}: each part is NAME or NAME:WEIGHT with WEIGHT > 0")
        out.append((name, w))
    return out


def _sampling_proposer(
    spec: str, robot: RobotModel, evaluator: GraspEvaluator | None, oversample: int
) -> Proposer:
    inner: Proposer
    if spec in (HEURISTIC, HEURISTIC_PINCH):
        inner = HeuristicProposer(robot, pinch=spec == HEURISTIC_PINCH)
    else:
        gen = load_model_spec(spec, "generator")
        assert isinstance(gen, GraspGenerator)
        inner = GeneratorProposer(gen, robot)
    if oversample == 1:
        return inner
    if evaluator is None:
        raise ConfigError("oversample > 1 needs an evaluator to rank the proposals")
    return EvaluatorGuidedProposer(inner, evaluator, oversample)


def load_evaluator(spec: str) -> GraspEvaluator:
    ev = load_model_spec(spec, "evaluator")
    assert isinstance(ev, GraspEvaluator)
    return ev


def check_planner(name: str) -> str:
    """``name`` if a planner of that name is registered, else a `ConfigError` listing them."""
    from fpte.planning import available_planners

    names = available_planners()
    if name not in names:
        raise ConfigError(f"unknown planner {name!r}; available: {', '.join(names)}")
    return name


def check_strategies(names: tuple[str, ...]) -> tuple[str, ...]:
    from fpte.pipeline.strategy import available_strategies

    have = available_strategies()
    bad = [n for n in names if n not in have]
    if bad or not names:
        raise ConfigError(f"unknown strategies {bad or names!r}; available: {', '.join(have)}")
    if len(set(names)) != len(names):
        raise ConfigError(f"strategies listed twice in {names!r}")
    return names
