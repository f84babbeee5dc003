"""The cost of shaping across runs (Bongard 2011): Table II and Fig. 5 per task, Fig. 6 over
all tasks; their text (report.md), figures and the report of a campaign or of run directories.

The report (:func:`write_campaign_report` for a campaign directory, :func:`write_runs_report`
for run directories) groups runs into tasks: the task and, for the arm, its objectives subset.
Runs of one task pool only when their preset and config agree except for ``seed`` and the
keys that never change a run's decisions (``checkpoint_s``, ``lease_s``, the budgets: a budget
only decides when a run ends); runs that differ
are reported as separate groups, labelled by what differs, with a note -- never pooled. Runs of
one seed take the same decisions whatever their stopping, so the step curves (and Fig. 6) use
one run per seed, the one that conquered the most; CPU seconds exist only for the variant a
run ran and come from the runs that ran it. Per task and variant: the mean cumulative cost to
conquer k over the runs that conquered at least k (up to the last k that two runs conquered),
its linear and quadratic fits (r^2, the nonlinear contribution a2 / (a1 + a2) of
a2 k^2 + a1 k + a0), a 95 % bootstrap band over runs (runs resampled whole with
``numpy.random.default_rng(0)``) and a 95 % interval of a2 from the spread of the quadratic
refitted on every resample's mean curve, widened for few runs (``stats.a2_interval``), whose
sign is the call: significantly positive, indistinguishable from 0, or significantly negative.
Symreg runs among them get Fig. 7 (``generations``)."""

from __future__ import annotations

import json
import math
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from evo_iupg.common.core.accounting import VARIANTS
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.task import load_task_class
from evo_iupg.master.analysis.cost_report import cost_model, cost_model_lines, write_cost_model
from evo_iupg.master.analysis.formatting import counted, poly_text, sci
from evo_iupg.master.analysis.generations import DepthResult, write_fig7_tables
from evo_iupg.master.analysis.saveable import saveable_lines
from evo_iupg.master.analysis.sources import (
    RunCosts,
    Sources,
    load_campaign,
    load_campaigns,
    load_run_dirs,
    status_text,
)
from evo_iupg.master.analysis.stats import (
    BOOTSTRAP_SEED,
    LEVEL,
    RESAMPLES,
    Fit,
    Interval,
    a2_call,
    a2_interval,
    bootstrap_mean,
    fit,
)
from evo_iupg.master.rundir import PATH_BYTES

LABELS = {
    "ws0bs0": "no stopping",
    "ws1bs0": "within only",
    "ws0bs1": "between only",
    "ws1bs1": "within and between",
}
REPORT_FILE = "report.md"
#: config keys that never change what a run decides: runs that differ only in them pool. A
#: budget decides only when a run ends: up to there its curve is the one it would have had under
#: any other budget, and the mean at k is over the runs that got to k
BUDGET_KEYS = ("budget.evaluations", "budget.steps", "budget.wall_s", "budget.cpu_s")
IGNORED_KEYS = ("seed", "checkpoint_s", "lease_s", *BUDGET_KEYS)
SHAPING_METRICS = {"steps": "steps simulated", "cpu_s": "CPU seconds"}
FIG6_VARIANT = "ws1bs1"  # Fig. 6 counts what within and between stopping evaluates
#: a curve ends at the last k this many runs conquered (all runs' k when there are fewer)
MIN_RUNS_AT_K = 2
NO_CURVE = "not fitted (nothing conquered)"


@dataclass(frozen=True)
class TaskRuns:
    """The runs of one task (task, arm objectives) and one setup."""

    label: str
    runs: list[RunCosts]
    notes: list[str]


def task_label(task: str, objectives: str | None) -> str:
    return f"{task} {objectives}" if objectives else str(task)


def _shaping_setup(table: dict[str, Any]) -> dict[str, Any]:
    """What runs pooled into one task must agree on: all but seed, stopping and the keys that
    never change a run's decisions. A key the run's config lacks counts at its default: the
    run was set up before the key existed, and a new key's default is the behaviour it had
    (``on_failure`` = stop, say), so it does not split a campaign's older runs off."""
    config = {**_defaults(str(table["task"])), **table["config"]}
    return {"preset": table["preset"], **{k: v for k, v in config.items() if k not in IGNORED_KEYS}}


def _defaults(task: str) -> dict[str, Any]:
    """Every config key of ``task`` at its default; none when the task cannot be loaded here
    (its runs then compare by the keys they hold)."""
    try:
        return {k: f.default for k, f in load_task_class(task).config_fields().items()}
    except BadInput:
        return {}


def _value_text(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))


def _task_order(key: tuple[str, str]) -> tuple[int, str, str]:
    return (0 if key[0] == "quadruped" else 1, key[0], key[1])  # the paper's: locomotion first


def group_tasks(runs: list[RunCosts]) -> list[TaskRuns]:
    """Runs by task (task name, arm objectives), quadruped first. Runs of one task whose
    setups differ (preset, config other than seed, checkpoint_s, lease_s, budgets) become separate
    groups labelled by what differs, with a note; one (seed, stopping) twice is bad input."""
    by_task: dict[tuple[str, str], list[RunCosts]] = {}
    for r in runs:
        key = (str(r.table["task"]), str(r.table.get("objectives") or ""))
        by_task.setdefault(key, []).append(r)
    groups: list[TaskRuns] = []
    for key in sorted(by_task, key=_task_order):
        base = task_label(key[0], key[1] or None)
        setups: dict[str, list[RunCosts]] = {}
        for r in by_task[key]:
            setups.setdefault(json.dumps(_shaping_setup(r.table), sort_keys=True), []).append(r)
        if len(setups) == 1:
            groups.append(TaskRuns(base, by_task[key], []))
            continue
        parsed = [json.loads(s) for s in setups]
        differing = [
            k
            for k in sorted({k for s in parsed for k in s})
            if len({json.dumps(s.get(k), sort_keys=True) for s in parsed}) > 1
        ]
        note = (
            f"{base}: its runs differ in {', '.join(differing)}, so they are reported as "
            f"{len(setups)} separate groups, not pooled"
        )
        for setup, members in zip(parsed, setups.values(), strict=True):
            detail = ", ".join(f"{k}={_value_text(setup.get(k))}" for k in differing)
            groups.append(TaskRuns(f"{base} ({detail})", members, [note]))
    for g in groups:
        seen: dict[tuple[Any, Any], str] = {}
        for r in g.runs:
            key2 = (r.table["seed"], r.table["stopping"])
            if key2 in seen:
                raise BadInput(
                    f"{g.label}: seed {key2[0]}, stopping {key2[1]} given twice "
                    f"({seen[key2]} and {r.name})"
                )
            seen[key2] = r.name
    return groups


def one_run_per_seed(runs: list[RunCosts]) -> list[RunCosts]:
    """One run per seed, the one that conquered the most (ties: the run with both kinds of
    stopping, then the name): runs of one seed take the same decisions whatever their
    stopping, so their step curves are one sample, not several."""
    best: dict[Any, tuple[tuple[int, bool, str], RunCosts]] = {}
    for r in runs:
        rank = (len(r.table["conquered"]["k"]), r.table["variant"] == "ws1bs1", r.name)
        seed = r.table["seed"]
        if seed not in best or rank > best[seed][0]:
            best[seed] = (rank, r)
    return [best[s][1] for s in sorted(best, key=lambda s: (str(type(s)), s))]


# ------------------------------------------------------- Table II and Fig. 5: per task
@dataclass(frozen=True)
class ShapingCurve:
    """One variant and cost metric of one task: the mean cumulative cost to conquer k over
    the runs that conquered at least k, its band, fits and the interval of a2."""

    variant: str
    metric: str
    runs: tuple[str, ...]
    k: np.ndarray  # 1..K, K the last k that min_runs runs conquered (MIN_RUNS_AT_K)
    per_run: np.ndarray  # runs x K, NaN after a run's last conquest
    reached: np.ndarray  # runs that conquered at least k
    mean: np.ndarray
    lo: np.ndarray  # 95 % bootstrap band (NaN for one run)
    hi: np.ndarray
    linear: Fit | None  # None for K < 3
    quadratic: Fit | None
    a2: Interval | None

    @property
    def nonlinear_contribution(self) -> float:
        if self.quadratic is None:
            return math.nan
        a2, a1, _ = self.quadratic.coefficients
        return a2 / (a1 + a2) if (a1 + a2) != 0 else math.nan

    @property
    def call(self) -> str:
        return a2_call(self.a2)


def curve_matrix(rows: list[list[float]]) -> np.ndarray:
    """Cumulative costs at k = 1, 2, ... per run as runs x K, NaN past a run's last k."""
    width = max((len(r) for r in rows), default=0)
    out = np.full((len(rows), width), np.nan)
    for i, row in enumerate(rows):
        out[i, : len(row)] = row
    return out


def shaping_curve(
    variant: str,
    metric: str,
    names: list[str],
    rows: list[list[float]],
    min_runs: int = MIN_RUNS_AT_K,
) -> ShapingCurve | None:
    """The curve of ``rows`` (cumulative cost per conquest, one list per run) up to the last k
    that ``min_runs`` runs conquered; None when no run conquered anything. The mean at k is
    over the runs that conquered k, so a tail of few runs is the mean of the runs that got
    that far: a larger ``min_runs`` trades the curve's length for that."""
    per_run = curve_matrix(rows)
    reached = (~np.isnan(per_run)).sum(axis=0)
    # past the k that fewer than min_runs runs reached, one run would be the mean
    per_run = per_run[:, reached >= min(min_runs, len(rows))]
    if per_run.shape[1] == 0:
        return None
    k = np.arange(1, per_run.shape[1] + 1, dtype=float)
    mean, lo, hi = bootstrap_mean(per_run, np.random.default_rng(BOOTSTRAP_SEED))
    linear = quadratic = a2 = None
    if len(k) >= 3:
        linear, quadratic = fit(k, mean, 1), fit(k, mean, 2)
        a2 = a2_interval(k, per_run)
    return ShapingCurve(
        variant,
        metric,
        tuple(names),
        k,
        per_run,
        reached[: len(k)],
        mean,
        lo,
        hi,
        linear,
        quadratic,
        a2,
    )


@dataclass(frozen=True)
class CurveRuns:
    """Which runs Table II and Fig. 5 average, and how far their curves go."""

    #: the curves end at the last k this many runs conquered
    min_runs: int = MIN_RUNS_AT_K
    #: only the runs that conquered every environment, as the paper averages: then every k
    #: is over the same runs (by default the mean at k is over the runs that conquered k)
    successful_only: bool = False


@dataclass(frozen=True)
class TaskResult:
    label: str
    slug: str
    runs: list[RunCosts]  # every done run of the task and setup
    seed_runs: list[RunCosts]  # one per seed: the step curves and Fig. 6
    curves: dict[tuple[str, str], ShapingCurve]  # (variant, metric)
    notes: list[str]
    envs: dict[int, tuple[float, int]]  # Fig. 6: size -> (mean envs per genome, runs)
    curve_runs: CurveRuns = CurveRuns()

    @property
    def succeeded(self) -> int:
        return sum(bool(r.table["success"]) for r in self.runs)


def task_envs(seed_runs: list[RunCosts]) -> dict[int, tuple[float, int]]:
    """Per training-set size, the mean over runs of each run's mean number of environments
    started per genome by within and between stopping (``FIG6_VARIANT``), with the number of
    runs that evaluated genomes at that size."""
    per_size: dict[int, list[float]] = {}
    for r in seed_runs:
        envs = r.table.get("envs_per_genome")
        if not envs:
            continue
        if envs["envs_by_variant"] is not None:
            counts = envs["envs_by_variant"][FIG6_VARIANT]
        elif r.table["variant"] == FIG6_VARIANT:
            counts = envs["envs_started"]
        else:
            continue
        for size, genomes, n in zip(
            envs["training_set_size"], envs["genomes"], counts, strict=True
        ):
            if genomes:
                per_size.setdefault(int(size), []).append(n / genomes)
    return {n: (float(np.mean(v)), len(v)) for n, v in sorted(per_size.items())}


def _slug(label: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", label.lower()).strip("-") or "task"


def task_result(
    group: TaskRuns, slug: str | None = None, curve_runs: CurveRuns = CurveRuns()
) -> TaskResult:
    """Table II and Fig. 5 of one task: steps of all four variants over one run per seed,
    CPU seconds of each variant over the runs that ran it; each curve over the runs and up
    to the k that ``curve_runs`` says."""
    seed_runs = one_run_per_seed(group.runs)
    pooled, all_runs = seed_runs, group.runs
    if curve_runs.successful_only:
        pooled = [r for r in seed_runs if r.table["success"]]
        all_runs = [r for r in group.runs if r.table["success"]]
    curves: dict[tuple[str, str], ShapingCurve] = {}
    for v in VARIANTS:
        names = [r.name for r in pooled]
        rows = [r.table["conquered"]["steps"][v] for r in pooled]
        c = shaping_curve(v, "steps", names, rows, curve_runs.min_runs)
        if c is not None:
            curves[(v, "steps")] = c
        ran = [r for r in all_runs if r.table["variant"] == v]
        rows = [r.table["conquered"]["cpu_s"] for r in ran]
        c = shaping_curve(v, "cpu_s", [r.name for r in ran], rows, curve_runs.min_runs)
        if c is not None:
            curves[(v, "cpu_s")] = c
    notes = list(group.notes)
    if curve_runs.successful_only:
        notes.append(
            f"Table II and Fig. 5: only the {counted(len(pooled), 'successful run')} of "
            f"{len(seed_runs)} (every environment conquered), as the paper averages"
        )
    if len(seed_runs) < len(group.runs):
        notes.append(
            f"steps and Fig. 6: one run per seed ({len(seed_runs)} of {len(group.runs)} runs; "
            "runs of one seed take the same decisions whatever their stopping, so they are "
            "one sample): the one that conquered the most"
        )
    return TaskResult(
        group.label,
        slug or _slug(group.label),
        group.runs,
        seed_runs,
        curves,
        notes,
        task_envs(seed_runs),
        curve_runs,
    )


# ------------------------------------------------------------- Fig. 6: over all tasks
@dataclass(frozen=True)
class Fig6:
    sizes: np.ndarray  # training-set sizes
    mean: np.ndarray  # mean over the tasks with genomes at that size
    tasks: np.ndarray  # how many tasks that is
    per_task: dict[str, dict[int, float]]
    linear: Fit | None  # None for fewer than 3 sizes
    quadratic: Fit | None


def fig6_fit(per_task: dict[str, dict[int, float]]) -> Fig6:
    """Mean environments evaluated per genome against training-set size, averaged over tasks
    (each task weighs the same, whatever its number of runs), with the linear and quadratic
    fits of that mean."""
    sizes = sorted({n for d in per_task.values() for n in d})
    values = [[d[n] for d in per_task.values() if n in d] for n in sizes]
    x = np.array(sizes, dtype=float)
    mean = np.array([np.mean(v) for v in values], dtype=float)
    linear = quadratic = None
    if len(sizes) >= 3:
        linear, quadratic = fit(x, mean, 1), fit(x, mean, 2)
    tasks = np.array([len(v) for v in values], dtype=int)
    return Fig6(x, mean, tasks, per_task, linear, quadratic)


# --------------------------------------------------------------------------- the text
def _ci(mean: float, lo: float, hi: float) -> str:
    if not math.isfinite(lo):
        return f"{sci(mean)} [n/a: one run]"
    return f"{sci(mean)} [{sci(lo)}, {sci(hi)}]"


def _fit_cells(c: ShapingCurve) -> list[str]:
    if c.linear is None or c.quadratic is None:
        return ["-", "-", "-", "-", "-", "-", c.call]
    a2 = c.a2
    assert a2 is not None
    return [
        poly_text(c.linear.coefficients, "k"),
        f"{c.linear.r2:.4f}",
        poly_text(c.quadratic.coefficients, "k"),
        f"{c.quadratic.r2:.4f}",
        f"{c.nonlinear_contribution:.3f}",
        _ci(a2.mean, a2.lo, a2.hi),
        c.call,
    ]


def _curve_table(r: TaskResult, metric: str) -> list[str]:
    lines = [
        "| variant | runs | mean at the last k [95 % CI] | linear fit | r^2 "
        "| quadratic fit | r^2 | a2/(a1+a2) | a2 [95 % CI] | a2 is |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for v in VARIANTS:
        c = r.curves.get((v, metric))
        if c is None:
            continue
        last = len(c.k) - 1
        cells = [
            f"{v} ({LABELS[v]})",
            str(len(c.runs)),
            f"k = {last + 1} ({_plural(int(c.reached[last]), 'run')}): "
            f"{_ci(c.mean[last], c.lo[last], c.hi[last])}",
            *_fit_cells(c),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _points_table(r: TaskResult, metric: str) -> list[str]:
    """The points of Fig. 5: each variant's mean cumulative cost at every k."""
    curves = [(v, r.curves[(v, metric)]) for v in VARIANTS if (v, metric) in r.curves]
    width = max(len(c.k) for _, c in curves)
    lines = [
        "| variant | " + " | ".join(f"k = {k}" for k in range(1, width + 1)) + " |",
        "|---|" + "---|" * width,
    ]
    for v, c in curves:
        cells = [sci(m) for m in c.mean] + ["-"] * (width - len(c.k))
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    return lines


def _reach_lines(r: TaskResult) -> list[str]:
    reach = [len(run.table["conquered"]["k"]) for run in r.seed_runs]
    most = max(reach, default=0)
    if most == 0:
        return ["no run conquered an environment"]
    c = r.curves.get(("ws0bs0", "steps"))
    ks = [str(k) for k in range(1, most + 1)]
    lines = [
        "| k | " + " | ".join(ks) + " |",
        "|---|" + "---|" * len(ks),
        "| runs that conquered k | "
        + " | ".join(str(sum(n >= k for n in reach)) for k in range(1, most + 1))
        + " |",
    ]
    if c is None:
        lines += ["", "no Table II or Fig. 5: none of the runs they average conquered anything"]
    elif len(c.k) < most:
        lines += [
            "",
            f"the curves end at k = {len(c.k)}: fewer than "
            f"{counted(r.curve_runs.min_runs, 'run')} conquered more",
        ]
    return lines


def _saved(totals: dict[str, float] | None, v: str) -> str:
    if not totals or not totals["ws0bs0"]:
        return "-"
    return f"{100.0 * (1.0 - totals[v] / totals['ws0bs0']):.1f} %"


def _per_genome(run: RunCosts, v: str) -> str:
    envs = run.table.get("envs_by_variant")
    return f"{envs[v] / run.table['evaluations']:.2f}" if envs and run.table["evaluations"] else "-"


def _best_text(table: dict[str, Any]) -> str:
    best = table.get("front_best")
    if not best:
        return "-"
    names = table.get("objective_names") or [""] * len(best)
    return ", ".join(f"{n} {b:.3f}".strip() for n, b in zip(names, best, strict=True))


def run_lines(r: TaskResult) -> list[str]:
    """One row per run: how far it got, its final front's best value of each objective, what
    ended it, its CPU per step, and over the whole run the steps each variant saves against no
    stopping and the environments started per evaluation."""
    lines = [
        "Per run: the best value of each objective on the final front; CPU per step simulated "
        "(under a CPU budget a busier or slower machine simulates fewer steps); steps saved "
        "against no stopping (ws0bs0) over the whole run; environments started per evaluation:",
        "",
        "| run | seed | stopping | conquered | best on the front | evaluations | ended by "
        "| CPU s | steps simulated | CPU us/step | saved, ws1bs0 | saved, ws0bs1 "
        "| saved, ws1bs1 | envs/eval, ws0bs0 | envs/eval, ws1bs1 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for run in sorted(r.runs, key=lambda run: (_seed_key(run.table["seed"]), run.name)):
        t = run.table
        totals = t.get("steps_by_variant")
        cells = [
            run.name,
            str(t["seed"]),
            str(t["stopping"]),
            str(len(t["conquered"]["k"])) + (" (all)" if t["success"] else ""),
            _best_text(t),
            str(t["evaluations"]),
            str(t["stop_reason"]),
            f"{t['cpu_s']:.0f}",
            sci(t["steps_simulated"]),
            f"{1e6 * t['cpu_s'] / t['steps_simulated']:.0f}" if t["steps_simulated"] else "-",
            *(_saved(totals, v) for v in ("ws1bs0", "ws0bs1", "ws1bs1")),
            *(_per_genome(run, v) for v in ("ws0bs0", "ws1bs1")),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def _by_stopping(runs: list[RunCosts]) -> str:
    counts: dict[str, list[int]] = {}
    for r in runs:
        row = counts.setdefault(str(r.table["stopping"]), [0, 0])
        row[0] += bool(r.table["success"])
        row[1] += 1
    return ", ".join(f"{s} {a}/{n}" for s, (a, n) in sorted(counts.items()))


def _seed_key(seed: Any) -> tuple[str, Any]:
    return (str(type(seed)), seed)


def _seeds_text(r: TaskResult) -> str:
    seeds = sorted({run.table["seed"] for run in r.runs}, key=_seed_key)
    return " ".join(map(str, seeds))


def task_text(r: TaskResult) -> list[str]:
    n, ok = len(r.runs), r.succeeded
    stops = [str(run.table["stopping"]) for run in r.runs]
    lines = [
        f"## {r.label}",
        "",
        f"runs: {n} (seeds {_seeds_text(r)}; stopping "
        + ", ".join(f"{k} {v}" for k, v in sorted(Counter(stops).items()))
        + f"); preset {r.runs[0].table['preset']}; success {ok} of {n} "
        f"({100.0 * ok / n:.0f} %)",
    ]
    lines += [f"note: {note}" for note in r.notes]
    lines += ["", *run_lines(r)]
    saveable = saveable_lines(r.runs)
    if saveable:
        lines += ["", *saveable]
    lines += ["", *_reach_lines(r)]
    if ("ws0bs0", "steps") not in r.curves:
        return lines
    lines += [
        "",
        "Table II, cumulative steps simulated to conquer k (mean over the runs that conquered "
        "k; all four variants from the exact counterfactuals of the same runs; fits "
        "a2 k^2 + a1 k + a0):",
        "",
        *_curve_table(r, "steps"),
        "",
        "Mean cumulative steps simulated to conquer k (the points of Fig. 5):",
        "",
        *_points_table(r, "steps"),
        "",
        "Table II, cumulative CPU seconds to conquer k (master and workers, this machine; "
        "each variant over the runs that ran it):",
        "",
        *_curve_table(r, "cpu_s"),
        "",
        f"![Fig. 5: {r.label}](fig5-{r.slug}.png)",
    ]
    return lines


def summary_lines(results: list[TaskResult]) -> list[str]:
    lines = [
        "## Summary: the quadratic term a2 of the mean cost curve (steps simulated)",
        "",
        "By a2's 95 % bootstrap interval over runs: significantly positive (the cost grows "
        "faster than linearly in k), indistinguishable from 0, or significantly negative.",
        "",
        "| task | runs | success | " + " | ".join(f"{v} ({LABELS[v]})" for v in VARIANTS) + " |",
        "|---|---|---|" + "---|" * len(VARIANTS),
    ]
    sentences = []
    for r in results:
        calls = {v: (r.curves[(v, "steps")].call if (v, "steps") in r.curves else NO_CURVE)
                 for v in VARIANTS}  # fmt: skip
        lines.append(
            f"| {r.label} | {len(r.runs)} ({_plural(len(r.seed_runs), 'seed')}) "
            f"| {100.0 * r.succeeded / len(r.runs):.0f} % | "
            + " | ".join(calls[v] for v in VARIANTS)
            + " |"
        )
        by_call: dict[str, list[str]] = {}
        for v in VARIANTS:
            by_call.setdefault(calls[v], []).append(v)
        parts = [f"{call} for {', '.join(vs)}" for call, vs in by_call.items()]
        sentences.append(f"- {r.label}: a2 is " + "; ".join(parts) + ".")
    return [*lines, "", *sentences]


def success_lines(results: list[TaskResult]) -> list[str]:
    lines = [
        "## Success rate per task (every environment conquered)",
        "",
        "| task | runs | succeeded | success rate | by stopping (succeeded/runs) |",
        "|---|---|---|---|---|",
    ]
    for r in results:
        n, ok = len(r.runs), r.succeeded
        lines.append(
            f"| {r.label} | {n} | {ok} | {100.0 * ok / n:.0f} % | {_by_stopping(r.runs)} |"
        )
    return lines


def fig6_lines(results: list[TaskResult], f: Fig6) -> list[str]:
    with_envs = [r for r in results if r.envs]
    lines = [
        "## Fig. 6: environments evaluated per genome against training-set size",
        "",
        f"Init and child evaluations; environments started by {FIG6_VARIANT} (within and "
        "between stopping), exact counterfactuals from where each evaluation's bound was first "
        "dominated, so runs without stopping count too. Per task the mean over its runs (one "
        "per seed) of each run's mean; then the mean over tasks. Without between stopping "
        "every genome starts all of them (the training-set size).",
        "",
    ]
    if not with_envs:
        return [*lines, "no run recorded environments per genome"]
    lines += [
        "| training-set size | mean over tasks | " + " | ".join(r.label for r in with_envs) + " |",
        "|---|---|" + "---|" * len(with_envs),
    ]
    for size, mean, tasks in zip(f.sizes, f.mean, f.tasks, strict=True):
        cells = []
        for r in with_envs:
            value = r.envs.get(int(size))
            cells.append("-" if value is None else f"{value[0]:.3f} ({_plural(value[1], 'run')})")
        tasks_text = _plural(int(tasks), "task")
        lines.append(f"| {int(size)} | {mean:.3f} ({tasks_text}) | " + " | ".join(cells) + " |")
    lines.append("")
    if f.linear is None or f.quadratic is None:
        lines.append("fits: fewer than 3 training-set sizes")
    else:
        lines += [
            f"linear fit: {poly_text(f.linear.coefficients)}, r^2 = {f.linear.r2:.4f}",
            f"quadratic fit: {poly_text(f.quadratic.coefficients)}, r^2 = {f.quadratic.r2:.4f}",
        ]
    return [*lines, "", "![Fig. 6](fig6.png)"]


def shaping_text(
    sources: Sources,
    results: list[TaskResult],
    f: Fig6 | None,
    command: str,
    notes: list[str] = (),
    sections: list[str] = (),
) -> str:
    """report.md: the sources, the summary of a2 and the success rates, each task's tables,
    Fig. 6, then ``sections`` (lines: the cost model's)."""
    reported = len(sources.runs)
    lines = [
        "# Cost of shaping per stopping variant (Bongard 2011, Table II, Fig. 5, Fig. 6)",
        "",
        f"made by: {command}",
        f"source: {sources.description}: {counted(sources.total, 'run')}, {reported} done and "
        "reported",
    ]
    if sources.left_out:
        lines.append(
            f"left out: {_plural(sum(sources.left_out.values()), 'run')} not done yet "
            f"({status_text(sources.left_out)})"
        )
    lines += [
        f"bootstrap: {RESAMPLES} resamples of the runs (numpy default_rng({BOOTSTRAP_SEED})), "
        f"{100 * LEVEL:.0f} % percentile bands of the mean cost; a2's {100 * LEVEL:.0f} % "
        "interval is a2 +- t(n-1) sqrt(n/(n-1)) times the spread of the quadratic refitted to "
        "every resample's mean curve (n runs; percentile intervals of few runs are too narrow)",
        "costs: steps simulated (machine-independent; all four variants from the exact "
        "counterfactuals every run records) and CPU seconds (this machine; only for the "
        "variant a run ran). The mean at k is over the runs that conquered at least k.",
        "pooling: runs of one task pool only when preset and config agree except seed and "
        f"{', '.join(k for k in IGNORED_KEYS if k != 'seed')}; runs that differ are reported "
        "as separate groups",
    ]
    lines += [f"note: {note}" for note in notes]
    if results:
        lines += ["", *summary_lines(results), "", *success_lines(results)]
        for r in results:
            lines += ["", *task_text(r)]
        if f is not None:
            lines += ["", *fig6_lines(results, f)]
    if sections:
        lines += ["", *sections]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------ the figures
VARIANT_STYLE = {  # the paper's markers: squares, light and dark triangles, circles
    "ws0bs0": ("s", "tab:red"),
    "ws1bs0": ("^", "tab:orange"),
    "ws0bs1": ("o", "tab:green"),
    "ws1bs1": ("v", "tab:blue"),
}


def draw_fig5(r: TaskResult) -> Any:
    """Steps and CPU seconds against k: per variant the mean over runs (markers), its 95 %
    bootstrap band and the quadratic fit (dotted)."""
    from evo_iupg.master.report import _new_figure
    from matplotlib.ticker import MaxNLocator

    fig = _new_figure(8.0)
    axes = fig.subplots(2, 1, sharex=True)
    for ax, (metric, unit) in zip(axes, SHAPING_METRICS.items(), strict=True):
        for v in VARIANTS:
            c = r.curves.get((v, metric))
            if c is None:
                continue
            marker, colour = VARIANT_STYLE[v]
            label = f"{v} ({LABELS[v]}), {counted(len(c.runs), 'run')}"
            if c.quadratic is not None:
                label += f"; a2 {c.call}"
            ax.plot(c.k, c.mean, marker, ms=5, mfc="none", color=colour, label=label)
            if np.isfinite(c.lo).any():
                ax.fill_between(c.k, c.lo, c.hi, color=colour, alpha=0.15, lw=0)
            if c.quadratic is not None:
                ax.plot(c.k, np.polyval(c.quadratic.coefficients, c.k), ":", color=colour)
        ax.set_ylabel(f"cumulative {unit}")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", fontsize="small")
    axes[-1].set_xlabel("environments conquered (k)")
    axes[-1].xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle(
        f"Fig. 5: {r.label}, cost of shaping (mean over the runs that conquered k, "
        "95 % bootstrap band, quadratic fit)",
        fontsize="medium",
    )
    return fig


def draw_fig6(f: Fig6) -> Any:
    from evo_iupg.master.report import REFERENCE, _new_figure
    from matplotlib.ticker import MaxNLocator

    fig = _new_figure(5.0)
    ax = fig.subplots(1, 1)
    ax.plot(f.sizes, f.sizes, **REFERENCE, label="without between stopping (every one)")
    for label, d in f.per_task.items():
        sizes = sorted(d)
        ax.plot(sizes, [d[n] for n in sizes], "-", lw=0.8, alpha=0.6, label=label)
    ax.plot(f.sizes, f.mean, "ko", label="mean over tasks")
    if f.linear is not None and f.quadratic is not None:
        x = np.linspace(f.sizes[0], f.sizes[-1], 100)
        ax.plot(x, np.polyval(f.linear.coefficients, x), "k:",
                label=f"linear fit, r$^2$ = {f.linear.r2:.3f}")  # fmt: skip
        ax.plot(x, np.polyval(f.quadratic.coefficients, x), "k-",
                label=f"quadratic fit, r$^2$ = {f.quadratic.r2:.3f}")  # fmt: skip
    ax.set(xlabel="training-set size", ylabel="environments evaluated per genome")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize="small")
    fig.suptitle(
        f"Fig. 6: mean environments evaluated per genome ({FIG6_VARIANT}), over all tasks",
        fontsize="medium",
    )
    return fig


def crowding_savings_lines(runs: list[RunCosts]) -> list[str]:
    """The savings of each crowding (symreg) run against no stopping, from the exact
    counterfactuals every run records: a table that needs no run without stopping."""
    rows = []
    for r in runs:
        by_variant = r.table.get("steps_by_variant")
        if not isinstance(by_variant, dict) or not by_variant.get("ws0bs0"):
            continue
        full = by_variant["ws0bs0"]
        saved = " | ".join(
            f"{100.0 * (1.0 - by_variant[v] / full):.1f} %" for v in ("ws1bs0", "ws0bs1", "ws1bs1")
        )
        steps, errors = r.table.get("steps") or [None], r.table.get("best_error") or [None]
        error = errors[-1]
        rows.append(
            f"| {r.name} | {r.table.get('seed')} | {r.table.get('stopping')} "
            f"| {len(r.table.get('generation') or [])} | {steps[-1]} | {full} "
            f"| {saved} "
            f"| {'-' if error is None else f'{float(error):.4g}'} |"
        )
    if not rows:
        return []
    return [
        "",
        "## Savings per run (symreg: point evaluations against no stopping)",
        "",
        "| run | seed | stopping | generations | point evaluations | without stopping "
        "| saved: ws1bs0 | ws0bs1 | ws1bs1 | best error |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *rows,
    ]


# -------------------------------------------------------------------------- writing
def write_shaping_report(
    sources: Sources,
    out_dir: Path,
    command: str,
    depth: int | None = None,
    curve_runs: CurveRuns = CurveRuns(),
) -> tuple[str, list[Path], list[DepthResult]]:
    """report.md, fig5-<task>.png/.svg per task, fig6.png/.svg and the cost model
    (cost_model.json, cost-model-<task>.png/.svg: ``cost_report``) for the Pareto-GA runs of
    ``sources`` (curves over the runs ``curve_runs`` says); Fig. 7 (fig7.*) for its symreg
    runs. Returns the text, the paths written and Fig. 7's per-depth results
    (check their ``mismatches``)."""
    from evo_iupg.master.report import _save

    shaping = [r for r in sources.runs if r.shaping]
    crowding = [r for r in sources.runs if not r.shaping]
    groups = group_tasks(shaping)
    slugs: list[str] = []
    for g in groups:
        slug = _slug(g.label)
        slugs.append(slug if slug not in slugs else f"{slug}-{len(slugs) + 1}")
    results = [task_result(g, s, curve_runs) for g, s in zip(groups, slugs, strict=True)]
    per_task = {r.label: {n: v for n, (v, _) in r.envs.items()} for r in results if r.envs}
    f6 = fig6_fit(per_task) if results else None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    notes: list[str] = []
    fig7: list[DepthResult] = []
    tasks = ", ".join(sorted({str(r.table.get("task")) for r in crowding}))
    if any(r.table.get("target_depth") is not None for r in crowding):
        try:
            _, paths, fig7 = write_fig7_tables(
                [(r.name, r.table) for r in crowding], out_dir, command, depth
            )
            written += paths
            notes.append(f"{tasks}: {counted(len(crowding), 'run')}, Fig. 7 in fig7.txt")
        except BadInput as exc:
            if depth is not None:
                raise
            notes.append(f"{tasks}: {counted(len(crowding), 'run')} left out of Fig. 7 ({exc})")
            notes.append(
                "Fig. 7 compares each seed's run without stopping to its run with it: give "
                'the plan stopping = ["none", "both"] (the savings per run are below)'
            )
    elif depth is not None:
        raise BadInput("--depth applies to Fig. 7: these runs hold no symreg run")
    elif crowding:  # crowding tasks other than symreg: Fig. 7 is per target depth
        runs = counted(len(crowding), "run")
        notes.append(f"{tasks}: {runs}, not in Fig. 7 (per symreg target depth)")
    for r in results:
        if r.curves:  # a task whose runs conquered nothing has no Fig. 5
            written += _save(draw_fig5(r), out_dir, f"fig5-{r.slug}")
    if f6 is not None and f6.sizes.size:
        written += _save(draw_fig6(f6), out_dir, "fig6")
    sections: list[str] = []
    if results:
        model = cost_model(
            [(r.label, r.slug, [(run.name, run.table) for run in r.seed_runs]) for r in results],
            command,
        )
        written += write_cost_model(model, out_dir)
        sections = cost_model_lines(model)
    sections = [*crowding_savings_lines(crowding), *sections]
    text = shaping_text(sources, results, f6, command, notes, sections)
    (out_dir / REPORT_FILE).write_text(text, encoding="utf-8", errors=PATH_BYTES)
    written.append(out_dir / REPORT_FILE)
    return text, written, fig7


def write_campaign_report(
    campaign_dir: Path,
    out_dir: Path | None,
    command: str,
    depth: int | None = None,
    curve_runs: CurveRuns = CurveRuns(),
) -> tuple[str, list[Path], list[DepthResult]]:
    """:func:`write_shaping_report` of a campaign directory's done runs (default out:
    CAMPAIGN_DIR/report)."""
    out = Path(out_dir) if out_dir is not None else Path(campaign_dir) / "report"
    return write_shaping_report(load_campaign(campaign_dir), out, command, depth, curve_runs)


def write_campaigns_report(
    campaign_dirs: list[Path],
    out_dir: Path,
    command: str,
    depth: int | None = None,
    curve_runs: CurveRuns = CurveRuns(),
) -> tuple[str, list[Path], list[DepthResult]]:
    """:func:`write_shaping_report` of the done runs of several campaign directories."""
    return write_shaping_report(
        load_campaigns(campaign_dirs), Path(out_dir), command, depth, curve_runs
    )


def write_runs_report(
    run_dirs: list[Path], out_dir: Path, command: str, curve_runs: CurveRuns = CurveRuns()
) -> tuple[str, list[Path], list[DepthResult]]:
    """:func:`write_shaping_report` of finished robot run directories."""
    return write_shaping_report(load_run_dirs(run_dirs), Path(out_dir), command, None, curve_runs)
