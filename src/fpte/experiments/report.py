"""`fpte experiment report`: the paper's tables and figures from one resumable job.

Studies (each a set of cells; a cell is an `EvalConfig` run on ``scenes_per_cell`` scenes):
- ``main``: every strategy for every generator x planner on the objects (the test set).
- ``reach``: success against the planner's reach threshold (0.5 ... 5 cm), first generator and
  planner: the traditional pipeline and plan-all-reached accept more as it grows, FPTE does not
  read it.
- ``abstain``: success and coverage against the abstention threshold, read off the ``main``
  cell of the first generator and planner (a post-hoc reading: abstaining only removes
  executions, so no episode is rerun).
- ``env``: novel environments: table heights, the named shelves, clutter with box obstacles; every
  strategy, with the approach's contacts (the target before closing, other objects, the table,
  the obstacles).

Every finished scene is one JSON line per strategy in ``results/episodes.jsonl`` (written as it
finishes); a rerun skips the (cell, scene) pairs already there, so a killed job resumes.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from fpte._defaults import DEFAULT_K, DEFAULT_OVERSAMPLE
from fpte._figures import pyplot, save_figure
from fpte.errors import ConfigError, DataError
from fpte.experiments.compare import EpisodeRow, wilson
from fpte.experiments.evaluate import Environment, EvalConfig, EvalReport, run_eval

STUDIES = ("main", "reach", "abstain", "env")
ALL_STRATEGIES = ("fpte", "traditional", "plan-all-reached")


ENV_TABLE_HEIGHTS = (0.45, 0.6, 0.75, 0.85, 0.95)  # m
ENV_SHELVES = ("tall", "low-deep")  # `fpte.scene.scene_config.SHELVES`
ENV_CLUTTER = (2, 3, 4, 5, 6)  # objects on the table, the target included (and two box obstacles)


def default_environments() -> tuple[Environment, ...]:
    return (
        *(Environment(f"table {h:.2f} m", table_height=h) for h in ENV_TABLE_HEIGHTS),
        *(Environment(f"shelf {s}", shelf=s) for s in ENV_SHELVES),
        *(Environment(f"clutter {n}", clutter=n, boxes=2) for n in ENV_CLUTTER),
    )


@dataclass(frozen=True)
class ReportConfig:
    scenes_per_cell: int = 30
    generators: tuple[str, ...] = ("cvae", "diffusion", "mdn")
    planners: tuple[str, ...] = ("fabrics", "trajopt", "teleport")
    evaluator: str = "evaluator"
    objects: str = "test"
    k: int = DEFAULT_K
    seed: int = 0
    oversample: int = DEFAULT_OVERSAMPLE  # evaluator-guided sampling of every cell
    studies: tuple[str, ...] = STUDIES
    reach_cm: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0, 5.0)
    abstain_thresholds: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
    environments: tuple[Environment, ...] = field(default_factory=default_environments)

    def __post_init__(self) -> None:
        if self.scenes_per_cell < 1 or not self.generators or not self.planners:
            raise ConfigError("ReportConfig: scenes_per_cell >= 1 and at least one generator and planner")
        bad = [s for s in self.studies if s not in STUDIES]
        if bad:
            raise ConfigError(f"unknown studies {bad}; choose from {', '.join(STUDIES)}")

    def cells(self) -> dict[str, EvalConfig]:
        """Every cell of the selected studies, by key ``study/...``."""
        base = EvalConfig(
            objects=self.objects,
            n_scenes=self.scenes_per_cell,
            generator=self.generators[0],
            evaluator=self.evaluator,
            planner=self.planners[0],
            strategies=ALL_STRATEGIES,
            k=self.k,
            seed=self.seed,
            oversample=self.oversample,
        )
        out: dict[str, EvalConfig] = {}
        if "main" in self.studies or "abstain" in self.studies:
            for g in self.generators if "main" in self.studies else self.generators[:1]:
                for p in self.planners if "main" in self.studies else self.planners[:1]:
                    out[f"main/{_label(g)}/{p}"] = replace(base, generator=g, planner=p)
        if "reach" in self.studies:
            for r in self.reach_cm:
                out[f"reach/{r:g}cm"] = replace(base, reach_position_m=r / 100)
        if "env" in self.studies:
            for e in self.environments:
                out[f"env/{e.name}"] = replace(base, environment=e)
        return out


def _label(spec: str) -> str:
    return Path(spec).stem if spec.endswith(".safetensors") else spec


# ----------------------------------------------------------------------------- the results file
def _episodes_file(results: Path) -> Path:
    return results / "episodes.jsonl"


def load_episodes(results: str | os.PathLike[str]) -> dict[str, list[EpisodeRow]]:
    """The finished episodes by cell; a torn last line (a killed writer) is ignored."""
    f = _episodes_file(Path(results))
    out: dict[str, list[EpisodeRow]] = {}
    if not f.exists():
        return out
    lines = f.read_text().splitlines()
    for n, line in enumerate(lines):
        try:
            d = json.loads(line)
        except json.JSONDecodeError as exc:
            if n == len(lines) - 1:
                break
            raise DataError(f"{f}: line {n + 1} is not JSON ({exc}); the file is damaged") from exc
        cell = d.pop("cell")
        d = {
            k: (float("nan") if v is None and k in ("score", "decide_s", "wall_s") else v)
            for k, v in d.items()
        }
        out.setdefault(cell, []).append(EpisodeRow(**d))
    return out


def _job_identity(cfg: ReportConfig) -> dict[str, Any]:
    """What the rows of a results directory depend on: the settings, less the number of scenes
    per cell (scene i of a cell is the same scene at any count, so a job may grow), plus the
    digests of the model files (a shipped name means other weights after a retraining)."""
    from fpte.pipeline.components import mixture_parts, model_spec_file

    ident: dict[str, Any] = json.loads(json.dumps(asdict(cfg)))
    ident.pop("scenes_per_cell")
    digests = {}
    for spec in (*cfg.generators, cfg.evaluator):
        for part, _ in mixture_parts(spec):  # a mixture's parts each (the spec itself names the shares)
            f = model_spec_file(part)
            digests[part] = (
                hashlib.sha256(f.read_bytes()).hexdigest()[:16] if f is not None and f.is_file() else None
            )
    ident["model_digests"] = digests
    if Path(cfg.objects).expanduser().is_dir():  # a mesh directory's scenes take targets in this order
        from fpte.experiments.evaluate import TARGET_ORDER

        ident["target_order"] = TARGET_ORDER
    return ident


GROWABLE = ("generators", "planners")  # a job may append to these (the first of each stays)
# a job may run any of its studies at any time: a cell's key names its study, and no cell's
# settings depend on which other studies were selected
SELECTABLE = ("studies",)
LEGACY_FIELDS = {"oversample": 1}  # what a job file written before a field existed meant


def _extends(have: dict[str, Any], ident: dict[str, Any]) -> bool:
    """Whether ``ident`` is ``have`` with generators or planners appended: every stored cell
    keeps its meaning (the reach and env studies use the first of each) and its weights."""
    for k in GROWABLE:
        old, new = have.get(k, []), ident.get(k, [])
        if new[: len(old)] != old:
            return False
    digests = ident.get("model_digests", {})
    if any(digests.get(m) != d for m, d in have.get("model_digests", {}).items()):
        return False
    rest = lambda d: {k: v for k, v in d.items() if k not in (*GROWABLE, *SELECTABLE, "model_digests")}  # noqa: E731
    return rest(have) == rest(ident)


def job_oversample(results: str | os.PathLike[str]) -> int:
    """The oversampling of the report job in ``results`` (`DEFAULT_OVERSAMPLE` without one)."""
    f = Path(results) / "config.json"
    if not f.exists():
        return DEFAULT_OVERSAMPLE
    return int({**LEGACY_FIELDS, **json.loads(f.read_text())}["oversample"])


def _check_same_job(results: Path, cfg: ReportConfig) -> None:
    ident = _job_identity(cfg)
    f = results / "config.json"
    if f.exists():
        have = {**LEGACY_FIELDS, **json.loads(f.read_text())}
        have.pop("scenes_per_cell", None)
        same = {k: v for k, v in have.items() if k not in SELECTABLE} == {
            k: v for k, v in ident.items() if k not in SELECTABLE
        }
        if not same and not _extends(have, ident):
            diff = sorted(k for k in set(have) | set(ident) if have.get(k) != ident.get(k))
            raise ConfigError(
                f"{results} holds a report job with other settings ({', '.join(diff)}); use another "
                "--results directory or the same settings (--scenes-per-cell and --studies may "
                "change, and generators or planners may be appended)"
            )
    results.mkdir(parents=True, exist_ok=True)
    f.write_text(json.dumps({**ident, "scenes_per_cell": cfg.scenes_per_cell}, indent=1))


def run_report(
    cfg: ReportConfig,
    results: str | os.PathLike[str],
    workers: int = 1,
    ray_address: str | None = None,
    progress: bool = False,
    on_scene: Callable[[str, list[EpisodeRow]], None] | None = None,
) -> dict[str, list[EpisodeRow]]:
    """Run what is missing of every cell, appending each finished scene's rows to the results."""
    res = Path(results)
    _check_same_job(res, cfg)
    done = load_episodes(res)
    with _episodes_file(res).open("a") as fh:
        for key, ecfg in cfg.cells().items():
            have = {r.scene for r in done.get(key, [])}
            todo = [i for i in range(ecfg.n_scenes) if i not in have]
            if not todo:
                continue

            def write(rows: list[EpisodeRow], key: str = key) -> None:
                for r in rows:
                    fh.write(json.dumps({"cell": key, **_finite(asdict(r))}) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
                done.setdefault(key, []).extend(rows)
                if on_scene is not None:
                    on_scene(key, rows)

            run_eval(
                ecfg, workers=workers, ray_address=ray_address, progress=progress, on_scene=write, scenes=todo
            )
    return done


def _finite(d: dict[str, Any]) -> dict[str, Any]:
    from fpte._jsonsafe import finite_json

    out: dict[str, Any] = finite_json(d)
    return out


# ----------------------------------------------------------------------------------- the document
def _report(cfg: ReportConfig, key: str, rows: list[EpisodeRow]) -> EvalReport:
    ecfg = cfg.cells()[key]
    rep = EvalReport(config=ecfg, objects=[])
    rep.rows = sorted(rows, key=lambda r: (r.scene, ecfg.strategies.index(r.strategy)))
    return rep


def abstention_curve(rows: Sequence[EpisodeRow], thresholds: Sequence[float]) -> list[dict[str, float]]:
    """Per threshold t: coverage (episodes executed with score >= t), success overall and
    success among the covered ones, from the rows of one strategy."""
    n = len(rows)
    out = []
    for t in thresholds:
        kept = [r for r in rows if r.executed and r.score >= t]
        ok = sum(r.success for r in kept)
        out.append(
            {
                "threshold": float(t),
                "coverage": len(kept) / n if n else float("nan"),
                "success": ok / n if n else float("nan"),
                "success_when_covered": ok / len(kept) if kept else float("nan"),
            }
        )
    return out


def _rate(rows: Sequence[EpisodeRow], strategy: str) -> tuple[int, int, tuple[float, float]]:
    rs = [r for r in rows if r.strategy == strategy]
    ok = sum(r.success for r in rs)
    return ok, len(rs), wilson(ok, len(rs))


class _Document:
    """The markdown lines and figures of one document being written."""

    def __init__(self, cfg: ReportConfig, episodes: dict[str, list[EpisodeRow]], doc: Path) -> None:
        self.plt = pyplot()
        self.cfg, self.doc = cfg, doc
        self.img = doc.parent / "img" / doc.stem  # results.md -> img/results/: one folder per document
        self.img.mkdir(parents=True, exist_ok=True)
        self.cells = cfg.cells()
        # the scenes of this count only (a results directory may hold a grown job)
        self.episodes = {k: [r for r in v if r.scene < cfg.scenes_per_cell] for k, v in episodes.items()}
        self.md: list[str] = []
        self.written: list[Path] = []

    def keys(self, study: str) -> list[str]:
        return [k for k in self.cells if k.startswith(f"{study}/")]

    def rows(self, key: str) -> list[EpisodeRow]:
        return self.episodes.get(key, [])

    def rate(self, key: str, strategy: str) -> float:
        ok, n, _ = _rate(self.rows(key), strategy)
        return ok / n if n else float("nan")

    def cell_line(self, key: str, strategies: Sequence[str]) -> str:
        cells_s = []
        for s in strategies:
            ok, n, (lo, hi) = _rate(self.rows(key), s)
            cells_s.append(f"{ok}/{n} ({lo:.2f}–{hi:.2f})" if n else "–")
        return " | ".join(cells_s)

    def save(self, fig: Any, name: str) -> str:
        p = save_figure(fig, self.img / name, dpi=110)
        self.written.append(p)
        return os.path.relpath(p, self.doc.parent)

    def bars(self, labels: list[str], rates: dict[str, list[float]], name: str, rotation: float = 0) -> str:
        """A grouped bar chart of success per strategy; the figure's relative path."""
        fig, ax = self.plt.subplots(figsize=(max(4.0, 1.0 * len(labels)), 3.2))
        x = np.arange(len(labels))
        w = 0.8 / max(1, len(rates))
        for j, (s, ys) in enumerate(rates.items()):
            ax.bar(x + (j - (len(rates) - 1) / 2) * w, ys, w, label=s)
        ax.set_xticks(x, labels, fontsize=7, rotation=rotation)
        ax.set_ylim(0, 1)
        ax.set_ylabel("success")
        ax.legend(fontsize=7)
        return self.save(fig, name)


def _main_section(w: _Document) -> None:
    main_keys = w.keys("main")
    if "main" not in w.cfg.studies or not main_keys:
        return
    w.md += ["## Strategies for every generator x planner", ""]
    w.md += [
        "| generator | planner | "
        + " | ".join(ALL_STRATEGIES)
        + " | McNemar p (fpte vs traditional) | fpte vs plan-all-reached: only fpte / only p-a-r, p |"
    ]
    w.md += ["|---" * (4 + len(ALL_STRATEGIES)) + "|"]
    labels: list[str] = []
    rates: dict[str, list[float]] = {s: [] for s in ALL_STRATEGIES}
    for k in main_keys:
        _, g, p = k.split("/", 2)
        rep = _report(w.cfg, k, w.rows(k))
        pt = {(t.a, t.b): t for t in rep.pair_tests()}
        ft, fa = pt.get(("fpte", "traditional")), pt.get(("fpte", "plan-all-reached"))
        p_ft = f"{ft.p_value:.3f}" if ft else "–"
        p_fa = f"{fa.a_only} / {fa.b_only}, {fa.p_value:.3f}" if fa else "–"
        w.md.append(f"| {g} | {p} | {w.cell_line(k, ALL_STRATEGIES)} | {p_ft} | {p_fa} |")
        labels.append(f"{g}\n{p}")
        for s in ALL_STRATEGIES:
            rates[s].append(w.rate(k, s))
    w.md += ["", f"![main]({w.bars(labels, rates, 'main.png')})", ""]


def _reach_section(w: _Document) -> None:
    reach_keys = w.keys("reach")
    if not reach_keys:
        return
    w.md += ["## Success against the reach threshold", ""]
    w.md += ["| threshold | " + " | ".join(ALL_STRATEGIES) + " |"]
    w.md += ["|---" * (1 + len(ALL_STRATEGIES)) + "|"]
    fig, ax = w.plt.subplots(figsize=(4.5, 3.2))
    xs = [w.cells[k].reach_position_m * 100 for k in reach_keys]
    for k, xv in zip(reach_keys, xs, strict=True):
        w.md.append(f"| {xv:g} cm | {w.cell_line(k, ALL_STRATEGIES)} |")
    for s in ALL_STRATEGIES:
        ax.plot(xs, [w.rate(k, s) for k in reach_keys], marker="o", label=s)
    ax.set_xlabel("reach threshold (cm)")
    ax.set_ylabel("success")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7)
    w.md += ["", f"![reach]({w.save(fig, 'reach.png')})", ""]


def _abstain_section(w: _Document) -> None:
    main_keys = w.keys("main")
    if "abstain" not in w.cfg.studies or not main_keys:
        return
    k0 = main_keys[0]
    curve = abstention_curve([r for r in w.rows(k0) if r.strategy == "fpte"], w.cfg.abstain_thresholds)
    w.md += [f"## Abstention (FPTE, cell `{k0}`, read off its episodes)", ""]
    w.md += ["| threshold | coverage | success | success when covered |", "|---|---|---|---|"]
    for c in curve:
        w.md.append(
            f"| {c['threshold']:.2f} | {c['coverage']:.2f} | {c['success']:.2f} "
            f"| {c['success_when_covered']:.2f} |"
        )
    fig, ax = w.plt.subplots(figsize=(4.5, 3.2))
    ts = [c["threshold"] for c in curve]
    ax.plot(ts, [c["coverage"] for c in curve], marker="o", label="coverage")
    ax.plot(ts, [c["success_when_covered"] for c in curve], marker="s", label="success when covered")
    ax.set_xlabel("abstention threshold")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7)
    w.md += ["", f"![abstain]({w.save(fig, 'abstain.png')})", ""]
    if len(main_keys) > 1:
        t = max(w.cfg.abstain_thresholds)
        w.md += [f"Abstaining below {t:.2f} in every `main` cell (FPTE's episodes):", ""]
        w.md += ["| cell | succeeded / covered | coverage | success when covered |", "|---|---|---|---|"]
        for k in main_keys:
            rows = [r for r in w.rows(k) if r.strategy == "fpte"]
            kept = [r for r in rows if r.executed and r.score >= t]
            ok = sum(r.success for r in kept)
            cov = f"{len(kept) / len(rows):.2f}" if rows else "-"
            rate = f"{ok / len(kept):.3f}" if kept else "-"
            w.md.append(f"| {k.removeprefix('main/')} | {ok}/{len(kept)} | {cov} | {rate} |")
        w.md.append("")


def _env_section(w: _Document) -> None:
    from fpte.experiments.evaluate import contact_counts

    env_keys = w.keys("env")
    if not env_keys:
        return
    strat = ALL_STRATEGIES
    w.md += [
        "## Novel environments",
        "",
        "The planner's world holds the table, the shelf and box obstacles, the target's cloud and "
        "every other object's cloud the camera segments; the robot starts at the posture chosen "
        "for the table and the shelf. Contacts: FPTE's executed approaches that touched the target "
        "before closing / another object / the table / an obstacle.",
        "",
        "| environment | " + " | ".join(strat) + " | FPTE − traditional | FPTE contacts | errors |",
        "|---" * (4 + len(strat)) + "|",
    ]
    names: list[str] = []
    ys: dict[str, list[float]] = {s: [] for s in strat}
    for k in env_keys:
        rows = w.rows(k)
        errs = sorted({r.error.split(":")[0] for r in rows if r.error})
        c = contact_counts([r for r in rows if r.strategy == "fpte"])
        n_ex = sum(r.executed for r in rows if r.strategy == "fpte")
        contacts = (
            f"{c['target_contacts']} / {c['other_object_contacts']} / {c['table_contacts']} / "
            f"{c['obstacle_contacts']} of {n_ex}"
        )
        gap = 100 * (w.rate(k, "fpte") - w.rate(k, "traditional"))
        gap_s, contacts = (f"{gap:+.0f} points", contacts) if rows else ("–", "–")  # not run yet
        w.md.append(
            f"| {w.cells[k].environment.name} | {w.cell_line(k, strat)} | {gap_s} | {contacts} "
            f"| {', '.join(errs) or '–'} |"
        )
        names.append(w.cells[k].environment.name)
        for s in strat:
            ys[s].append(w.rate(k, s))
    w.md += _env_totals(w, env_keys)
    short = [w.cells[k].environment.name for k in env_keys if _scenes(w.rows(k)) < w.cells[k].n_scenes]
    if short:  # a study still running, or stopped: its results resume where they ended
        w.md += [
            "",
            f"Not yet at {w.cfg.scenes_per_cell} scenes (the results resume): {', '.join(short)}; "
            "their rows hold the scenes finished so far.",
        ]
    w.md += ["", f"![env]({w.bars(names, ys, 'env.png', rotation=30)})", ""]


def _scenes(rows: Sequence[EpisodeRow]) -> int:
    """How many scenes a cell's rows cover."""
    return len({r.scene for r in rows})


def _env_totals(w: _Document, env_keys: Sequence[str]) -> list[str]:
    """The env study's line over every environment: success per strategy, other-object
    contacts among FPTE's executed approaches."""
    from fpte.experiments.evaluate import contact_counts

    rows = [r for k in env_keys for r in w.rows(k)]
    parts = []
    for s in ALL_STRATEGIES:
        ok, n, (lo, hi) = _rate(rows, s)
        parts.append(f"{ok}/{n} ({lo:.2f}–{hi:.2f})" if n else "–")
    f_rows = [r for r in rows if r.strategy == "fpte"]
    c = contact_counts(f_rows)
    n_ex = sum(r.executed for r in f_rows)
    per = ", ".join(f"{s} {p}" for s, p in zip(ALL_STRATEGIES, parts, strict=True))
    return [
        "",
        f"Over every environment: {per}; FPTE's approaches touched another object in "
        f"{c['other_object_contacts']} of {n_ex} executions.",
    ]


def report_command(cfg: ReportConfig, results: str = "RESULTS") -> str:
    """The `fpte experiment report` command line that runs ``cfg`` (a results directory
    ``results``; the shipped environments, reach thresholds and abstention thresholds)."""
    reach = ",".join(f"{r:g}" for r in cfg.reach_cm)
    return (
        f"fpte experiment report --results {results} --scenes-per-cell {cfg.scenes_per_cell} "
        f"--generators {','.join(cfg.generators)} --planners {','.join(cfg.planners)} "
        f"--evaluator {cfg.evaluator} --objects {cfg.objects} --studies {','.join(cfg.studies)} "
        f"--k {cfg.k} --oversample {cfg.oversample} --seed {cfg.seed}"
        + (f" --reach-cm {reach}" if "reach" in cfg.studies else "")
    )


def write_document(
    cfg: ReportConfig, episodes: dict[str, list[EpisodeRow]], doc: str | os.PathLike[str]
) -> list[Path]:
    """``doc`` (markdown) with a table per study and PNG figures beside it in ``img/<doc's stem>/``;
    returns the files written."""
    doc_p = Path(doc)
    w = _Document(cfg, episodes, doc_p)
    w.md += [
        "# Results",
        "",
        f"Written by `fpte experiment report` ({cfg.scenes_per_cell} scenes per cell, K = {cfg.k}, "
        f"objects `{cfg.objects}`, evaluator `{_label(cfg.evaluator)}`, oversample {cfg.oversample}, "
        f"seed {cfg.seed}). Success with "
        "Wilson 95 % intervals; an episode an error ended counts as a failure.",
        "",
        f"Command: `{report_command(cfg)}`",
        "",
    ]
    for section in (_main_section, _reach_section, _abstain_section, _env_section):
        section(w)
    doc_p.parent.mkdir(parents=True, exist_ok=True)
    doc_p.write_text("\n".join(w.md) + "\n")
    w.written.append(doc_p)
    return w.written
