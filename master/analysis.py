"""Across runs: the cost of shaping per stopping variant (Bongard 2011, Fig. 5 and Table II),
and the cost of symbolic regression per generation with and without stopping (Fig. 7).

For every run, each conquest event records, for all four WS x BS variants, the steps that
variant would have simulated up to that moment (exact counterfactuals). The mean over
runs of that cost against k (environments conquered), with linear and quadratic fits, shows
how run time grows: the paper reports polynomial growth without stopping and nearly linear
growth with both kinds. The nonlinear contribution is a2 / (a1 + a2) of the quadratic fit
a2 k^2 + a1 k + a0.

Fig. 7 pools symreg runs as compact per-run cost tables (the format of bench/symreg_paper.py;
:func:`cost_table` makes one from a run directory). Runs with and without stopping of one
(target depth, seed) form the exactness pair: their ``front_history_sha256`` must be equal.
Over the seeds of each depth: the mean cumulative cost per generation with a 95 % bootstrap
band (seeds resampled with replacement, an explicitly seeded generator), the quadratic fit of
the mean, each seed's own quadratic coefficient with a bootstrap interval of their mean, and
the saving 1 - with/without at the last generation with its interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from evo_iupg.common.core.accounting import VARIANTS
from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.rundir import CONFIG, EVENTS, SUMMARY, read_json

LABELS = {
    "ws0bs0": "no stopping",
    "ws1bs0": "within only",
    "ws0bs1": "between only",
    "ws1bs1": "within and between",
}


@dataclass(frozen=True)
class Fit:
    coefficients: tuple[float, ...]  # highest power first
    r2: float


@dataclass(frozen=True)
class VariantCost:
    variant: str
    k: np.ndarray
    mean_steps: np.ndarray
    linear: Fit
    quadratic: Fit

    @property
    def nonlinear_contribution(self) -> float:
        a2, a1, _ = self.quadratic.coefficients
        return a2 / (a1 + a2) if (a1 + a2) != 0 else float("nan")


def fit(x: np.ndarray, y: np.ndarray, degree: int) -> Fit:
    coefficients = np.polyfit(x, y, degree)
    residual = float(np.sum((y - np.polyval(coefficients, x)) ** 2))
    total = float(np.sum((y - y.mean()) ** 2))
    return Fit(tuple(float(c) for c in coefficients), 1.0 - residual / total if total else 1.0)


def load_summaries(run_dirs: list[Path]) -> list[dict[str, Any]]:
    out = [read_json(Path(d) / SUMMARY) for d in run_dirs]
    tasks = {s.get("task") for s in out}
    if len(tasks) > 1:
        raise BadInput(f"runs of different tasks cannot be pooled: {sorted(map(str, tasks))}")
    return out


def shaping_costs(summaries: list[dict[str, Any]]) -> list[VariantCost]:
    """Mean cumulative steps to conquer k, per variant, over the k every run reached."""
    reached = min(len(s["conquered"]) for s in summaries) if summaries else 0
    if reached < 3:
        raise BadInput(
            f"every run must have conquered at least 3 environments to fit a curve "
            f"(the weakest conquered {reached})"
        )
    k = np.arange(1, reached + 1, dtype=float)
    costs = []
    for variant in VARIANTS:
        per_run = np.array(
            [[c["steps_by_variant"][variant] for c in s["conquered"][:reached]] for s in summaries],
            dtype=float,
        )
        mean = per_run.mean(axis=0)
        costs.append(VariantCost(variant, k, mean, fit(k, mean, 1), fit(k, mean, 2)))
    return costs


def table(costs: list[VariantCost], n_runs: int) -> str:
    lines = [
        f"Mean over {n_runs} runs, k = 1..{int(costs[0].k[-1])} environments conquered "
        "(cumulative steps; fits a2 k^2 + a1 k + a0).",
        "",
        "| variant | steps to conquer all k | linear r^2 | quadratic fit | quadratic r^2 "
        "| nonlinear contribution a2/(a1+a2) |",
        "|---|---|---|---|---|---|",
    ]
    for c in costs:
        a2, a1, a0 = c.quadratic.coefficients
        lines.append(
            f"| {c.variant} ({LABELS[c.variant]}) | {c.mean_steps[-1]:.4g} | {c.linear.r2:.4f} "
            f"| {a2:.4g} k^2 + {a1:.4g} k + {a0:.4g} | {c.quadratic.r2:.4f} "
            f"| {c.nonlinear_contribution:.3f} |"
        )
    return "\n".join(lines) + "\n"


def write_aggregate(run_dirs: list[Path], out_dir: Path) -> list[Path]:
    """Fig. 5-style figure and Table II-style table for a set of runs of one task."""
    summaries = load_summaries(run_dirs)
    costs = shaping_costs(summaries)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [out_dir / "table2.md"]
    written[0].write_text(table(costs, len(summaries)), encoding="utf-8")

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for c in costs:
        (line,) = ax.plot(c.k, c.mean_steps, "o", mfc="none", label=LABELS[c.variant])
        ax.plot(c.k, np.polyval(c.quadratic.coefficients, c.k), "-", color=line.get_color())
    ax.set(xlabel="environments conquered (k)", ylabel="mean cumulative steps simulated")
    ax.set_title(f"{summaries[0].get('task')}: cost of shaping, {len(summaries)} runs")
    ax.legend()
    fig.tight_layout()
    for suffix in ("png", "svg"):
        path = out_dir / f"fig5.{suffix}"
        fig.savefig(path, dpi=110)
        written.append(path)
    return written


# --------------------------------------------------------------------------- Fig. 7 (symreg)
# Bongard (2011), Fig. 7: cumulative cost per generation of symbolic regression with and without
# stopping, the quadratic fit of each mean curve. Inputs are compact per-run cost tables (one
# JSON object per run, the format bench/symreg_paper.py writes) or symreg run directories,
# which cost_table() turns into the same dict.

TABLE_KEYS = (
    "task",
    "preset",
    "target_depth",
    "seed",
    "stopping",
    "config",
    "generation",
    "steps",
    "cpu_s",
    "best_error",
    "front_history_sha256",
    "wall_s",
)
SERIES_KEYS = ("generation", "steps", "cpu_s", "best_error")
MODES = ("none", "both")
MODE_LABELS = {"none": "no stopping", "both": "stopping (within and between)"}
METRICS = {"steps": "point evaluations", "cpu_s": "CPU seconds"}
RESAMPLES = 10_000
BOOTSTRAP_SEED = 0
LEVEL = 0.95
DEFAULT_DEPTH = 7
# the paper's depth-7 fits as it states them, y = run time in hours (Bongard 2011, Fig. 7)
PAPER_FITS = {
    "none": "1.49e-5 x^2 - 1.19e-5 x - 0.03, r^2 = 0.9999998",
    "both": "-2.06e-6 x^2 + 6.36e-4 x - 0.02, r^2 = 0.9991",
}


def cost_table(run_dir: Path) -> dict[str, Any]:
    """The compact cost table of a finished symreg run directory (bench/symreg_paper.py's
    format): cumulative point evaluations and CPU seconds after every generation, from the
    ``generation`` events of events.jsonl, and the history hash from summary.json."""
    from evo_iupg.master.report import load_run

    run = load_run(Path(run_dir))
    if run.summary is None:
        raise BadInput(f"{run.run_dir}: no {SUMMARY} (the run did not finish: no history hash)")
    gens = [e for e in run.events if e.get("type") == "generation"]
    if not gens:
        raise BadInput(f"{run.run_dir}: no generation events (not a symreg run?)")
    config = run.spec.get("config", {})
    table = {
        "task": run.spec.get("task"),
        "preset": run.spec.get("preset"),
        "target_depth": config.get("target_depth"),
        "seed": config.get("seed", run.summary.get("seed")),
        "stopping": run.spec.get("stopping"),
        "config": config,
        "generation": [e.get("generation") for e in gens],
        "steps": [e.get("steps") for e in gens],
        "cpu_s": [round(float(e.get("cpu_s", math.nan)), 3) for e in gens],
        "best_error": [e.get("best_error") for e in gens],
        "front_history_sha256": run.summary.get("front_history_sha256"),
        "wall_s": round(float(run.summary.get("wall_s", math.nan)), 1),
    }
    return checked_table(table, str(run.run_dir))


def checked_table(table: Any, where: str) -> dict[str, Any]:
    """``table`` if it is a usable cost table, else BadInput naming ``where`` and the problem."""
    if not isinstance(table, dict):
        raise BadInput(f"{where}: not a cost table (not a JSON object)")
    missing = [k for k in TABLE_KEYS if k not in table]
    if missing:
        raise BadInput(f"{where}: not a cost table (missing {', '.join(missing)})")
    if table["stopping"] not in MODES:
        raise BadInput(
            f"{where}: stopping {table['stopping']!r}; Fig. 7 compares 'none' with 'both'"
        )
    if not isinstance(table["config"], dict):
        raise BadInput(f"{where}: config is not a JSON object")
    if not isinstance(table["front_history_sha256"], str):
        raise BadInput(f"{where}: front_history_sha256 is missing")
    n = len(table["generation"]) if isinstance(table["generation"], list) else -1
    for key in SERIES_KEYS:
        series = table[key]
        if not isinstance(series, list) or len(series) != n:
            raise BadInput(f"{where}: {key} is not a list as long as generation")
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in series):
            raise BadInput(f"{where}: {key} holds a value that is not a number")
    if n < 3:
        raise BadInput(f"{where}: {n} generations; a quadratic fit needs at least 3")
    if any(b <= a for a, b in zip(table["generation"], table["generation"][1:], strict=False)):
        raise BadInput(f"{where}: generation is not increasing")
    return table


def _is_table_like(data: Any) -> bool:
    return isinstance(data, dict) and "front_history_sha256" in data and "steps" in data


def _read_table_file(path: Path) -> dict[str, Any]:
    return checked_table(read_json(path), str(path))


def is_run_dir(path: Path) -> bool:
    return Path(path).is_dir() and (Path(path) / CONFIG).is_file()


def is_cost_source(path: Path) -> bool:
    """Whether ``path`` belongs to Fig. 7: a cost table (.json), a directory of them, or a
    symreg run directory. Robot runs, damaged run directories and missing paths are not."""
    path = Path(path)
    if path.is_file():
        return path.suffix == ".json"
    if is_run_dir(path):
        spec = read_json(path / CONFIG)
        return isinstance(spec, dict) and spec.get("task") == "symreg"
    # a directory that is no run directory at all is taken for a directory of tables
    return path.is_dir() and not (path / EVENTS).exists()


def load_cost_tables(paths: list[Path]) -> list[tuple[str, dict[str, Any]]]:
    """(label, table) for every run among ``paths``: table files, directories of them and
    symreg run directories. Non-table JSON files inside a directory of tables are skipped."""
    out: list[tuple[str, dict[str, Any]]] = []
    for path in map(Path, paths):
        if path.is_file():
            out.append((path.name, _read_table_file(path)))
        elif is_run_dir(path):
            out.append((path.name, cost_table(path)))
        elif path.is_dir():
            found = []
            for file in sorted(path.glob("*.json")):
                data = read_json(file)
                if _is_table_like(data):
                    found.append((file.name, checked_table(data, str(file))))
            if not found:
                raise BadInput(
                    f"{path}: no cost tables (*.json) and not a run directory (no {CONFIG})"
                )
            out += found
        else:
            raise BadInput(f"{path}: no such file or directory")
    if not out:
        raise BadInput("no runs given")
    return out


@dataclass(frozen=True)
class Interval:
    """A mean over seeds and its bootstrap percentile interval (NaN bounds for one seed)."""

    mean: float
    lo: float
    hi: float
    n: int

    def excludes_zero(self) -> bool:
        return self.n > 1 and (self.lo > 0 or self.hi < 0)

    def sign(self) -> str:
        """'negative' or 'positive' when the interval excludes 0, else 'undecided'."""
        if not self.excludes_zero():
            return "undecided"
        return "negative" if self.hi < 0 else "positive"


def bootstrap_mean(
    values: np.ndarray, rng: np.random.Generator, resamples: int = RESAMPLES, level: float = LEVEL
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over axis 0 (the seeds) and the percentile interval of the mean of ``resamples``
    resamples of the seeds, drawn with replacement from ``rng``; rows are resampled whole, so
    a curve's band keeps its seeds together."""
    values = np.asarray(values, dtype=float)
    n = values.shape[0]
    mean = values.mean(axis=0)
    if n < 2:
        nan = np.full_like(mean, np.nan)
        return mean, nan, nan.copy()
    idx = rng.integers(0, n, size=(resamples, n))
    means = values[idx].mean(axis=1)
    tail = 100.0 * (1.0 - level) / 2.0
    lo, hi = np.percentile(means, [tail, 100.0 - tail], axis=0)
    return mean, lo, hi


def mean_interval(values: Any, seed: int = BOOTSTRAP_SEED) -> Interval:
    """The mean of per-seed values with its bootstrap interval (a fresh generator per call)."""
    values = np.asarray(values, dtype=float)
    mean, lo, hi = bootstrap_mean(values, np.random.default_rng(seed))
    return Interval(float(mean), float(lo), float(hi), len(values))


@dataclass(frozen=True)
class Pair:
    """The exactness pair: the runs without and with stopping of one (depth, seed)."""

    seed: int
    none: dict[str, Any]
    both: dict[str, Any]

    @property
    def hashes_equal(self) -> bool:
        return self.none["front_history_sha256"] == self.both["front_history_sha256"]


@dataclass(frozen=True)
class CostCurves:
    """One stopping mode and cost metric at one depth: per-seed curves, mean, band, fits."""

    mode: str
    metric: str
    x: np.ndarray
    per_seed: np.ndarray  # seeds x generations
    mean: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    quadratic: Fit  # of the mean curve
    linear: Fit
    a2_per_seed: np.ndarray  # quadratic coefficient of each seed's own curve
    a2: Interval  # their mean (= the mean curve's a2: the fit is linear in y) and interval


@dataclass(frozen=True)
class DepthResult:
    depth: int
    preset: str
    pairs: list[Pair]
    unpaired: list[str]  # runs of this depth whose partner is missing (left out)
    absent: dict[str, list[str]]  # config key -> runs whose table lacks it
    curves: dict[tuple[str, str], CostCurves]  # (mode, metric)
    saving: dict[str, Interval]  # metric -> 1 - with/without at the last generation
    saving_per_seed: dict[str, np.ndarray]

    @property
    def seeds(self) -> list[int]:
        return [p.seed for p in self.pairs]

    @property
    def mismatches(self) -> list[Pair]:
        return [p for p in self.pairs if not p.hashes_equal]


def _setup(table: dict[str, Any]) -> dict[str, Any]:
    """What must agree between runs pooled at one depth: everything but seed and stopping."""
    config = {k: v for k, v in table["config"].items() if k != "seed"}
    return {"task": table["task"], "preset": table["preset"], **config}


@dataclass(frozen=True)
class DepthRuns:
    pairs: list[Pair]
    unpaired: list[str]  # labels of runs whose partner is missing
    absent: dict[str, list[str]]  # config key -> labels of runs whose table lacks it


def pair_runs(tables: list[tuple[str, dict[str, Any]]]) -> dict[int, DepthRuns]:
    """Per target depth: the complete (none, both) pairs by seed, the runs without a partner
    and the config keys some tables lack (tables written before the key existed). BadInput
    when runs of one depth disagree on a setting both record, on their generations, or when
    one (depth, seed, stopping) is given twice."""
    by_depth: dict[int, dict[tuple[int, str], tuple[str, dict[str, Any]]]] = {}
    for label, t in tables:
        runs = by_depth.setdefault(int(t["target_depth"]), {})
        key = (int(t["seed"]), t["stopping"])
        if key in runs:
            raise BadInput(
                f"target depth {t['target_depth']}, seed {key[0]}, stopping {key[1]}: "
                f"given twice ({runs[key][0]} and {label})"
            )
        runs[key] = (label, t)
    out: dict[int, DepthRuns] = {}
    for depth, runs in sorted(by_depth.items()):
        first_label, first = next(iter(runs.values()))
        reference: dict[str, tuple[Any, str]] = {}  # key -> (value, label of its first run)
        for label, t in runs.values():
            for k, v in _setup(t).items():
                value, where = reference.setdefault(k, (v, label))
                if v != value:
                    raise BadInput(
                        f"target depth {depth}: runs of different setups cannot be pooled "
                        f"({k} = {value!r} in {where}, {v!r} in {label})"
                    )
            if t["generation"] != first["generation"]:
                raise BadInput(
                    f"target depth {depth}: {label} has generations "
                    f"{t['generation'][0]}..{t['generation'][-1]}, {first_label} "
                    f"{first['generation'][0]}..{first['generation'][-1]} (a budget stopped one?)"
                )
        absent = {k: [label for label, t in runs.values() if k not in _setup(t)] for k in reference}
        pairs, unpaired = [], []
        for seed in sorted({s for s, _ in runs}):
            none, both = runs.get((seed, "none")), runs.get((seed, "both"))
            if none and both:
                pairs.append(Pair(seed, none[1], both[1]))
            else:
                unpaired.append((none or both)[0])  # type: ignore[index]
        out[depth] = DepthRuns(pairs, unpaired, {k: v for k, v in absent.items() if v})
    return out


def cost_curves(pairs: list[Pair], mode: str, metric: str) -> CostCurves:
    tables = [getattr(p, mode) for p in pairs]
    x = np.array(tables[0]["generation"], dtype=float)
    per_seed = np.array([t[metric] for t in tables], dtype=float)
    mean, lo, hi = bootstrap_mean(per_seed, np.random.default_rng(BOOTSTRAP_SEED))
    a2s = np.array([fit(x, y, 2).coefficients[0] for y in per_seed])
    return CostCurves(
        mode,
        metric,
        x,
        per_seed,
        mean,
        lo,
        hi,
        fit(x, mean, 2),
        fit(x, mean, 1),
        a2s,
        mean_interval(a2s),
    )


def depth_result(depth: int, runs: DepthRuns) -> DepthResult:
    pairs = runs.pairs
    if not pairs:
        raise BadInput(f"target depth {depth}: no seed has runs both with and without stopping")
    curves = {(m, k): cost_curves(pairs, m, k) for m in MODES for k in METRICS}
    per_seed = {k: np.array([1.0 - p.both[k][-1] / p.none[k][-1] for p in pairs]) for k in METRICS}
    saving = {k: mean_interval(v) for k, v in per_seed.items()}
    preset = str(pairs[0].none["preset"])
    return DepthResult(depth, preset, pairs, runs.unpaired, runs.absent, curves, saving, per_seed)


def fig7_results(
    tables: list[tuple[str, dict[str, Any]]],
) -> tuple[list[DepthResult], list[str]]:
    """Every depth with at least one complete pair, and the runs of depths without one (left
    out); no complete pair at all is bad input."""
    by_depth = pair_runs(tables)
    results = [depth_result(d, runs) for d, runs in by_depth.items() if runs.pairs]
    orphans = [label for runs in by_depth.values() if not runs.pairs for label in runs.unpaired]
    if not results:
        raise BadInput(f"no seed has runs both with and without stopping ({', '.join(orphans)})")
    return results, orphans


# ------------------------------------------------------------------ Fig. 7 text
def sci(value: float, digits: int = 3) -> str:
    """Scientific notation as the paper writes it: 1.49e-5, -2.06e-6, 1.00e+3."""
    if not math.isfinite(value):
        return str(value)
    mantissa, exponent = f"{value:.{digits - 1}e}".split("e")
    return f"{mantissa}e{int(exponent):+d}"


def poly_text(coefficients: tuple[float, ...], var: str = "x") -> str:
    """a2 x^2 + a1 x + a0 in the paper's form: 1.49e-5 x^2 - 1.19e-5 x - 3.00e-2."""
    degree = len(coefficients) - 1
    parts = []
    for i, c in enumerate(coefficients):
        power = degree - i
        term = sci(abs(c)) + ("" if power == 0 else f" {var}" if power == 1 else f" {var}^{power}")
        if i == 0:
            parts.append(("-" if c < 0 else "") + term)
        else:
            parts.append(("- " if c < 0 else "+ ") + term)
    return " ".join(parts)


def _interval_text(iv: Interval, fmt: Any = sci) -> str:
    if iv.n < 2:
        return f"{fmt(iv.mean)} [interval n/a: one seed]"
    return f"{fmt(iv.mean)} [{fmt(iv.lo)}, {fmt(iv.hi)}]"


def _pct_interval(iv: Interval) -> str:
    if iv.n < 2:
        return f"{100 * iv.mean:.1f} % [n/a: one seed]"
    return f"{100 * iv.mean:.1f} % [{100 * iv.lo:.1f}, {100 * iv.hi:.1f}]"


def _verdict(iv: Interval) -> str:
    sign = iv.sign()
    if sign == "undecided":
        why = "one seed" if iv.n < 2 else "its 95 % interval includes 0"
        return f"not established ({why})"
    return f"{sign} across seeds (its 95 % interval excludes 0)"


def _hash_lines(r: DepthResult) -> list[str]:
    bad = r.mismatches
    if not bad:
        if len(r.pairs) == 1:
            return ["exactness: the one pair has equal front_history_sha256"]
        return [f"exactness: all {len(r.pairs)} pairs have equal front_history_sha256"]
    lines = [
        f"EXACTNESS VIOLATED: {len(bad)} of {len(r.pairs)} pairs have different "
        "front_history_sha256 (stopping changed the search):"
    ]
    lines += [
        f"  MISMATCH target depth {r.depth} seed {p.seed}: none "
        f"{p.none['front_history_sha256'][:16]}, both {p.both['front_history_sha256'][:16]}"
        for p in bad
    ]
    return lines


def depth_text(r: DepthResult) -> list[str]:
    last = int(r.curves[("none", "steps")].x[-1])
    first = int(r.curves[("none", "steps")].x[0])
    lines = [
        f"## target depth {r.depth}: {len(r.pairs)} seed{'s' if len(r.pairs) > 1 else ''} "
        f"({' '.join(map(str, r.seeds))}), "
        f"preset {r.preset}",
        "",
    ]
    lines += _hash_lines(r)
    if r.unpaired:
        lines.append(f"left out (no partner run): {', '.join(r.unpaired)}")
    for key, labels in r.absent.items():
        lines.append(
            f"note: config key {key!r} is not recorded in {', '.join(labels)} (a table written "
            "before the key existed); the runs that record it agree"
        )
    lines += [
        "",
        f"Quadratic fit a2 x^2 + a1 x + a0 of the mean cumulative cost against generation "
        f"x = {first}..{last}:",
        "",
        f"| stopping | cost | mean at generation {last} [95 % CI] | quadratic fit | r^2 "
        "| linear r^2 |",
        "|---|---|---|---|---|---|",
    ]
    for mode in MODES:
        for metric, unit in METRICS.items():
            c = r.curves[(mode, metric)]
            end = Interval(float(c.mean[-1]), float(c.lo[-1]), float(c.hi[-1]), len(r.pairs))
            lines.append(
                f"| {mode} | {unit} | {_interval_text(end)} "
                f"| {poly_text(c.quadratic.coefficients)} "
                f"| {c.quadratic.r2:.7f} | {c.linear.r2:.7f} |"
            )
    hours = {
        m: tuple(v / 3600 for v in r.curves[(m, "cpu_s")].quadratic.coefficients) for m in MODES
    }
    lines += [
        "",
        f"in CPU hours (the paper's unit, another machine): none {poly_text(hours['none'])}; "
        f"both {poly_text(hours['both'])}",
    ]
    if r.depth == 7:
        lines.append(
            "the paper (depth 7, run time in hours): "
            + "; ".join(f"{m} {PAPER_FITS[m]}" for m in MODES)
        )
    lines += [
        "",
        "Quadratic coefficient a2 of each seed's own curve; mean over seeds [95 % bootstrap CI]:",
        "",
        "| stopping | cost | "
        + " | ".join(f"seed {s}" for s in r.seeds)
        + " | mean [95 % CI] | seeds with a2 < 0 |",
        "|---|---|" + "---|" * len(r.seeds) + "---|---|",
    ]
    for mode in MODES:
        for metric, unit in METRICS.items():
            c = r.curves[(mode, metric)]
            lines.append(
                f"| {mode} | {unit} | "
                + " | ".join(sci(v) for v in c.a2_per_seed)
                + f" | {_interval_text(c.a2)} | {int(np.sum(c.a2_per_seed < 0))} of "
                f"{len(c.a2_per_seed)} |"
            )
    lines.append("")
    for metric, unit in METRICS.items():
        lines.append(
            f"quadratic term with stopping, {unit}: {_verdict(r.curves[('both', metric)].a2)}"
        )
    lines.append(
        f"saved by stopping at generation {last} (1 - with/without, mean over seeds [95 % CI]): "
        + ", ".join(f"{unit} {_pct_interval(r.saving[k])}" for k, unit in METRICS.items())
    )
    return lines


def savings_table(results: list[DepthResult]) -> list[str]:
    lines = [
        "## saving per target depth (1 - with/without at the last generation; mean over "
        "seeds [95 % CI])",
        "",
        "| target depth | seeds | point evaluations saved | CPU seconds saved "
        "| a2 with stopping, point evaluations [95 % CI] | history hashes |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        n, bad = len(r.pairs), len(r.mismatches)
        hashes = f"equal ({n} of {n})" if not bad else f"**{bad} of {n} DIFFER**"
        lines.append(
            f"| {r.depth} | {n} | {_pct_interval(r.saving['steps'])} "
            f"| {_pct_interval(r.saving['cpu_s'])} "
            f"| {_interval_text(r.curves[('both', 'steps')].a2)} | {hashes} |"
        )
    return lines


def fig7_text(results: list[DepthResult], command: str, orphans: list[str] = ()) -> str:
    n_runs = sum(2 * len(r.pairs) + len(r.unpaired) for r in results)
    bad = sum(len(r.mismatches) for r in results)
    lines = [
        "# Fig. 7 (Bongard 2011): cumulative cost of symbolic regression per generation, "
        "with and without stopping",
        "",
        f"made by: {command}",
        f"runs: {n_runs}; bootstrap: {RESAMPLES} resamples of the seeds "
        f"(numpy default_rng({BOOTSTRAP_SEED})), {100 * LEVEL:.0f} % percentile intervals",
        "units: x = generation; y = cumulative point evaluations (one expression evaluated on "
        "one training point; machine-independent) or cumulative CPU seconds of the run (this "
        "machine). The paper's y is run time in hours on its machine: compare shapes (the sign "
        "of a2), not scales.",
    ]
    if bad:
        lines += ["", f"EXACTNESS VIOLATED in {bad} pairs: see the MISMATCH lines below"]
    if orphans:
        lines.append(f"left out (depths without a complete pair): {', '.join(orphans)}")
    for r in results:
        lines += ["", *depth_text(r)]
    lines += ["", *savings_table(results)]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------- Fig. 7 figure
def draw_fig7(r: DepthResult) -> Any:
    """Two panels, point evaluations and CPU seconds against generation: per stopping mode the
    mean over seeds (markers), its 95 % bootstrap band and the quadratic fit of the mean."""
    from evo_iupg.master.report import _new_figure

    fig = _new_figure(8.0)
    axes = fig.subplots(2, 1, sharex=True)
    colours = {"none": "tab:red", "both": "tab:blue"}
    n = len(r.pairs)
    for ax, (metric, unit) in zip(axes, METRICS.items(), strict=True):
        handles, labels = [], []
        for mode in MODES:
            c, colour = r.curves[(mode, metric)], colours[mode]
            (dots,) = ax.plot(c.x, c.mean, "o", ms=3.5, mfc="none", color=colour)
            mean_handle: Any = dots
            if n > 1:
                band = ax.fill_between(c.x, c.lo, c.hi, color=colour, alpha=0.25, lw=0)
                mean_handle = (band, dots)
            fitted = np.polyval(c.quadratic.coefficients, c.x)
            (line,) = ax.plot(c.x, fitted, "-", lw=1, color=colour)
            handles += [mean_handle, line]
            labels += [
                f"{MODE_LABELS[mode]}: mean of {n} seeds" + (", 95 % band" if n > 1 else ""),
                f"fit {poly_text(c.quadratic.coefficients)}, r$^2$ = {c.quadratic.r2:.7f}",
            ]
        ax.legend(handles, labels, loc="upper left", fontsize="small")
        ax.set_ylabel(f"cumulative {unit}")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("generation")
    band_text = "mean and 95 % bootstrap band" if n > 1 else "one seed"
    fig.suptitle(
        f"Fig. 7: symreg ({r.preset} preset), target depth {r.depth}\n"
        f"cumulative cost per generation, {band_text} over {n} seeds",
        fontsize="medium",
    )
    return fig


def write_fig7(
    paths: list[Path], out_dir: Path, command: str, depth: int | None = None
) -> tuple[str, list[Path], list[DepthResult]]:
    """Fig. 7 over the runs in ``paths``: ``fig7.png``/``fig7.svg`` for ``depth`` (default 7,
    else the deepest), ``fig7-d<depth>.*`` for every other depth, and ``fig7.txt``. Returns
    the text, the paths written and the per-depth results (check their ``mismatches``)."""
    from evo_iupg.master.report import _save

    results, orphans = fig7_results(load_cost_tables(paths))
    depths = [r.depth for r in results]
    if depth is not None and depth not in depths:
        raise BadInput(f"--depth {depth}: no complete pair at that depth (have {depths})")
    main = (
        depth if depth is not None else (DEFAULT_DEPTH if DEFAULT_DEPTH in depths else max(depths))
    )
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for r in results:
        written += _save(draw_fig7(r), out_dir, "fig7" if r.depth == main else f"fig7-d{r.depth}")
    text = fig7_text(results, command, orphans)
    (out_dir / "fig7.txt").write_text(text, encoding="utf-8")
    written.append(out_dir / "fig7.txt")
    return text, written, results
