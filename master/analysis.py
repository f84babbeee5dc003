"""Across runs: the cost of shaping per stopping variant (Bongard 2011, Table II, Fig. 5), the
environments evaluated per genome against the training-set size (Fig. 6), and the cost of
symbolic regression per generation with and without stopping (Fig. 7).

Every run gets one compact cost file, ``cost.json`` (:func:`write_cost_table`), holding all
the report needs, so a campaign's evidence is its summaries and cost files, not its event logs:

- Pareto-GA runs (the robots): per conquest k the cumulative steps of all four WS x BS
  variants (exact counterfactuals: runs with and without stopping take the same decisions, and
  every evaluation records where its bound first became dominated), the cumulative CPU seconds
  and evaluations; per training-set size the init/child evaluations and the environments they
  started, both as the run ran and as each variant would have (``accounting.envs_by_variant``
  over each evaluation's ``first_dominated``).
- Crowding runs (symreg): the Fig. 7 table of :func:`cost_table`.

The report (:func:`write_campaign_report` for a campaign directory, :func:`write_runs_report`
for run directories) groups runs into tasks: the task and, for the arm, its objectives subset.
Runs of one task pool only when their preset and config agree except for ``seed`` and the
keys that never change a run's decisions (``checkpoint_s``, ``lease_s``); runs that differ
are reported as separate groups, labelled by what differs, with a note -- never pooled. Runs of
one seed take the same decisions whatever their stopping, so the step curves (and Fig. 6) use
one run per seed, the one that conquered the most; CPU seconds exist only for the variant a
run ran and come from the runs that ran it. Per task and variant: the mean cumulative cost to
conquer k over the runs that conquered at least k (up to the last k that two runs conquered),
its linear and quadratic fits (r^2, the nonlinear contribution a2 / (a1 + a2) of
a2 k^2 + a1 k + a0), a 95 % bootstrap band over runs (runs resampled whole with
``numpy.random.default_rng(0)``) and a 95 % interval of a2 from the spread of the quadratic
refitted on every resample's mean curve, widened for few runs (:func:`a2_interval`), whose
sign is the call: significantly positive, indistinguishable from 0, or significantly negative.
A run directory without cost.json gets one from its events when the report reads it.

Fig. 7 pools symreg runs as compact per-run cost tables (the format of bench/symreg_paper.py;
:func:`cost_table` makes one from a run directory). Runs with and without stopping of one
(target depth, seed) form the exactness pair: their ``front_history_sha256`` must be equal.
Over the seeds of each depth: the mean cumulative cost per generation with a 95 % bootstrap
band (seeds resampled with replacement, an explicitly seeded generator), the quadratic fit of
the mean, each seed's own quadratic coefficient with a bootstrap interval of their mean, and
the saving 1 - with/without at the last generation with its interval.
"""

from __future__ import annotations

import contextlib
import json
import math
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from evo_iupg.common.core.accounting import VARIANTS, envs_by_variant
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.jobs import Stopping
from evo_iupg.master.rundir import CONFIG, EVENTS, SUMMARY, atomic_write_json, read_json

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


def fit(x: np.ndarray, y: np.ndarray, degree: int) -> Fit:
    coefficients = np.polyfit(x, y, degree)
    residual = float(np.sum((y - np.polyval(coefficients, x)) ** 2))
    total = float(np.sum((y - y.mean()) ** 2))
    return Fit(tuple(float(c) for c in coefficients), 1.0 - residual / total if total else 1.0)


def polyfits(x: np.ndarray, ys: np.ndarray, degree: int) -> np.ndarray:
    """Least-squares polynomials of ``degree`` through every row of ``ys`` against ``x``, NaN
    entries left out: rows x (degree + 1) coefficients, highest power first (np.polyfit's
    order), a row of NaN where fewer than degree + 1 points remain. Vectorised over the rows
    (the normal equations; x is a small range such as k = 1..12)."""
    x = np.asarray(x, dtype=float)
    ys = np.atleast_2d(np.asarray(ys, dtype=float))
    basis = np.vander(x, degree + 1)  # points x terms
    present = ~np.isnan(ys)
    weight = present.astype(float)
    normal = np.einsum("rp,pi,pj->rij", weight, basis, basis)
    rhs = np.einsum("rp,pi->ri", weight * np.where(present, ys, 0.0), basis)
    out = np.full((ys.shape[0], degree + 1), np.nan)
    ok = present.sum(axis=1) > degree
    if ok.any():
        out[ok] = np.linalg.solve(normal[ok], rhs[ok][..., None])[..., 0]
    return out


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
    """An estimate over seeds (runs) and its bootstrap percentile interval (NaN bounds for
    one seed)."""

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


def resampled_means(
    values: np.ndarray, rng: np.random.Generator, resamples: int = RESAMPLES
) -> np.ndarray:
    """The mean over axis 0 (the seeds, or runs) of each of ``resamples`` resamples of the
    rows, drawn with replacement from ``rng``: resamples x the rest of ``values``' shape. Rows
    are resampled whole, so a curve keeps its seeds together. A NaN (a run that did not get
    that far) is left out of its column's mean; NaN where a resample holds no value there."""
    values = np.asarray(values, dtype=float)
    n = values.shape[0]
    idx = rng.integers(0, n, size=(resamples, n))
    # how often each row was drawn, per resample: means as weighted sums, never a
    # resamples x rows x columns array
    draws = np.bincount((idx + n * np.arange(resamples)[:, None]).ravel(), minlength=resamples * n)
    weights = draws.reshape(resamples, n).astype(float)
    flat = values.reshape(n, -1)
    present = ~np.isnan(flat)
    counts = weights @ present
    sums = weights @ np.where(present, flat, 0.0)
    means = np.divide(sums, counts, out=np.full_like(sums, np.nan), where=counts > 0)
    return means.reshape((resamples, *values.shape[1:]))


def percentile_interval(samples: np.ndarray, level: float = LEVEL) -> tuple[Any, Any]:
    """The central ``level`` percentile interval over axis 0, NaN samples left out."""
    tail = 100.0 * (1.0 - level) / 2.0
    lo, hi = np.nanpercentile(samples, [tail, 100.0 - tail], axis=0)
    return lo, hi


def column_means(values: np.ndarray) -> np.ndarray:
    """The mean over axis 0 of the entries that are not NaN (NaN where there are none)."""
    values = np.asarray(values, dtype=float)
    present = ~np.isnan(values)
    counts = present.sum(axis=0)
    sums = np.where(present, values, 0.0).sum(axis=0)
    return np.divide(sums, counts, out=np.full(values.shape[1:], np.nan), where=counts > 0)


def bootstrap_mean(
    values: np.ndarray, rng: np.random.Generator, resamples: int = RESAMPLES, level: float = LEVEL
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over axis 0 (the seeds) and the percentile interval of the mean of ``resamples``
    resamples of the seeds (:func:`resampled_means`); NaN entries are left out of a column's
    mean (the runs that conquered k, at k)."""
    values = np.asarray(values, dtype=float)
    n = values.shape[0]
    mean = column_means(values)
    if n < 2:
        nan = np.full_like(mean, np.nan)
        return mean, nan, nan.copy()
    lo, hi = percentile_interval(resampled_means(values, rng, resamples), level)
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
    return write_fig7_tables(load_cost_tables(paths), out_dir, command, depth)


def write_fig7_tables(
    tables: list[tuple[str, dict[str, Any]]],
    out_dir: Path,
    command: str,
    depth: int | None = None,
) -> tuple[str, list[Path], list[DepthResult]]:
    """:func:`write_fig7` of (label, cost table) pairs."""
    from evo_iupg.master.report import _save

    results, orphans = fig7_results(tables)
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


# ------------------------------------------------------- cost files: one per run, any task
COST_FILE = "cost.json"
CAMPAIGN_FILE = "campaign.json"
REPORT_FILE = "report.md"
COST_FORMAT = 1
SHAPING_KEYS = (
    "format",
    "kind",
    "task",
    "preset",
    "objectives",
    "seed",
    "stopping",
    "variant",
    "config",
    "success",
    "stop_reason",
    "evaluations",
    "steps_simulated",
    "cpu_s",
    "front_history_sha256",
    "conquered",
    "envs_per_genome",
)
ENVS_KEYS = ("training_set_size", "genomes", "envs_started", "envs_by_variant")
#: config keys that never change what a run decides: runs that differ only in them pool
IGNORED_KEYS = ("seed", "checkpoint_s", "lease_s")
SHAPING_METRICS = {"steps": "steps simulated", "cpu_s": "CPU seconds"}
FIG6_VARIANT = "ws1bs1"  # Fig. 6 counts what within and between stopping evaluates
#: a curve ends at the last k this many runs conquered (all runs' k when there are fewer)
MIN_RUNS_AT_K = 2


def _required(entry: dict[str, Any], key: str, where: str) -> Any:
    if key not in entry:
        raise BadInput(f"{where}: {key} is missing")
    return entry[key]


def envs_per_genome(events: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Fig. 6's raw counts, per training-set size: the init/child evaluations (``genomes``),
    the environments they started (``envs_started``, totals: the run as it ran) and the
    environments every variant would have started (``envs_by_variant``, totals, from each
    evaluation's ``first_dominated``; exact for a run of any stopping, by the exactness
    invariant; None when an event lacks it). None when the events lack training-set sizes."""
    from evo_iupg.master.report import envs_started, evaluations

    genomes = [e for e in evaluations(events) if e.get("kind") in ("init", "child")]
    if not genomes or any(
        "training_set_size" not in e or not isinstance(e.get("envs"), list) for e in genomes
    ):
        return None
    counterfactual = all("first_dominated" in e for e in genomes)
    rows: dict[int, tuple[list[int], dict[str, int]]] = {}
    for e, started in zip(genomes, envs_started(genomes), strict=True):
        counts, by_variant = rows.setdefault(
            int(e["training_set_size"]), ([0, 0], dict.fromkeys(VARIANTS, 0))
        )
        counts[0] += 1
        counts[1] += int(started or 0)
        if counterfactual:
            fd = e["first_dominated"]
            where = None if fd is None else (int(fd[0]), int(fd[1]))
            for variant, n in envs_by_variant(len(e["envs"]), where).items():
                by_variant[variant] += n
    sizes = sorted(rows)
    return {
        "training_set_size": sizes,
        "genomes": [rows[n][0][0] for n in sizes],
        "envs_started": [rows[n][0][1] for n in sizes],
        "envs_by_variant": {v: [rows[n][1][v] for n in sizes] for v in VARIANTS}
        if counterfactual
        else None,
    }


def shaping_cost_table(run_dir: Path) -> dict[str, Any]:
    """The compact cost table of a finished Pareto-GA run (the robots) from its config.json,
    summary.json and events.jsonl: per conquest k the cumulative steps of every variant, CPU
    seconds and evaluations; per training-set size the environments evaluated per genome."""
    from evo_iupg.master.report import load_run

    run = load_run(Path(run_dir))
    where = str(run.run_dir / SUMMARY)
    s = run.summary
    if s is None:
        raise BadInput(f"{run.run_dir}: no {SUMMARY} (the run did not finish)")
    conquered = s.get("conquered")
    if not isinstance(conquered, list):
        raise BadInput(f"{where}: no conquered list (not a Pareto-GA run)")
    config = run.spec.get("config", {})
    stopping = s.get("stopping", run.spec.get("stopping"))
    steps = {v: [] for v in VARIANTS}
    for c in conquered:
        by_variant = _required(c, "steps_by_variant", where)
        for v in VARIANTS:
            steps[v].append(_required(by_variant, v, where))
    table = {
        "format": COST_FORMAT,
        "kind": "shaping",
        "task": s.get("task", run.spec.get("task")),
        "preset": s.get("preset", run.spec.get("preset")),
        "objectives": config.get("objectives"),
        "seed": s.get("seed", config.get("seed")),
        "stopping": stopping,
        "variant": _variant_of(stopping, where),
        "config": config,
        "success": bool(s.get("success")),
        "stop_reason": s.get("stop_reason"),
        "evaluations": _required(s, "evaluations", where),
        "steps_simulated": _required(s, "steps_simulated", where),
        "cpu_s": round(float(_required(s, "cpu_s", where)), 3),
        "front_history_sha256": s.get("front_history_sha256"),
        "conquered": {
            "k": [_required(c, "k", where) for c in conquered],
            "evaluations": [_required(c, "evaluations", where) for c in conquered],
            "cpu_s": [round(float(_required(c, "cpu_s", where)), 3) for c in conquered],
            "steps": steps,
        },
        "envs_per_genome": envs_per_genome(run.events),
    }
    return checked_shaping_table(table, str(run.run_dir))


def _variant_of(stopping: Any, where: str) -> str:
    try:
        return Stopping.parse(str(stopping)).variant
    except ValueError:
        raise BadInput(f"{where}: unknown stopping {stopping!r}") from None


def _numbers(series: Any, n: int) -> bool:
    return (
        isinstance(series, list)
        and len(series) == n
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in series)
    )


def checked_shaping_table(table: Any, where: str) -> dict[str, Any]:
    """``table`` if it is a usable cost table of a Pareto-GA run, else BadInput naming
    ``where`` and the problem."""
    if not isinstance(table, dict):
        raise BadInput(f"{where}: not a cost table (not a JSON object)")
    missing = [k for k in SHAPING_KEYS if k not in table]
    if missing:
        raise BadInput(f"{where}: not a cost table (missing {', '.join(missing)})")
    if table["format"] != COST_FORMAT:
        raise BadInput(f"{where}: cost table format {table['format']!r}, not {COST_FORMAT}")
    if table["variant"] != _variant_of(table["stopping"], where):
        raise BadInput(f"{where}: variant {table['variant']!r} is not stopping {table['stopping']}")
    if not isinstance(table["config"], dict):
        raise BadInput(f"{where}: config is not a JSON object")
    if not isinstance(table["front_history_sha256"], str):
        raise BadInput(f"{where}: front_history_sha256 is missing")
    conquered = table["conquered"]
    if not isinstance(conquered, dict) or not isinstance(conquered.get("k"), list):
        raise BadInput(f"{where}: conquered is not an object with a k list")
    n = len(conquered["k"])
    if conquered["k"] != list(range(1, n + 1)):
        raise BadInput(f"{where}: conquered k is not 1, 2, ..., {n}")
    for key in ("evaluations", "cpu_s"):
        if not _numbers(conquered.get(key), n):
            raise BadInput(f"{where}: conquered {key} is not {n} numbers")
    steps = conquered.get("steps")
    if not isinstance(steps, dict) or not all(_numbers(steps.get(v), n) for v in VARIANTS):
        raise BadInput(f"{where}: conquered steps lacks {n} numbers for a variant")
    envs = table["envs_per_genome"]
    if envs is not None:
        if not isinstance(envs, dict) or not isinstance(envs.get("training_set_size"), list):
            raise BadInput(f"{where}: envs_per_genome is not an object of lists")
        m = len(envs["training_set_size"])
        by_variant = envs.get("envs_by_variant")
        series = [envs.get(k) for k in ENVS_KEYS[:3]]
        if by_variant is not None:
            if not isinstance(by_variant, dict):
                raise BadInput(f"{where}: envs_by_variant is not an object")
            series += [by_variant.get(v) for v in VARIANTS]
        if not all(_numbers(s, m) for s in series):
            raise BadInput(f"{where}: envs_per_genome's lists are not {m} numbers each")
    return table


def run_cost_table(run_dir: Path) -> dict[str, Any]:
    """The compact cost table of a finished run directory, from its events: Fig. 7's table
    (:func:`cost_table`) for a crowding run, :func:`shaping_cost_table` for a Pareto-GA run."""
    summary = read_json(Path(run_dir) / SUMMARY)
    if isinstance(summary, dict) and "generations" in summary:
        return cost_table(Path(run_dir))
    return shaping_cost_table(Path(run_dir))


def write_cost_table(run_dir: Path) -> Path:
    """Write ``run_dir/cost.json``, the run's compact cost table: what ``evo report`` needs
    of the run besides summary.json, so the event log need not be kept. Returns its path."""
    path = Path(run_dir) / COST_FILE
    atomic_write_json(path, run_cost_table(run_dir))
    return path


def checked_cost_file(data: Any, where: str) -> dict[str, Any]:
    """A cost file of either kind, checked."""
    if isinstance(data, dict) and data.get("kind") == "shaping":
        return checked_shaping_table(data, where)
    if _is_table_like(data):
        return checked_table(data, where)
    raise BadInput(f"{where}: not a cost table")


def load_run_costs(run_dir: Path, cache: bool = True) -> dict[str, Any]:
    """The cost table of a finished run directory: its cost.json when that belongs to its
    summary.json (same front_history_sha256), else rebuilt from events.jsonl (and, with
    ``cache``, written as cost.json if the directory is writable). BadInput when neither."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise BadInput(f"{run_dir}: run directory does not exist")
    summary = read_json(run_dir / SUMMARY)
    if not isinstance(summary, dict):
        raise BadInput(f"{run_dir / SUMMARY}: not a JSON object")
    path = run_dir / COST_FILE
    has_events = (run_dir / EVENTS).is_file()
    if path.is_file():
        table = checked_cost_file(read_json(path), str(path))
        if table["front_history_sha256"] == summary.get("front_history_sha256"):
            return table
        if not has_events:
            raise BadInput(
                f"{path}: its front_history_sha256 is not {SUMMARY}'s (another run's cost "
                f"file?) and there is no {EVENTS} to rebuild it from"
            )
    elif not has_events:
        raise BadInput(f"{run_dir}: neither {COST_FILE} nor {EVENTS}: no costs to report")
    table = run_cost_table(run_dir)
    if cache:
        with contextlib.suppress(OSError):  # a read-only copy needs the table, not the file
            atomic_write_json(path, table)
    return table


# -------------------------------------------------------------- campaigns and run sets
@dataclass(frozen=True)
class RunCosts:
    name: str
    table: dict[str, Any]

    @property
    def shaping(self) -> bool:
        return self.table.get("kind") == "shaping"


@dataclass(frozen=True)
class Sources:
    """The runs a report covers: ``description`` names them without paths."""

    description: str
    runs: list[RunCosts]
    left_out: dict[str, int]  # status -> runs of the campaign not done (not reported)
    total: int


def is_campaign_dir(path: Path) -> bool:
    return Path(path).is_dir() and (Path(path) / CAMPAIGN_FILE).is_file()


def load_campaign(campaign_dir: Path) -> Sources:
    """The done runs of a campaign directory (campaign.json's ``runs``: name, dir, status),
    each as its cost table; the runs not done yet are counted by status and left out."""
    campaign_dir = Path(campaign_dir)
    where = campaign_dir / CAMPAIGN_FILE
    data = read_json(where)
    if not isinstance(data, dict) or not isinstance(data.get("runs"), list):
        raise BadInput(f"{where}: not a campaign index (no runs list)")
    runs: list[RunCosts] = []
    left_out: Counter[str] = Counter()
    names: set[str] = set()
    for i, entry in enumerate(data["runs"], 1):
        if not (
            isinstance(entry, dict)
            and isinstance(entry.get("name"), str)
            and isinstance(entry.get("dir"), str)
        ):
            raise BadInput(f"{where}: run {i} is not an object with a name and a dir")
        name = entry["name"]
        if name in names:
            raise BadInput(f"{where}: run {name!r} is listed twice")
        names.add(name)
        if entry.get("status") != "done":
            left_out[str(entry.get("status"))] += 1
            continue
        run_dir = campaign_dir / entry["dir"]
        if not run_dir.is_dir():
            raise BadInput(f"{run_dir}: run directory missing (run {name} is done in {where})")
        runs.append(RunCosts(name, load_run_costs(run_dir)))
    if not runs:
        raise BadInput(f"{where}: no run is done yet ({_status_text(dict(left_out)) or 'none'})")
    plan = data.get("plan_sha256")
    description = f"campaign {CAMPAIGN_FILE}" + (
        f" (plan_sha256 {plan[:16]})" if isinstance(plan, str) else ""
    )
    return Sources(description, runs, dict(left_out), len(data["runs"]))


def load_run_dirs(run_dirs: list[Path]) -> Sources:
    """Finished run directories as the runs of one report (labelled by directory name)."""
    names = [Path(d).name for d in run_dirs]
    if len(set(names)) < len(names):
        names = [str(d) for d in run_dirs]
    runs = [RunCosts(n, load_run_costs(Path(d))) for n, d in zip(names, run_dirs, strict=True)]
    return Sources(f"{len(runs)} run directories", runs, {}, len(runs))


def _status_text(counts: dict[str, int]) -> str:
    return ", ".join(f"{status} {n}" for status, n in sorted(counts.items()))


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
    never change a run's decisions."""
    config = {k: v for k, v in table["config"].items() if k not in IGNORED_KEYS}
    return {"preset": table["preset"], **config}


def _value_text(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))


def _task_order(key: tuple[str, str]) -> tuple[int, str, str]:
    return (0 if key[0] == "quadruped" else 1, key[0], key[1])  # the paper's: locomotion first


def group_tasks(runs: list[RunCosts]) -> list[TaskRuns]:
    """Runs by task (task name, arm objectives), quadruped first. Runs of one task whose
    setups differ (preset, config other than seed, checkpoint_s, lease_s) become separate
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
    k: np.ndarray  # 1..K, K the last k that MIN_RUNS_AT_K runs conquered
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


def student_t_quantile(p: float, df: int) -> float:
    """The ``p`` quantile of Student's t with ``df`` degrees of freedom: exact for 1 and 2,
    else the Cornish-Fisher expansion in 1/df (within 0.2 % at df = 3, 1e-5 from df = 9)."""
    if df < 1:
        raise ValueError("df must be at least 1")
    if df == 1:
        return math.tan(math.pi * (p - 0.5))
    if df == 2:
        return (2 * p - 1) * math.sqrt(2 / (4 * p * (1 - p)))
    from statistics import NormalDist

    z = NormalDist().inv_cdf(p)
    terms = (
        (z**3 + z) / 4,
        (5 * z**5 + 16 * z**3 + 3 * z) / 96,
        (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / 384,
        (79 * z**9 + 776 * z**7 + 1482 * z**5 - 1920 * z**3 - 945 * z) / 92160,
    )
    return z + sum(t / df ** (i + 1) for i, t in enumerate(terms))


def a2_interval(
    k: np.ndarray, per_run: np.ndarray, seed: int = BOOTSTRAP_SEED, level: float = LEVEL
) -> Interval:
    """The quadratic coefficient a2 of the mean cost curve (mean at k over the runs that
    conquered k) with its ``level`` interval over runs: the runs resampled whole
    (``RESAMPLES`` times, a fresh ``default_rng(seed)``), the quadratic refitted to each
    resample's mean curve; the interval is a2 +- t(n - 1) * sqrt(n / (n - 1)) * the standard
    deviation of those refits. The percentile interval of so few runs is too narrow: with
    an a2 of 0 it excludes 0 for 2 runs in about 45 % of campaigns and for 12 runs in about
    11 %; this one in about 5 % (tests/test_analysis.py measures it)."""
    a2 = fit(k, column_means(per_run), 2).coefficients[0]
    n = per_run.shape[0]
    if n < 2:
        return Interval(a2, math.nan, math.nan, n)
    refits = polyfits(k, resampled_means(per_run, np.random.default_rng(seed)), 2)[:, 0]
    refits = refits[np.isfinite(refits)]
    if refits.size < 2:
        return Interval(a2, math.nan, math.nan, n)
    half = student_t_quantile(0.5 + level / 2, n - 1) * math.sqrt(n / (n - 1)) * float(refits.std())
    return Interval(a2, a2 - half, a2 + half, n)


def a2_call(iv: Interval | None) -> str:
    """Whether a2 is significantly positive, indistinguishable from 0 or significantly
    negative, by its 95 % interval over runs (never by one fit)."""
    if iv is None:
        return "not fitted (k < 3)"
    if iv.n < 2:
        return "undecided (one run)"
    return {
        "positive": "significantly positive",
        "negative": "significantly negative",
        "undecided": "indistinguishable from 0",
    }[iv.sign()]


def shaping_curve(
    variant: str, metric: str, names: list[str], rows: list[list[float]]
) -> ShapingCurve | None:
    """The curve of ``rows`` (cumulative cost per conquest, one list per run) up to the last k
    that ``MIN_RUNS_AT_K`` runs conquered; None when no run conquered anything."""
    per_run = curve_matrix(rows)
    reached = (~np.isnan(per_run)).sum(axis=0)
    # past the k that fewer than MIN_RUNS_AT_K runs reached, one run would be the mean
    per_run = per_run[:, reached >= min(MIN_RUNS_AT_K, len(rows))]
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
class TaskResult:
    label: str
    slug: str
    runs: list[RunCosts]  # every done run of the task and setup
    seed_runs: list[RunCosts]  # one per seed: the step curves and Fig. 6
    curves: dict[tuple[str, str], ShapingCurve]  # (variant, metric)
    notes: list[str]
    envs: dict[int, tuple[float, int]]  # Fig. 6: size -> (mean envs per genome, runs)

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


def task_result(group: TaskRuns, slug: str | None = None) -> TaskResult:
    """Table II and Fig. 5 of one task: steps of all four variants over one run per seed,
    CPU seconds of each variant over the runs that ran it."""
    seed_runs = one_run_per_seed(group.runs)
    curves: dict[tuple[str, str], ShapingCurve] = {}
    for v in VARIANTS:
        names = [r.name for r in seed_runs]
        c = shaping_curve(v, "steps", names, [r.table["conquered"]["steps"][v] for r in seed_runs])
        if c is not None:
            curves[(v, "steps")] = c
        ran = [r for r in group.runs if r.table["variant"] == v]
        rows = [r.table["conquered"]["cpu_s"] for r in ran]
        c = shaping_curve(v, "cpu_s", [r.name for r in ran], rows)
        if c is not None:
            curves[(v, "cpu_s")] = c
    notes = list(group.notes)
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


def _reach_lines(r: TaskResult) -> list[str]:
    reach = [len(run.table["conquered"]["k"]) for run in r.seed_runs]
    most = max(reach, default=0)
    if most == 0:
        return ["no run conquered an environment"]
    c = r.curves[("ws0bs0", "steps")]
    ks = [str(k) for k in range(1, most + 1)]
    lines = [
        "| k | " + " | ".join(ks) + " |",
        "|---|" + "---|" * len(ks),
        "| runs that conquered k | "
        + " | ".join(str(sum(n >= k for n in reach)) for k in range(1, most + 1))
        + " |",
    ]
    if len(c.k) < most:
        lines += [
            "",
            f"the curves end at k = {len(c.k)}: fewer than {MIN_RUNS_AT_K} runs conquered more",
        ]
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


def _seeds_text(r: TaskResult) -> str:
    seeds = sorted({run.table["seed"] for run in r.runs}, key=lambda s: (str(type(s)), s))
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
        calls = {v: (r.curves[(v, "steps")].call if (v, "steps") in r.curves else "-")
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
) -> str:
    reported = len(sources.runs)
    lines = [
        "# Cost of shaping per stopping variant (Bongard 2011, Table II, Fig. 5, Fig. 6)",
        "",
        f"made by: {command}",
        f"source: {sources.description}: {sources.total} runs, {reported} done and reported",
    ]
    if sources.left_out:
        lines.append(
            f"left out: {_plural(sum(sources.left_out.values()), 'run')} not done yet "
            f"({_status_text(sources.left_out)})"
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
            label = f"{v} ({LABELS[v]}), {len(c.runs)} runs"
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


# -------------------------------------------------------------------------- writing
def write_shaping_report(
    sources: Sources, out_dir: Path, command: str, depth: int | None = None
) -> tuple[str, list[Path], list[DepthResult]]:
    """report.md, fig5-<task>.png/.svg per task and fig6.png/.svg for the Pareto-GA runs of
    ``sources``; Fig. 7 (fig7.*) for its symreg runs. Returns the text, the paths written and
    Fig. 7's per-depth results (check their ``mismatches``)."""
    from evo_iupg.master.report import _save

    shaping = [r for r in sources.runs if r.shaping]
    crowding = [r for r in sources.runs if not r.shaping]
    groups = group_tasks(shaping)
    slugs: list[str] = []
    for g in groups:
        slug = _slug(g.label)
        slugs.append(slug if slug not in slugs else f"{slug}-{len(slugs) + 1}")
    results = [task_result(g, s) for g, s in zip(groups, slugs, strict=True)]
    per_task = {r.label: {n: v for n, (v, _) in r.envs.items()} for r in results if r.envs}
    f6 = fig6_fit(per_task) if results else None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    notes: list[str] = []
    fig7: list[DepthResult] = []
    if crowding:
        try:
            _, paths, fig7 = write_fig7_tables(
                [(r.name, r.table) for r in crowding], out_dir, command, depth
            )
            written += paths
            notes.append(f"symreg: {len(crowding)} runs, Fig. 7 in fig7.txt")
        except BadInput as exc:
            if depth is not None:
                raise
            notes.append(f"symreg: {len(crowding)} runs left out of Fig. 7 ({exc})")
    elif depth is not None:
        raise BadInput("--depth applies to Fig. 7: these runs hold no symreg run")
    for r in results:
        written += _save(draw_fig5(r), out_dir, f"fig5-{r.slug}")
    if f6 is not None and f6.sizes.size:
        written += _save(draw_fig6(f6), out_dir, "fig6")
    text = shaping_text(sources, results, f6, command, notes)
    (out_dir / REPORT_FILE).write_text(text, encoding="utf-8")
    written.append(out_dir / REPORT_FILE)
    return text, written, fig7


def write_campaign_report(
    campaign_dir: Path, out_dir: Path | None, command: str, depth: int | None = None
) -> tuple[str, list[Path], list[DepthResult]]:
    """:func:`write_shaping_report` of a campaign directory's done runs (default out:
    CAMPAIGN_DIR/report)."""
    out = Path(out_dir) if out_dir is not None else Path(campaign_dir) / "report"
    return write_shaping_report(load_campaign(campaign_dir), out, command, depth)


def write_runs_report(
    run_dirs: list[Path], out_dir: Path, command: str
) -> tuple[str, list[Path], list[DepthResult]]:
    """:func:`write_shaping_report` of finished robot run directories."""
    return write_shaping_report(load_run_dirs(run_dirs), Path(out_dir), command)
