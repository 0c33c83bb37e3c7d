"""What an `fpte eval --json` run says beyond its summary: success by object size and by kind
for every strategy, and for one strategy (FPTE by default) the calibration of its executed
grasps' scores (reliability table and diagram, ECE) and abstention (success against coverage
when it abstains below a score threshold, and the widest coverage at a target success).

    python -m fpte.experiments.eval_breakdown EVAL.json [--strategy fpte] [--target 0.97]
        [--out DIR] [--json FILE]

An object's size is the largest side of its bounding box as it stands on the table
(`ObjectSpec.extents`), its kind the name without its trailing number (``bottle_04`` ->
``bottle``); both come from the objects the run names (a built-in set or names, or the mesh
directory, loaded as the run loaded it), or from ``--objects-info FILE`` (JSON ``{name:
{"extent_m": float, "kind": str}}``) for objects that are not at hand.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from fpte._defaults import DEFAULT_MESH_DENSITY
from fpte._figures import pyplot, save_figure
from fpte.errors import ConfigError, DataError
from fpte.experiments.compare import EpisodeRow, wilson
from fpte.experiments.report import abstention_curve

SIZE_EDGES_CM = (0.0, 5.0, 10.0, 15.0, 20.0, 30.0)  # buckets <5, 5-10, 10-15, 15-20, 20-30 (and >= 30)
TARGET_SUCCESS = 0.97
N_BINS = 10


@dataclass(frozen=True)
class ObjectInfo:
    extent_m: float  # largest side of the bounding box as it stands on the table
    kind: str


@dataclass(frozen=True)
class Cell:
    successes: int
    episodes: int
    rate: float  # NaN without episodes
    ci95: tuple[float, float]


@dataclass(frozen=True)
class AbstentionPoint:
    threshold: float  # execute only when the score is >= this
    coverage: float  # episodes executed at this threshold / all episodes
    success_when_covered: float  # successes / episodes executed (NaN when none)


@dataclass(frozen=True)
class EvalBreakdown:
    strategies: tuple[str, ...]
    by_size: dict[str, dict[str, Cell]]  # bucket label -> strategy -> cell
    by_kind: dict[str, dict[str, Cell]]  # kind -> strategy -> cell
    strategy: str  # the strategy of the calibration and abstention
    reliability: dict[str, list[float]]  # `ReliabilityBins.to_dict` of its executed grasps
    ece: float  # NaN when nothing was executed
    abstention: tuple[AbstentionPoint, ...]  # one per distinct score, coverage decreasing
    target: float
    best_coverage_at_target: float  # the widest coverage with success >= target (0 when none)
    threshold_at_target: float  # its threshold (NaN when none)

    def to_dict(self) -> dict[str, Any]:
        from fpte._jsonsafe import finite_json

        return finite_json(asdict(self))  # type: ignore[no-any-return]


def size_bucket(extent_m: float, edges_cm: Sequence[float] = SIZE_EDGES_CM) -> str:
    """``"<5 cm"``, ``"5-10 cm"``, ..., ``">=30 cm"``: the bucket of a largest extent."""
    cm = 100.0 * extent_m
    if not math.isfinite(cm) or cm < 0:
        raise DataError(f"an object's extent must be a finite length >= 0, got {extent_m} m")
    if cm >= edges_cm[-1]:
        return f">={edges_cm[-1]:g} cm"
    k = int(np.searchsorted(edges_cm, cm, side="right")) - 1
    lo, hi = edges_cm[k], edges_cm[k + 1]
    return f"<{hi:g} cm" if lo == 0 else f"{lo:g}-{hi:g} cm"


def kind_of(name: str) -> str:
    """The object's kind: its name without a trailing number (``bottle_04`` -> ``bottle``)."""
    m = re.fullmatch(r"(.+?)[_\-]?\d+", name)
    return m.group(1) if m else name


def rows_from_json(report: Mapping[str, Any]) -> list[EpisodeRow]:
    """The `EpisodeRow`s of an `fpte eval --json` report (keys it does not know are ignored)."""
    if "rows" not in report or not isinstance(report["rows"], list):
        raise DataError("not an `fpte eval --json` report: it has no 'rows' list")
    names = {f.name for f in fields(EpisodeRow)}
    out = []
    for i, r in enumerate(report["rows"]):
        d = {k: v for k, v in r.items() if k in names}
        d["object_name"] = r.get("object")
        if d.get("score") is None:
            d["score"] = float("nan")
        try:
            out.append(EpisodeRow(**d))
        except TypeError as exc:
            raise DataError(f"row {i} of the eval report is not an episode row: {exc}") from exc
    return out


def object_info(report: Mapping[str, Any]) -> dict[str, ObjectInfo]:
    """Size and kind of each object the report's run used, loaded as the run loaded them."""
    cfg = report.get("config", {})
    names = sorted({r["object"] for r in report["rows"]})
    objects = str(cfg.get("objects", ""))
    if Path(objects).expanduser().is_dir():
        from fpte.experiments.evaluate import resolve_objects

        rest, density = cfg.get("mesh_rest_pose", "auto"), cfg.get("mesh_density", DEFAULT_MESH_DENSITY)
        _, specs = resolve_objects(objects, rest, density=density)
        assert specs is not None
        return {n: ObjectInfo(float(specs[n].extents().max()), kind_of(n)) for n in names}
    from fpte.scene.objects import get_object

    return {n: ObjectInfo(float(get_object(n).extents().max()), kind_of(n)) for n in names}


def _cells(
    rows: Sequence[EpisodeRow], key: Mapping[str, str], strategies: Sequence[str]
) -> dict[str, dict[str, Cell]]:
    groups = sorted({key[r.object_name] for r in rows})
    out: dict[str, dict[str, Cell]] = {}
    for g in groups:
        out[g] = {}
        for s in strategies:
            rs = [r for r in rows if r.strategy == s and key[r.object_name] == g]
            ok = sum(r.success for r in rs)
            out[g][s] = Cell(ok, len(rs), ok / len(rs) if rs else float("nan"), wilson(ok, len(rs)))
    return out


def breakdown(
    rows: Sequence[EpisodeRow],
    info: Mapping[str, ObjectInfo],
    strategy: str = "fpte",
    target: float = TARGET_SUCCESS,
    n_bins: int = N_BINS,
) -> EvalBreakdown:
    """The breakdown of ``rows`` (`rows_from_json`); ``info``: each object's size and kind."""
    from fpte.models.calibration import reliability_bins

    if not 0.0 < target <= 1.0:
        raise ConfigError(f"target success must lie in (0, 1], got {target}")
    strategies = tuple(dict.fromkeys(r.strategy for r in rows))
    if strategy not in strategies:
        raise ConfigError(f"strategy {strategy!r} is not in the report (it has {list(strategies)})")
    missing = sorted({r.object_name for r in rows} - set(info))
    if missing:
        raise DataError(f"no size and kind for {missing[:5]}; give them with --objects-info")
    sizes = {n: size_bucket(i.extent_m) for n, i in info.items()}
    order = [
        size_bucket(0.5 * (a + b) / 100) for a, b in zip(SIZE_EDGES_CM[:-1], SIZE_EDGES_CM[1:], strict=True)
    ]
    order.append(size_bucket(SIZE_EDGES_CM[-1] / 100))
    by_size = _cells(rows, sizes, strategies)
    by_size = {b: by_size[b] for b in order if b in by_size}
    by_kind = _cells(rows, {n: i.kind for n, i in info.items()}, strategies)
    mine = [r for r in rows if r.strategy == strategy]
    ex = [r for r in mine if r.executed and math.isfinite(r.score)]
    scores = np.array([r.score for r in ex])
    bins = reliability_bins(scores, np.array([r.success for r in ex], dtype=bool), n_bins) if ex else None
    curve = [  # each distinct score as the threshold, ascending: coverage decreasing
        AbstentionPoint(c["threshold"], c["coverage"], c["success_when_covered"])
        for c in abstention_curve(mine, sorted(set(scores.tolist())))
    ]
    good = [p for p in curve if p.success_when_covered >= target]
    best = max(good, key=lambda p: p.coverage) if good else None
    return EvalBreakdown(
        strategies=strategies,
        by_size=by_size,
        by_kind=by_kind,
        strategy=strategy,
        reliability=bins.to_dict() if bins is not None else {},
        ece=bins.ece if bins is not None else float("nan"),
        abstention=tuple(curve),
        target=float(target),
        best_coverage_at_target=best.coverage if best else 0.0,
        threshold_at_target=best.threshold if best else float("nan"),
    )


def format_breakdown(b: EvalBreakdown) -> str:
    """Markdown tables: success by size and by kind, the reliability table, abstention."""
    lines: list[str] = []
    for title, table in (("largest extent", b.by_size), ("kind", b.by_kind)):
        lines += [f"| {title} | " + " | ".join(b.strategies) + " |", "|---" * (len(b.strategies) + 1) + "|"]
        for g, cells in table.items():
            lines.append(
                f"| {g} | " + " | ".join(f"{c.successes}/{c.episodes}" for c in cells.values()) + " |"
            )
        lines.append("")
    rel = b.reliability
    lines += [f"{b.strategy}: executed grasps' scores against their outcome, ECE {b.ece:.3f}", ""]
    lines += ["| score bin | grasps | mean score | success |", "|---|---|---|---|"]
    for k, n in enumerate(rel.get("counts", [])):
        if n:
            lo, hi = rel["edges"][k], rel["edges"][k + 1]
            mean_p, rate = rel["mean_probability"][k], rel["success_rate"][k]
            lines.append(f"| {lo:.1f}-{hi:.1f} | {n} | {mean_p:.3f} | {rate:.3f} |")
    lines += ["", f"{b.strategy}: abstaining below a score threshold", ""]
    lines += ["| threshold | coverage | success when covered |", "|---|---|---|"]
    shown: set[int] = set()
    for p in b.abstention:  # one row per 10 % of coverage, and the target's
        step = int(math.floor(10 * p.coverage + 1e-9))
        if step not in shown or p.threshold == b.threshold_at_target:
            shown.add(step)
            lines.append(f"| {p.threshold:.4f} | {p.coverage:.2f} | {p.success_when_covered:.3f} |")
    at = (
        f"best coverage at >= {100 * b.target:g}% success: {b.best_coverage_at_target:.2f} "
        f"(abstain below {b.threshold_at_target:.4f})"
        if b.best_coverage_at_target > 0
        else f"no threshold reaches {100 * b.target:g}% success"
    )
    lines += ["", at]
    return "\n".join(lines)


def plot_abstention(b: EvalBreakdown, path: str | Path) -> Path:
    """Success when covered against coverage (PNG), the target line drawn."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(4.8, 3.6))
    ax.plot([p.coverage for p in b.abstention], [p.success_when_covered for p in b.abstention], "o-", ms=3)
    ax.axhline(b.target, color="0.6", ls="--", lw=1, label=f"{100 * b.target:g}% success")
    ax.set_xlabel("coverage (episodes executed)")
    ax.set_ylabel("success when executed")
    ax.set_xlim(0, 1)
    ax.set_title(f"{b.strategy}: abstaining below a score threshold")
    ax.legend(fontsize=8, loc="lower left")
    return save_figure(fig, path)


def write_figures(b: EvalBreakdown, out_dir: str | Path) -> list[Path]:
    """reliability.png and abstention.png in ``out_dir`` (nothing when matplotlib is missing
    or nothing was executed)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return []
    if not b.reliability:
        return []
    from fpte.models.calibration import ReliabilityBins, plot_reliability

    r = b.reliability
    rel = ReliabilityBins(
        np.asarray(r["edges"], dtype=float),
        np.asarray(r["counts"], dtype=int),
        np.asarray(r["mean_probability"], dtype=float),
        np.asarray(r["success_rate"], dtype=float),
    )
    d = Path(out_dir)
    return [
        plot_reliability({b.strategy: rel}, d / "reliability.png", title=f"{b.strategy}: executed grasps"),
        plot_abstention(b, d / "abstention.png"),
    ]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("eval_json", type=Path, help="the file of `fpte eval --json FILE`")
    ap.add_argument("--strategy", default="fpte", help="the strategy of the calibration and abstention")
    ap.add_argument("--target", type=float, default=TARGET_SUCCESS, help="success to reach by abstaining")
    ap.add_argument("--bins", type=int, default=N_BINS, help="reliability bins")
    ap.add_argument("--objects-info", type=Path, default=None, metavar="FILE")
    ap.add_argument(
        "--out", type=Path, default=None, metavar="DIR", help="write the PNGs and breakdown.json here"
    )
    ap.add_argument("--json", type=Path, default=None, metavar="FILE")
    args = ap.parse_args(argv)
    try:
        report = json.loads(args.eval_json.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DataError(f"{args.eval_json}: cannot read an eval report ({exc})") from exc
    rows = rows_from_json(report)
    if args.objects_info is not None:
        raw = json.loads(args.objects_info.read_text())
        info = {n: ObjectInfo(float(v["extent_m"]), str(v.get("kind", kind_of(n)))) for n, v in raw.items()}
    else:
        info = object_info(report)
    b = breakdown(rows, info, args.strategy, args.target, args.bins)
    print(format_breakdown(b))
    text = json.dumps(b.to_dict(), indent=1)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "breakdown.json").write_text(text + "\n")
        for p in write_figures(b, args.out):
            print(f"wrote {p}")
    if args.json is not None:
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
