"""The paper's experiments: FPTE against the traditional pipeline, and what follows from it."""

from fpte.experiments.compare import (
    CompareConfig,
    CompareReport,
    EpisodeRow,
    format_summary,
    run_compare,
    wilson,
)
from fpte.experiments.evaluate import EvalConfig, EvalReport, mcnemar_exact, run_eval
from fpte.experiments.sensitivity import SensitivityRow, evaluator_sensitivity

__all__ = [
    "CompareConfig",
    "CompareReport",
    "EpisodeRow",
    "EvalConfig",
    "EvalReport",
    "SensitivityRow",
    "evaluator_sensitivity",
    "format_summary",
    "mcnemar_exact",
    "run_compare",
    "run_eval",
    "wilson",
]
