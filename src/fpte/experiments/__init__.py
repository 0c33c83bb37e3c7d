"""The paper's experiments: FPTE against the traditional pipeline, and what follows from it."""

from fpte.experiments.compare import (
    CompareConfig,
    CompareReport,
    EpisodeRow,
    format_summary,
    run_compare,
    wilson,
)

__all__ = ["CompareConfig", "CompareReport", "EpisodeRow", "format_summary", "run_compare", "wilson"]
