"""The benchmarks' one entry point.

    python -m benchmarks                 # list every benchmark with what it measures
    python -m benchmarks NAME [ARGS...]  # run one (ARGS go to it; NAME --help for its own)

Each benchmark is a script of this directory (also runnable as `python benchmarks/NAME.py`); the
ones the CLI ships (`fpte bench sim | planners | decision | datagen`) are not repeated here.
Timings on a shared machine drift: the paired benchmarks alternate their calls in one process, so
compare ratios.
"""

from __future__ import annotations

import ast
import runpy
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def benchmarks() -> dict[str, str]:
    """Each benchmark's name and the first line of its docstring."""
    out = {}
    for path in sorted(HERE.glob("*.py")):
        if path.name.startswith("_"):
            continue
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        out[path.stem] = doc.split("\n\n")[0].replace("\n", " ")
    return out


def main(argv: list[str]) -> int:
    known = benchmarks()
    if not argv or argv[0] in ("-h", "--help", "list"):
        width = max(map(len, known))
        for name, what in known.items():
            print(f"{name:<{width}}  {what}")
        return 0
    name = argv[0].removesuffix(".py")
    if name not in known:
        print(f"benchmarks: no benchmark {name!r}; `python -m benchmarks` lists them", file=sys.stderr)
        return 2
    sys.argv = [f"benchmarks/{name}.py", *argv[1:]]
    runpy.run_path(str(HERE / f"{name}.py"), run_name="__main__")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
