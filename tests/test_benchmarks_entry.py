"""`python -m benchmarks`: every benchmark script is listed with what it measures, and runs by name."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def entry(monkeypatch: pytest.MonkeyPatch):  # type: ignore[no-untyped-def]
    monkeypatch.syspath_prepend(str(ROOT))
    import benchmarks.__main__ as entry

    return entry


def test_every_benchmark_is_listed_with_what_it_measures(entry, capsys) -> None:  # type: ignore[no-untyped-def]
    scripts = {p.stem for p in (ROOT / "benchmarks").glob("*.py") if not p.name.startswith("_")}
    listed = entry.benchmarks()
    assert set(listed) == scripts and all(listed.values())
    assert entry.main([]) == 0
    assert len(capsys.readouterr().out.splitlines()) == len(scripts)


def test_a_benchmark_runs_by_name_and_an_unknown_name_is_refused(entry, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(sys, "argv", sys.argv[:])
    with pytest.raises(SystemExit) as exc:
        entry.main(["mesh_placement", "--help"])  # argparse's help: the script ran as __main__
    assert exc.value.code == 0 and "usage" in capsys.readouterr().out.lower()
    assert entry.main(["no_such_bench"]) == 2
    assert "no benchmark" in capsys.readouterr().err
