"""Success of an `fpte eval --json` run by object size and kind, calibration and abstention.

Usage: python scripts/eval_by_size.py EVAL.json [--strategy fpte] [--out DIR] [--json FILE]
The same as `python -m fpte.experiments.eval_breakdown` (see its --help)."""

from __future__ import annotations

from fpte.experiments.eval_breakdown import main

if __name__ == "__main__":
    raise SystemExit(main())
