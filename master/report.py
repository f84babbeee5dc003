"""Figures and a text summary of a run directory (finished or interrupted).

:func:`write_report` is the only function that touches files. Everything else turns the event
stream of ``events.jsonl`` into plain series, one value per evaluation event (the x axis of the
Pareto-GA figure is "evaluations so far", counting evaluation events only) or per generation.

- Pareto-GA runs (evaluation events whose ``fitness`` is a list) get the paper's Fig. 3 as
  ``fig3.png``/``fig3.svg``: (a) best and mean scalar fitness (the product of the objectives)
  over the same window, the last ``population`` completed evaluations, (b) front size,
  (c) environments started per genome, grey: the training-set size (what every genome starts
  without between stopping), (d) steps per genome, grey: the started environments run in full
  (without within stopping); dashed vertical lines mark shaping events.
- Crowding runs (``generation`` events), whatever their task, get
  ``generations.png``/``generations.svg``: best and mean error per generation and the
  cumulative cost in steps and CPU seconds.
- Every run gets ``summary.txt``.

Figures are drawn with matplotlib's object-oriented API on Agg canvases (no pyplot, no window).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.progress import Snapshot, saving_notes
from evo_iupg.master.pruners import format_pruner_table, run_pruner_table
from evo_iupg.master.rundir import (
    CONFIG,
    EVENTS,
    PATH_BYTES,
    SUMMARY,
    check_log_against_summary,
    read_json,
)

Event = dict[str, Any]
BASELINE = "ws0bs0"
VARIANT_ORDER = ("ws0bs0", "ws1bs0", "ws0bs1", "ws1bs1")


@dataclass(frozen=True)
class RunData:
    """What a run directory holds, parsed."""

    run_dir: Path
    spec: dict[str, Any]  # config.json: task, preset, stopping, config
    events: list[Event]
    summary: dict[str, Any] | None  # None when summary.json is missing (interrupted run)
    malformed_lines: int

    @property
    def population(self) -> int:
        return int(self.spec.get("config", {}).get("population", 1)) or 1


# ------------------------------------------------------------------------ reading
def parse_event_lines(lines: Iterable[str]) -> tuple[list[Event], int]:
    """Events of JSON lines and the number of malformed lines skipped (blank lines are ignored).

    A line is malformed when it is not valid JSON or not a JSON object with a string ``type``.
    """
    events: list[Event] = []
    bad = 0
    for line in lines:
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            bad += 1
            continue
        if not isinstance(row, dict) or not isinstance(row.get("type"), str):
            bad += 1
            continue
        events.append(row)
    return events, bad


def load_run(run_dir: Path) -> RunData:
    """Read a run directory; raises BadInput (one line, naming the file) when it is unusable."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise BadInput(f"{run_dir}: run directory does not exist")
    events_path = run_dir / EVENTS
    try:
        with open(events_path, encoding="utf-8", errors="replace") as fh:
            events, bad = parse_event_lines(fh)
    except FileNotFoundError:
        raise BadInput(f"{events_path}: no such file") from None
    except OSError as exc:
        raise BadInput(f"{events_path}: cannot read ({exc.strerror})") from None
    if not events:
        detail = f" ({bad} malformed lines)" if bad else ""
        raise BadInput(f"{events_path}: no events{detail}")
    spec = read_json(run_dir / CONFIG)
    if not isinstance(spec, dict):
        raise BadInput(f"{run_dir / CONFIG}: not a JSON object")
    summary: dict[str, Any] | None = None
    if (run_dir / SUMMARY).exists():
        loaded = read_json(run_dir / SUMMARY)
        if not isinstance(loaded, dict):
            raise BadInput(f"{run_dir / SUMMARY}: not a JSON object")
        summary = loaded
    check_log_against_summary(run_dir, events, summary)  # a finished run's log
    return RunData(run_dir, spec, events, summary, bad)


# ------------------------------------------------------------------------ series
def evaluations(events: Sequence[Event]) -> list[Event]:
    """The evaluation events, in order: element ``i`` is evaluation number ``i + 1``."""
    return [e for e in events if e.get("type") == "evaluation"]


def is_pareto(events: Sequence[Event]) -> bool:
    """A Pareto-GA run logs a fitness vector per evaluation (crowding logs a scalar)."""
    return any(isinstance(e.get("fitness"), list) for e in evaluations(events))


def is_stopped(event: Event) -> bool:
    return event.get("stopped_env") is not None or event.get("stopped_reason") is not None


def product_fitness(fitness: Sequence[float] | None) -> float | None:
    """The scalar fitness of a fitness vector: the product of its objective values."""
    if fitness is None:
        return None
    return math.prod(float(x) for x in fitness)


def scalar_fitness(evals: Sequence[Event]) -> list[float | None]:
    """Product fitness per evaluation; None for stopped evaluations (their fitness is a bound)
    and for re-evaluations (their logged fitness is still the one over the old training set)."""
    out: list[float | None] = []
    for e in evals:
        if is_stopped(e) or e.get("kind") == "reeval":
            out.append(None)
        else:
            out.append(product_fitness(e.get("fitness")))
    return out


def window_stats(values: Sequence[float | None], window: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and maximum, at each index, of the last ``window`` known values up to it (entries
    that are None are skipped, so the window reaches back over them): both over the same set of
    values, so the maximum is never below the mean, and NaN only before the first known value.
    """
    if window < 1:
        raise ValueError("window must be at least 1")
    mean = np.full(len(values), np.nan)
    best = np.full(len(values), np.nan)
    known = np.array([float(v) for v in values if v is not None], dtype=float)
    if not len(known):
        return mean, best
    w = min(window, len(known))
    # known value number c (1-based) closes the window known[max(0, c - w):c]
    k_mean = np.empty(len(known))
    k_best = np.empty(len(known))
    k_mean[: w - 1] = np.cumsum(known[: w - 1]) / np.arange(1, w)
    k_best[: w - 1] = np.maximum.accumulate(known[: w - 1])
    full = np.lib.stride_tricks.sliding_window_view(known, w)
    k_mean[w - 1 :] = full.mean(axis=1)
    k_best[w - 1 :] = full.max(axis=1)
    k_mean = np.minimum(k_mean, k_best)  # a rounding of the mean must not lift it above the max
    count = np.cumsum([v is not None for v in values])
    seen = count > 0
    mean[seen] = k_mean[count[seen] - 1]
    best[seen] = k_best[count[seen] - 1]
    return mean, best


def shaping_indices(events: Sequence[Event]) -> list[int]:
    """For each shaping event, the number of evaluation events before it in the stream."""
    out, n = [], 0
    for e in events:
        if e.get("type") == "evaluation":
            n += 1
        elif e.get("type") == "shaping":
            out.append(n)
    return out


def front_sizes(evals: Sequence[Event]) -> list[float]:
    return [float(e["front_size"]) if "front_size" in e else math.nan for e in evals]


def _genome_evaluation(event: Event) -> bool:
    return event.get("kind") in ("init", "child")


def envs_started(evals: Sequence[Event]) -> list[float | None]:
    """Environments started per init/child evaluation (entries of ``steps``); None otherwise."""
    return [
        float(len(e["steps"]))
        if _genome_evaluation(e) and isinstance(e.get("steps"), dict)
        else None
        for e in evals
    ]


def steps_per_genome(evals: Sequence[Event]) -> list[float | None]:
    """Steps simulated per init/child evaluation (sum of ``steps``); None otherwise."""
    return [
        float(sum(e["steps"].values()))
        if _genome_evaluation(e) and isinstance(e.get("steps"), dict)
        else None
        for e in evals
    ]


def steps_per_env_of(evals: Sequence[Event]) -> int:
    """The steps of one environment, as the events show it: the most steps any environment
    ran (a completed environment runs them all); 0 without per-environment steps."""
    return max(
        (int(n) for e in evals if isinstance(e.get("steps"), dict) for n in e["steps"].values()),
        default=0,
    )


def envs_without_between(evals: Sequence[Event]) -> list[float | None]:
    """What each init/child evaluation would have started without between stopping: its
    whole training set."""

    def full(e: Event) -> float | None:
        genome = _genome_evaluation(e) and "training_set_size" in e
        return float(e["training_set_size"]) if genome else None

    return [full(e) for e in evals]


def steps_without_within(evals: Sequence[Event], steps_per_env: int) -> list[float | None]:
    """What each init/child evaluation would have simulated without within stopping: every
    environment it started run to its end (between stopping still skips the others)."""
    return [None if n is None else n * steps_per_env for n in envs_started(evals)]


@dataclass(frozen=True)
class Fig3Series:
    x: np.ndarray  # evaluations so far: 1, 2, ..., n
    window: int  # the window of the means and of best: this many evaluations of their kind
    best: np.ndarray  # max product fitness over the last `window` completed evaluations
    mean: np.ndarray  # mean product fitness over the same evaluations
    front_size: np.ndarray
    envs: np.ndarray  # mean environments started over the last `window` genome evaluations
    #: (c)'s reference: the mean, over the same genomes as ``envs``, of what each would have
    #: started without between stopping (the current set's size would lag each shaping step
    #: and look like a saving)
    envs_without_between: np.ndarray
    steps: np.ndarray  # mean steps simulated over the last `window` genome evaluations
    steps_without_within: np.ndarray  # (d)'s reference: the same genomes' started envs in full
    shaping: list[int]


def fig3_series(
    events: Sequence[Event], population: int, steps_per_env: int | None = None
) -> Fig3Series:
    """The series of Fig. 3. Windows hold the last ``population`` evaluations of their kind:
    completed ones for fitness (a stopped evaluation's fitness is only a bound, a
    re-evaluation's the old training set's), init/child ones for environments and steps.
    ``steps_per_env`` (the run's config) defaults to what the events show."""
    evals = evaluations(events)
    mean, best = window_stats(scalar_fitness(evals), population)
    t = steps_per_env if steps_per_env else steps_per_env_of(evals)
    return Fig3Series(
        x=np.arange(1, len(evals) + 1),
        window=population,
        best=best,
        mean=mean,
        front_size=np.array(front_sizes(evals)),
        envs=window_stats(envs_started(evals), population)[0],
        envs_without_between=window_stats(envs_without_between(evals), population)[0],
        steps=window_stats(steps_per_genome(evals), population)[0],
        steps_without_within=window_stats(steps_without_within(evals, t), population)[0],
        shaping=shaping_indices(events),
    )


def generation_series(events: Sequence[Event]) -> dict[str, np.ndarray]:
    """Per generation event: generation, best/mean error, cumulative steps and CPU seconds."""
    gens = [e for e in events if e.get("type") == "generation"]
    keys = ("generation", "best_error", "mean_error", "steps", "cpu_s")
    return {k: np.array([float(g.get(k, math.nan)) for g in gens]) for k in keys}


# ---------------------------------------------------------------------- summary
def _fmt_float(value: Any, digits: int = 3) -> str:
    try:
        return f"{float(value):.{digits}f}"
    except (TypeError, ValueError):
        return str(value)


def saved_percent(steps: float, baseline: float) -> float | None:
    """Percent of the baseline's steps saved (None when the baseline is zero)."""
    if not baseline:
        return None
    return 100.0 * (baseline - steps) / baseline


def _steps_simulated_from_events(evals: Sequence[Event]) -> int:
    for e in reversed(evals):
        if "steps_simulated" in e:
            return int(e["steps_simulated"])
    total = 0
    for e in evals:
        steps = e.get("steps")
        total += int(sum(steps.values())) if isinstance(steps, dict) else int(steps or 0)
    return total


def conquered_from_events(events: Sequence[Event]) -> list[Event]:
    """Shaping events (Pareto GA) or generation events (crowding), as summary.json lists them."""
    kind = "shaping" if any(e.get("type") == "shaping" for e in events) else "generation"
    return [{k: v for k, v in e.items() if k != "type"} for e in events if e.get("type") == kind]


def _known(run: RunData, key: str) -> Any:
    """A field of summary.json, else of config.json (top level, then its config), else "?"."""
    if run.summary is not None and key in run.summary:
        return run.summary[key]
    if key in run.spec:
        return run.spec[key]
    return run.spec.get("config", {}).get(key, "?")


def _pct(steps: float, baseline: float) -> str:
    pct = saved_percent(steps, baseline)
    return "n/a" if pct is None else f"{pct:.1f}%"


def _variant_lines(variants: dict[str, Any] | None, steps: int, note: str) -> list[str]:
    if not variants:
        return ["steps by variant: not available"]
    base = float(variants.get(BASELINE, 0))
    names = [v for v in VARIANT_ORDER if v in variants]
    names += sorted(set(variants) - set(VARIANT_ORDER))
    lines = [f"steps by variant, saved relative to {BASELINE}{note}:"]
    lines += [f"  {n}: {int(variants[n])} steps, saved {_pct(variants[n], base)}" for n in names]
    lines.append(f"  this run: {steps} steps, saved {_pct(steps, base)}")
    return lines


def _conquered_lines(conquered: Sequence[Event]) -> list[str]:
    label = "generations" if conquered and "generation" in conquered[0] else "conquered"
    lines = [f"{label} ({len(conquered)}):"]
    for c in conquered:
        where = f"generation {c['generation']}, " if "generation" in c else ""
        lines.append(
            f"  k={c.get('k', '?')}: {where}at {c.get('evaluations', '?')} evaluations, "
            f"{c.get('steps', '?')} steps, {_fmt_float(c.get('cpu_s'))} cpu_s"
        )
    return lines


def summary_text(run: RunData) -> str:
    """The human-readable summary: from summary.json, or from the events when it is missing."""
    s = run.summary or {}
    evals = evaluations(run.events)
    lines = [f"run: {run.run_dir}"]
    if run.summary is None:
        lines.append("source: events.jsonl only (no summary.json: the run was interrupted?)")
    lines.append(
        f"task: {_known(run, 'task')}  preset: {_known(run, 'preset')}"
        f"  seed: {_known(run, 'seed')}  stopping: {_known(run, 'stopping')}"
    )
    if run.summary is not None:
        lines.append(f"success: {s.get('success')}  stop_reason: {s.get('stop_reason') or '-'}")
    else:
        budget = [e.get("reason") for e in run.events if e.get("type") == "budget"]
        reason = budget[-1] if budget else "unknown (interrupted?)"
        lines.append(f"success: unknown  stop_reason: {reason}")
    lines += best_expression_lines(run.run_dir)
    n_eval = int(s.get("evaluations", len(evals)))
    n_stop = int(s.get("stopped_evaluations", sum(is_stopped(e) for e in evals)))
    share = f" ({100.0 * n_stop / n_eval:.1f}%)" if n_eval else ""
    lines.append(f"evaluations: {n_eval}  stopped evaluations: {n_stop}{share}")
    steps = int(s.get("steps_simulated", _steps_simulated_from_events(evals)))
    lines.append(f"steps simulated: {steps}")

    if run.summary is not None:
        conquered = list(s.get("conquered") or s.get("generations") or [])
    else:
        conquered = conquered_from_events(run.events)
    variants, note = s.get("steps_by_variant"), ""
    if not variants:
        partial = [c for c in conquered if isinstance(c.get("steps_by_variant"), dict)]
        if partial:
            variants = partial[-1]["steps_by_variant"]
            note = f" (as of evaluation {partial[-1].get('evaluations', '?')})"
    lines += _variant_lines(variants, steps, note)
    lines += [f"note: {line}" for line in saving_notes(_notes_snapshot(run, evals, steps))]
    lines += order_lines(s.get("steps_by_order") or {}, int((variants or {}).get("ws0bs0", 0)))
    if is_pareto(run.events):
        t = int(run.spec.get("config", {}).get("steps_per_env", 0))
        pruners = run_pruner_table(run.events, s.get("stopping"), t)
        if pruners:
            lines.append("unsafe pruners on this run's traces (steps saved against no stopping):")
            lines += ["  " + row for row in format_pruner_table(pruners)]
    lines += _conquered_lines(conquered)
    lines.append(f"front_history_sha256: {s.get('front_history_sha256', 'not available')}")
    lines.append(f"malformed event lines skipped: {run.malformed_lines}")
    return "\n".join(lines) + "\n"


def best_expression_lines(run_dir: Path) -> list[str]:
    """The best genome as its task writes it out (symreg: its expression and error), from
    best.json; nothing for tasks whose genomes have no written form."""
    path = Path(run_dir) / "best.json"
    best = read_json(path) if path.is_file() else None
    first = best[0] if isinstance(best, list) and best and isinstance(best[0], dict) else {}
    expression = first.get("expression")
    if not isinstance(expression, str):
        return []
    error = first.get("error")
    said = f" (error {float(error):.6g})" if isinstance(error, int | float) else ""
    return [f"best: {expression}{said}"]


def _notes_snapshot(run: RunData, evals: Sequence[Event], steps: int) -> Snapshot:
    """What :func:`~evo_iupg.master.progress.saving_notes` needs, from the run's files."""
    s = run.summary or {}
    sizes = [e["front_size"] for e in evals if isinstance(e.get("front_size"), int)]
    population = run.spec.get("config", {}).get("population")
    return Snapshot(
        title="",
        wall_s=0.0,
        evaluations=int(s.get("evaluations", len(evals))),
        stopped=int(s.get("stopped_evaluations", sum(is_stopped(e) for e in evals))),
        steps_simulated=steps,
        void_stops=int(s.get("void_stops", 0)),
        void_steps=int(s.get("void_steps", 0)),
        simulator_steps=s.get("simulator_steps"),
        simulator_by_variant=s.get("simulator_steps_by_variant"),
        front_size=sizes[-1] if sizes else None,
        population=population if isinstance(population, int) else None,
    )


def order_lines(by_order: dict[str, int], full: int) -> list[str]:
    """Steps ws1bs1 would have simulated under each environment order, and the efficiency of
    the run's default (recency) against hindsight and the floor."""
    if not by_order:
        return []
    lines = ["steps by environment order (ws1bs1, exact counterfactuals):"]
    for name, steps in by_order.items():
        saved = f", saved {100.0 * (1 - steps / full):.1f}%" if full else ""
        lines.append(f"  {name}: {steps} steps{saved}")
    recency, hindsight, floor = (by_order.get(k) for k in ("recency", "hindsight", "floor"))
    if recency and hindsight and floor:
        lines.append(
            f"  efficiency: recency / hindsight = {recency / hindsight:.3f}, "
            f"recency / floor = {recency / floor:.3f}"
        )
    return lines


# ---------------------------------------------------------------------- figures
def _new_figure(height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


REFERENCE = {"color": "0.6", "linewidth": 2.0}  # the paper's grey lines: what stopping saved


def draw_fig3(series: Fig3Series, title: str) -> Any:
    from matplotlib.ticker import MaxNLocator

    fig = _new_figure(10.0)
    axes = fig.subplots(4, 1, sharex=True)
    a, b, c, d = axes
    w = series.window
    a.plot(series.x, series.best, label=f"best of the last {w} completed")
    a.plot(series.x, series.mean, label=f"mean of the same {w}")
    a.set_ylabel("fitness\n(product of\nobjectives)")
    b.plot(series.x, series.front_size, color="tab:green")
    b.set_ylabel("front size")
    b.yaxis.set_major_locator(MaxNLocator(integer=True))  # a count of genomes
    c.plot(series.x, series.envs_without_between, **REFERENCE, label="without between stopping")
    c.plot(series.x, series.envs, color="black", label="started")
    c.set_ylabel("environments\nper genome")
    d.plot(series.x, series.steps_without_within, **REFERENCE, label="without within stopping")
    d.plot(series.x, series.steps, color="black", label="simulated")
    d.set_ylabel("steps\nper genome")
    d.set_xlabel("evaluations")
    captions = {
        a: f"(a) over the last {w} completed evaluations (stopped ones and re-evaluations "
        "left out); one number per genome, the product of its objectives, as the paper plots",
        b: "(b) genomes on the first front after each evaluation",
        c: f"(c) mean over the last {w} genomes; grey: their training sets in full",
        d: f"(d) mean over the last {w} genomes; grey: their started environments in full",
    }
    for ax in axes:
        ax.set_title(captions[ax], loc="left", fontsize="small")
        for i, x in enumerate(series.shaping):
            ax.axvline(
                x, color="grey", linestyle="--", linewidth=0.8, label="shaping" if i == 0 else None
            )
    for ax in (a, c, d):
        ax.legend(loc="best", fontsize="small")
    fig.suptitle(title)
    return fig


def draw_generations(gens: dict[str, np.ndarray], title: str) -> Any:
    from matplotlib.ticker import MaxNLocator

    fig = _new_figure(6.0)
    top, bottom = fig.subplots(2, 1, sharex=True)
    g = gens["generation"]
    top.plot(g, gens["best_error"], "o-", label="best error")
    top.plot(g, gens["mean_error"], "s-", label="mean error")
    errors = np.concatenate((gens["best_error"], gens["mean_error"]))
    if np.any(errors[np.isfinite(errors)] > 0):
        top.set_yscale("log")
    top.set_ylabel("error")
    top.legend(loc="best", fontsize="small")
    bottom.plot(g, gens["steps"], "o-", color="tab:blue", label="steps")
    bottom.set_ylabel("cumulative steps", color="tab:blue")
    twin = bottom.twinx()
    twin.plot(g, gens["cpu_s"], "s--", color="tab:red", label="CPU s")
    twin.set_ylabel("cumulative CPU s", color="tab:red")
    bottom.set_xlabel("generation")
    bottom.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle(title)
    return fig


def _title(run: RunData) -> str:
    task, preset, seed = _known(run, "task"), _known(run, "preset"), _known(run, "seed")
    return f"{task} ({preset}, seed {seed}, {_known(run, 'stopping')})"


def _save(fig: Any, out_dir: Path, stem: str) -> list[Path]:
    paths = [out_dir / f"{stem}.png", out_dir / f"{stem}.svg"]
    fig.savefig(paths[0], dpi=120)
    # the layout the first drawing worked out serves the second: laying out again is a third
    # of a report's time
    fig.set_layout_engine("none")
    fig.savefig(paths[1], dpi=120)
    return paths


def write_report(run_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Write the figures and ``summary.txt`` of a run directory; return the paths written.

    ``out_dir`` defaults to ``run_dir / "report"``. Raises BadInput when the run directory,
    its ``events.jsonl`` or ``config.json`` is missing or unusable.
    """
    run = load_run(Path(run_dir))
    out = Path(out_dir) if out_dir is not None else run.run_dir / "report"
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if is_pareto(run.events):
        t = int(run.spec.get("config", {}).get("steps_per_env", 0) or 0)
        series = fig3_series(run.events, run.population, t or None)
        written += _save(draw_fig3(series, _title(run)), out, "fig3")
        written += objective_space_figures(run.run_dir, out, _title(run))
    gens = generation_series(run.events)
    if len(gens["generation"]):
        written += _save(draw_generations(gens, _title(run)), out, "generations")
    text = out / "summary.txt"
    text.write_text(summary_text(run), encoding="utf-8", errors=PATH_BYTES)
    written.append(text)
    return written


# ------------------------------------------------------------- objective space
# The hypervolume after every front change, the front in objective space and the attainment
# surfaces of a campaign's runs (analysis/indicators.py), read through the API (api.py).
VARIANT_STYLE = {
    "ws0bs0": {**REFERENCE, "label": "without stopping (ws0bs0)"},
    "ws1bs0": {"color": "tab:blue", "linestyle": ":", "label": "within only (ws1bs0)"},
    "ws0bs1": {"color": "tab:orange", "linestyle": "--", "label": "between only (ws0bs1)"},
}
PAIR_LABELS = ("lower quartile", "median", "upper quartile")


def objective_pairs(k: int) -> list[tuple[int, int]]:
    """The 2-D projections drawn of a K-objective space: every pair (one for K = 2)."""
    return [(i, j) for i in range(k) for j in range(i + 1, k)]


def write_hypervolume(run: Any) -> Path | None:
    """Store ``run``'s hypervolume history beside it (``hypervolume.json``, a few numbers per
    front change); None when the directory is not writable (the figures need no file)."""
    from evo_iupg.master.analysis.indicators import HYPERVOLUME_FILE, hypervolume_table
    from evo_iupg.master.rundir import atomic_write_json

    sha = (run.summary or {}).get("front_history_sha256")
    table = hypervolume_table(run.front_history, run.objective_names, run.hmax, sha)
    try:
        atomic_write_json(run.path / HYPERVOLUME_FILE, table)
    except OSError:
        return None
    return run.path / HYPERVOLUME_FILE


def objective_space_figures(run_dir: Path, out: Path, title: str) -> list[Path]:
    """``hypervolume`` and ``front`` figures of a Pareto-GA run (none when its task cannot be
    built here to tell the objectives' bounds, or its front never held a member)."""
    from evo_iupg.master.api import open_run

    run = open_run(run_dir)
    if run.hmax is None or not run.front_history:
        return []
    write_hypervolume(run)
    shaping = [(int(c["evaluations"]), int(c["steps"])) for c in run.conquered if "steps" in c]
    end = (run.snapshot().evaluations, run.snapshot().steps_simulated)
    paths = _save(draw_hypervolume(run.hypervolume, shaping, end, title), out, "hypervolume")
    return paths + _save(draw_front(run.front, run.objective_names, title), out, "front")


def _extended(x: Any, y: Any, end: float) -> tuple[np.ndarray, np.ndarray]:
    """A step curve carried on to ``end``: the last value holds until the run's end."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if len(x) and end > x[-1]:
        return np.append(x, end), np.append(y, y[-1])
    return x, y


def draw_hypervolume(
    hv: Any, shaping: Sequence[tuple[int, int]], end: tuple[int, int], title: str
) -> Any:
    """The hypervolume after every front change (a DataFrame as ``Run.hypervolume`` gives)
    against evaluations and against steps: as the run simulated them and as each variant
    would have (the same decisions, so the same curve reached after more steps)."""
    fig = _new_figure(6.5)
    top, bottom = fig.subplots(2, 1)
    top.plot(
        *_extended(hv["evaluations"], hv["hypervolume"], end[0]),
        drawstyle="steps-post",
        color="black",
    )
    for i, (at, _) in enumerate(shaping):
        top.axvline(
            at, color="grey", linestyle="--", linewidth=0.8, label="shaping" if i == 0 else None
        )
    top.set_xlabel("evaluations")
    if shaping:
        top.legend(loc="lower right", fontsize="small")
    for variant, style in VARIANT_STYLE.items():
        steps = hv[f"steps_{variant}"]
        if not np.array_equal(steps, hv["steps_simulated"]):
            bottom.plot(steps, hv["hypervolume"], drawstyle="steps-post", **style)
    bottom.plot(
        *_extended(hv["steps_simulated"], hv["hypervolume"], end[1]),
        drawstyle="steps-post",
        color="black",
        label="this run",
    )
    bottom.set_xlabel("steps simulated")
    bottom.legend(loc="lower right", fontsize="small")
    for ax in (top, bottom):
        ax.set_ylabel("hypervolume\n(normalised)")
        ax.set_ylim(bottom=0)
    top.set_title(
        "(a) of the first front, in [0, hmax]^K, after every change", loc="left", fontsize="small"
    )
    bottom.set_title(
        "(b) the same, against the steps each stopping variant simulates",
        loc="left",
        fontsize="small",
    )
    fig.suptitle(title)
    return fig


def _panel_height(panels: int) -> float:
    """The height of a row of ``panels`` square-ish 2-D projections across the page."""
    return 3.6 if panels > 1 else 4.2


def _upper(values: np.ndarray) -> float:
    """An axis's upper limit with room for the markers at its largest value."""
    finite = values[np.isfinite(values)]
    top = float(finite.max()) if finite.size else 0.0
    return 1.08 * top if top > 0 else 1.0


def draw_front(front: Any, names: Sequence[str], title: str, width: float = 8.0) -> Any:
    """The front in objective space (``Run.front``): every 2-D projection of three objectives,
    each member coloured by the evaluation at which it joined."""
    from matplotlib.ticker import MaxNLocator

    pairs = objective_pairs(len(names)) or [(0, 0)]
    fig = _new_figure(_panel_height(len(pairs)))
    fig.set_size_inches(width if len(pairs) > 1 else 0.7 * width, fig.get_size_inches()[1])
    axes = np.atleast_1d(fig.subplots(1, len(pairs)))
    joined = np.asarray(front["joined"], dtype=float)
    known = np.isfinite(joined)
    scatter = None
    for ax, (i, j) in zip(axes, pairs, strict=True):
        x = np.asarray(front[names[i]], dtype=float)
        y = np.asarray(front[names[j]], dtype=float) if i != j else joined
        ax.scatter(x[~known], y[~known], color="0.5", s=18)
        if known.any():
            scatter = ax.scatter(x[known], y[known], c=joined[known], cmap="viridis", s=18)
        ax.set_xlabel(names[i])
        ax.set_ylabel(names[j] if i != j else "joined at evaluation")
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.set_xlim(0, _upper(x))
        ax.set_ylim(0, _upper(y))
    if scatter is not None and pairs[0][0] != pairs[0][1]:
        fig.colorbar(scatter, ax=list(axes), label="joined the front at evaluation")
    fig.suptitle(f"{title}: front of {len(front)}", fontsize="medium")
    return fig


# --------------------------------------------------------------- attainment
@dataclass(frozen=True)
class FrontGroup:
    """Runs of one objective space (task and objectives), their final fronts by label (the
    stopping variant and the ``set`` values that differ within the group)."""

    name: str
    names: tuple[str, ...]
    hmax: np.ndarray
    fronts: dict[str, list[np.ndarray]]


def _label(entry: dict[str, Any], varying: Sequence[str]) -> str:
    overrides = entry.get("set") or {}
    parts = [str(entry.get("stopping"))]
    parts += [f"{k}={overrides.get(k)}" for k in varying]
    return ", ".join(parts)


def _varying_keys(entries: Sequence[dict[str, Any]]) -> list[str]:
    """The ``set`` keys whose values differ between ``entries`` (a key some lack counts)."""
    sets = [e.get("set") or {} for e in entries]
    keys = sorted({k for s in sets for k in s})
    return [k for k in keys if len({repr(s.get(k)) for s in sets}) > 1]


def front_groups(campaign: Any) -> list[FrontGroup]:
    """The done runs of ``campaign`` (an ``api.Campaign``) with two or three objectives,
    grouped by objective space, each run's final front (best.json) under its label."""
    by_space: dict[tuple, list[tuple[dict[str, Any], Any]]] = {}
    for entry in campaign.entries:
        if entry.get("status") != "done":
            continue
        try:
            run = campaign.run(entry["name"])
        except BadInput:  # a run kept without its config (older compact data): no space known
            continue
        if run.hmax is None or not 2 <= len(run.objective_names) <= 3:
            continue
        key = (run.task_name, tuple(run.objective_names), tuple(run.hmax))
        by_space.setdefault(key, []).append((entry, run))
    groups = []
    for (task, names, hmax), members in by_space.items():
        varying = _varying_keys([e for e, _ in members])
        fronts: dict[str, list[np.ndarray]] = {}
        for entry, run in members:
            fronts.setdefault(_label(entry, varying), []).append(run.best_front())
        groups.append(FrontGroup(f"{task}-{'-'.join(names)}", names, np.array(hmax), fronts))
    return groups


def draw_attainment(group: FrontGroup, title: str) -> Any:
    """The median (solid) and quartile (dashed) attainment surfaces of each label's runs, in
    every 2-D projection of the group's objective space."""
    from evo_iupg.master.analysis.indicators import QUARTILES, attainment_surfaces, staircase

    pairs = objective_pairs(len(group.names))
    legend_rows = -(-len(group.fronts) // 2)
    fig = _new_figure(_panel_height(len(pairs)) + 0.6 + 0.25 * legend_rows)
    if len(pairs) == 1:
        fig.set_size_inches(5.5, fig.get_size_inches()[1])
    axes = np.atleast_1d(fig.subplots(1, len(pairs)))
    colours = [f"C{i}" for i in range(len(group.fronts))]
    for ax, (i, j) in zip(axes, pairs, strict=True):
        for colour, (label, fronts) in zip(colours, group.fronts.items(), strict=True):
            projected = [f[:, [i, j]] for f in fronts]
            surfaces = attainment_surfaces(projected, group.hmax[[i, j]], QUARTILES)
            for p, surface in surfaces.items():
                median = p == 50
                ax.plot(
                    *staircase(surface),
                    color=colour,
                    linewidth=1.6 if median else 0.8,
                    linestyle="-" if median else "--",
                    label=f"{label} (n={len(fronts)})" if median else None,
                )
        ax.set_xlabel(group.names[i])
        ax.set_ylabel(group.names[j])
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=0)
    handles, labels = axes[0].get_legend_handles_labels()  # the medians, one per label
    fig.legend(handles, labels, loc="outside lower center", ncols=2, fontsize="small")
    fig.suptitle(
        f"{title}: attainment surfaces of the final fronts over seeds "
        "(median solid, quartiles dashed)",
        fontsize="medium",
    )
    return fig


def write_attainment(campaign_dir: Path, out: Path) -> list[Path]:
    """``attainment-<task>-<objectives>`` figures of a campaign's done runs, one per objective
    space of two or three objectives; the paths written."""
    from evo_iupg.master.api import open_campaign
    from evo_iupg.master.rundir import path_safe

    campaign = open_campaign(campaign_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for group in front_groups(campaign):
        fig = draw_attainment(group, campaign.name)
        paths += _save(fig, out, f"attainment-{path_safe(group.name)}")
    return paths


def campaign_attainment(campaign_dirs: Sequence[Path], out: Path | None) -> list[Path]:
    """The attainment figures of ``evo report`` on campaign directories: in ``out`` (default
    CAMPAIGN_DIR/report) for one, in ``out/<campaign>`` (default report/<campaign>) for
    several."""
    if len(campaign_dirs) == 1:
        return write_attainment(campaign_dirs[0], out or Path(campaign_dirs[0]) / "report")
    base = out or Path("report")
    return [p for d in campaign_dirs for p in write_attainment(d, base / Path(d).name)]
