"""No import cycles at module level among the modules of ``src/fpte``.

The imports a module runs when it is imported (those at module level and in class bodies,
inside ``if`` / ``try`` / ``with`` blocks too, but not under ``if TYPE_CHECKING:`` and not in
functions) are read with `ast`, resolved to fpte modules (``from pkg import name`` loads
``pkg`` and, where there is one, the submodule ``pkg.name``; ``import pkg.mod`` loads
``pkg.mod``), and the strongly connected
components of that graph are the cycles: none may exist unless it is in `KNOWN` (each with the
reason it is still there). Within fpte.grasp and fpte.robot, imports deferred into functions
or kept for the type checker count as well.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src"

# cycles outside fpte.grasp and fpte.robot that are known and being removed elsewhere
KNOWN: set[frozenset[str]] = set()
CLEAN = ("fpte.grasp", "fpte.robot")  # packages that must have no cycle at all
# cycles in them through deferred imports only, outside the grasp heuristic's modules
KNOWN_DEFERRED: set[frozenset[str]] = {
    # robot_model imports self_collision, which imports robot_model, the robot core and
    # torch_kinematics back inside its functions (the robot description's own modules; not the
    # hand's); no module-level import closes it
    frozenset(
        {
            "fpte.robot.chain",
            "fpte.robot.core",
            "fpte.robot.numba_ik",
            "fpte.robot.numba_kinematics",
            "fpte.robot.robot_model",
            "fpte.robot.self_collision",
            "fpte.robot.torch_kinematics",
        }
    ),
}


def module_files(src: Path = SRC) -> dict[str, Path]:
    """Every module of the fpte package: dotted name -> file (a package is its ``__init__``)."""
    out = {}
    for path in sorted((src / "fpte").rglob("*.py")):
        parts = list(path.relative_to(src).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _runtime_imports(body: list[ast.stmt]) -> Iterator[ast.Import | ast.ImportFrom]:
    """The import statements that run when a module body runs."""
    for node in body:
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        elif isinstance(node, ast.If):
            if not _is_type_checking(node.test):
                yield from _runtime_imports(node.body)
            yield from _runtime_imports(node.orelse)
        elif isinstance(node, ast.Try):
            for block in (node.body, node.orelse, node.finalbody, *(h.body for h in node.handlers)):
                yield from _runtime_imports(block)
        elif isinstance(node, ast.With | ast.ClassDef):
            yield from _runtime_imports(node.body)


def _every_import(tree: ast.Module) -> Iterator[ast.Import | ast.ImportFrom]:
    """Every import statement of a module, in functions and under TYPE_CHECKING too."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node


def import_graph(modules: dict[str, Path], every: bool = False) -> dict[str, set[str]]:
    """Module -> the fpte modules its module-level imports load (``every``: or any of its
    imports, deferred into functions or only for the type checker)."""
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        is_pkg = path.name == "__init__.py"
        package = name if is_pkg else name.rpartition(".")[0]
        targets: set[str] = set()
        tree = ast.parse(path.read_text(), str(path))
        for node in _every_import(tree) if every else _runtime_imports(tree.body):
            if isinstance(node, ast.Import):
                bases = [alias.name for alias in node.names]
                for base in bases:
                    while base and base not in modules:
                        base = base.rpartition(".")[0]
                    if base:
                        targets.add(base)
                continue
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - node.level + 1]
                base = ".".join([*anchor, node.module] if node.module else anchor)
            else:
                base = node.module or ""
            if base in modules:  # the package's namespace is read, even for a submodule
                targets.add(base)
            for alias in node.names:
                if f"{base}.{alias.name}" in modules:
                    targets.add(f"{base}.{alias.name}")
        targets.discard(name)
        graph[name] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[frozenset[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = set()
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.add(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(frozenset(comp))
    return out


def _in(package: str, module: str) -> bool:
    return module == package or module.startswith(package + ".")


def test_the_cycle_finder_finds_a_cycle(tmp_path: Path) -> None:
    """A package whose __init__ re-exports a module that imports the package back, and an
    import only under TYPE_CHECKING (no cycle)."""
    pkg = tmp_path / "fpte" / "p"
    pkg.mkdir(parents=True)
    (tmp_path / "fpte" / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("from fpte.p.a import A\n")
    (pkg / "a.py").write_text("from fpte.p import b\nA = 1\n")
    (pkg / "b.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from fpte.p.c import C\n"
    )
    (pkg / "c.py").write_text("from . import a\n\ndef f():\n    from fpte.p import c\n")
    (pkg / "d.py").write_text("from fpte.p import A\n")
    graph = import_graph(module_files(tmp_path))
    assert graph["fpte.p.a"] == {"fpte.p", "fpte.p.b"} and graph["fpte.p.b"] == set()
    assert graph["fpte.p.c"] == {"fpte.p", "fpte.p.a"} and graph["fpte.p.d"] == {"fpte.p"}
    assert cycles(graph) == [frozenset({"fpte.p", "fpte.p.a"})]  # a reads the package it is in
    (pkg / "a.py").write_text("import fpte.p.b as b\nA = 1\n")
    assert cycles(import_graph(module_files(tmp_path))) == []
    (pkg / "b.py").write_text("import fpte.p.d\n")  # a -> b -> d -> p -> a
    assert cycles(import_graph(module_files(tmp_path))) == [
        frozenset({"fpte.p", "fpte.p.a", "fpte.p.b", "fpte.p.d"})
    ]


def test_no_import_cycles_at_module_level() -> None:
    found = cycles(import_graph(module_files()))
    new = [sorted(c) for c in found if c not in KNOWN]
    assert not new, f"import cycles among fpte modules (break them, or list them in KNOWN with why): {new}"


def test_grasp_and_robot_have_no_cycle_even_through_deferred_imports() -> None:
    """In fpte.grasp and fpte.robot no cycle hides behind an import moved into a function or
    under TYPE_CHECKING either: their modules can be read in the order of their imports."""
    modules = module_files()
    graph = import_graph(modules, every=True)
    clean = {m for m in modules if any(_in(p, m) for p in CLEAN)}
    inner = {m: graph[m] & clean for m in clean}
    new = [sorted(c) for c in cycles(inner) if c not in KNOWN_DEFERRED]
    assert not new, f"import cycles in {', '.join(CLEAN)} through deferred imports: {new}"
