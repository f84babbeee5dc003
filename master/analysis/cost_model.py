"""The cost model of shaping: what stopping changes against what the search does.

The cumulative cost to conquer K environments is C(K) = sum over k <= K of E_k m_k t_k: E_k
evaluations at training-set size k, m_k environments each starts (between stopping cuts it),
t_k steps per environment started (within stopping cuts it). Per task (its runs, one per seed)
and stopping variant:

- per run, the least-squares slope of m_k against k over the sizes with at least
  ``MIN_CHILDREN`` genome evaluations (init and child, Fig. 6's), for runs with at least
  ``MIN_SIZES`` such sizes; over runs their mean with a Student-t interval;
- per k, pooled and per run: E_k, m_k (mean and interval over runs; pooled, weighted by the
  genomes evaluated), steps per genome and the front's level (where the per-epoch rows exist);
- Kaplan-Meier estimates of the cumulative steps to conquer k, every run that did not conquer
  k censored at its end (its whole cost in that variant), with the median and its interval
  (Brookmeyer-Crowley, from the log-log band of Greenwood's variance); the ratio of each
  variant's median to the one without stopping;
- C(K) reconstructed from the rows against the cost measured at each conquest.

Pure functions of cost tables (cost.json): a table with per-epoch rows (``epochs``) gives every
quantity, one with only ``envs_per_genome`` (runs recorded before the rows existed) the slopes,
m_k, E_k as genome evaluations, the Kaplan-Meier medians and C(K) with the run's mean steps
per environment started."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist
from typing import Any

import numpy as np
from evo_iupg.common.core.accounting import VARIANTS
from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.analysis.stats import LEVEL, Interval, fit, t_interval

#: a size counts toward a run's slope when this many genomes were evaluated at it
MIN_CHILDREN = 30
#: a run has a slope when this many sizes count
MIN_SIZES = 3
BASELINE = "ws0bs0"
#: the survival at which the median is read, with room for the rounding of the products
HALF = 0.5 + 1e-12


# --------------------------------------------------------------------- Kaplan-Meier
@dataclass(frozen=True)
class Survival:
    """The Kaplan-Meier estimate: at each distinct time an event was observed, the subjects
    at risk, the events, the survival just after it and Greenwood's sum d / (n (n - d))."""

    times: np.ndarray
    at_risk: np.ndarray
    events: np.ndarray
    survival: np.ndarray
    greenwood: np.ndarray
    subjects: int

    @property
    def observed(self) -> int:
        return int(self.events.sum())

    def at(self, t: float) -> float:
        """S(t): the survival just after time ``t``."""
        i = int(np.searchsorted(self.times, t, side="right"))
        return 1.0 if i == 0 else float(self.survival[i - 1])


def kaplan_meier(times: Sequence[float], observed: Sequence[bool]) -> Survival:
    """The Kaplan-Meier estimator of subjects observed at ``times``: an event where
    ``observed``, else censored there (a subject censored at an event's time is at risk at
    it). BadInput for lists of different lengths or a time that is not a finite number."""
    t = np.asarray(times, dtype=float)
    seen = np.asarray(observed, dtype=bool)
    if t.shape != seen.shape or t.ndim != 1:
        raise BadInput(f"kaplan_meier: {t.size} times but {seen.size} observed flags")
    if not np.all(np.isfinite(t)):
        raise BadInput("kaplan_meier: a time is not a finite number")
    event_times = np.unique(t[seen])
    at_risk = np.array([(t >= u).sum() for u in event_times], dtype=int)
    events = np.array([((t == u) & seen).sum() for u in event_times], dtype=int)
    survival = np.cumprod(1.0 - events / at_risk) if event_times.size else np.zeros(0)
    with np.errstate(divide="ignore"):
        terms = events / (at_risk * (at_risk - events).astype(float))
    return Survival(event_times, at_risk, events, survival, np.cumsum(terms), int(t.size))


def survival_band(s: Survival, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """The pointwise ``level`` band of S at each event time, on the log(-log S) scale (it
    stays inside [0, 1]); a survival of 0 has the band [0, 0]."""
    z = NormalDist().inv_cdf(0.5 + level / 2)
    lo, hi = np.zeros_like(s.survival), np.zeros_like(s.survival)
    inside = (s.survival > 0) & (s.survival < 1)
    log_s = np.log(s.survival[inside])
    spread = z * np.sqrt(s.greenwood[inside]) / np.abs(log_s)
    lo[inside] = s.survival[inside] ** np.exp(spread)
    hi[inside] = s.survival[inside] ** np.exp(-spread)
    whole = s.survival >= 1
    lo[whole] = hi[whole] = 1.0
    return lo, hi


def _first_time_at_or_below_half(times: np.ndarray, values: np.ndarray) -> float | None:
    below = np.flatnonzero(values <= HALF)
    return float(times[below[0]]) if below.size else None


@dataclass(frozen=True)
class Median:
    """The Kaplan-Meier median and its interval; None where the survival (or the band's
    bound) never falls to one half: not reached."""

    median: float | None
    lo: float | None
    hi: float | None
    subjects: int
    observed: int


def km_median(s: Survival, level: float = LEVEL) -> Median:
    """The median (the first time S falls to one half or below) and its ``level`` interval:
    the first times the band's lower and upper bounds fall there (Brookmeyer and Crowley)."""
    lo_band, hi_band = survival_band(s, level)
    return Median(
        _first_time_at_or_below_half(s.times, s.survival),
        _first_time_at_or_below_half(s.times, lo_band),
        _first_time_at_or_below_half(s.times, hi_band),
        s.subjects,
        s.observed,
    )


# ---------------------------------------------------------------- one run's rows
@dataclass(frozen=True)
class RunRows:
    """What the model needs of one run, per training-set size (``sizes``): genome evaluations
    and, per variant, the environments they started; from per-epoch rows also all
    evaluations, the steps of the genome evaluations and the front's level. Per conquest the
    cumulative steps of each variant; the run's whole steps and environments per variant."""

    name: str
    sizes: np.ndarray
    genomes: np.ndarray
    envs: dict[str, np.ndarray]
    conquered: dict[str, list[float]]
    totals: dict[str, float] | None
    env_totals: dict[str, float] | None
    steps_per_env: int | None
    evaluations: np.ndarray | None = None  # the per-epoch rows only
    steps: dict[str, np.ndarray] | None = None
    #: what each variant counts for the results of an earlier epoch taken at each size
    stale_steps: dict[str, np.ndarray] | None = None
    front: dict[str, list[Any]] | None = None  # front_best, front_min, front_mean per size

    @property
    def has_epochs(self) -> bool:
        return self.evaluations is not None

    @property
    def reached(self) -> int:
        return len(self.conquered[BASELINE])

    def at(self, k: int) -> int | None:
        """The index of size ``k`` in the rows, or None."""
        hits = np.flatnonzero(self.sizes == k)
        return int(hits[0]) if hits.size else None


def _array(values: Sequence[float]) -> np.ndarray:
    return np.asarray(values, dtype=float)


def run_rows(name: str, table: dict[str, Any]) -> RunRows | None:
    """The rows of a Pareto-GA cost table (checked): from its ``epochs`` where it has them,
    else from ``envs_per_genome``; None when it has neither with every variant's counts."""
    epochs = table.get("epochs")
    config = table.get("config") or {}
    t = config.get("steps_per_env")
    common = {
        "name": name,
        "conquered": {v: list(table["conquered"]["steps"][v]) for v in VARIANTS},
        "totals": table.get("steps_by_variant"),
        "env_totals": table.get("envs_by_variant"),
        "steps_per_env": t if isinstance(t, int) else None,
    }
    if epochs:
        return RunRows(
            sizes=np.asarray(epochs["k"], dtype=int),
            genomes=_array(epochs["genomes"]),
            envs={v: _array(epochs["envs_by_variant"][v]) for v in VARIANTS},
            evaluations=_array(epochs["evaluations"]),
            steps={v: _array(epochs["steps_by_variant"][v]) for v in VARIANTS},
            stale_steps={v: _array(epochs["stale_steps_by_variant"][v]) for v in VARIANTS},
            front={key: list(epochs[key]) for key in ("front_best", "front_min", "front_mean")},
            **common,
        )
    envs = table.get("envs_per_genome")
    if not envs or envs.get("envs_by_variant") is None:
        return None
    return RunRows(
        sizes=np.asarray(envs["training_set_size"], dtype=int),
        genomes=_array(envs["genomes"]),
        envs={v: _array(envs["envs_by_variant"][v]) for v in VARIANTS},
        **common,
    )


# ------------------------------------------------------------------------- slopes
def least_squares_slope(x: Sequence[float], y: Sequence[float]) -> float:
    """The slope of the least-squares line through (x, y): at least two distinct x."""
    x_, y_ = _array(x), _array(y)
    if x_.size != y_.size or np.unique(x_).size < 2:
        raise BadInput(f"least_squares_slope: {x_.size} x and {y_.size} y, two distinct x needed")
    return fit(x_, y_, 1).coefficients[0]


def counted_sizes(run: RunRows, min_children: int = MIN_CHILDREN) -> np.ndarray:
    """The indices of the sizes at which the run evaluated at least ``min_children`` genomes."""
    return np.flatnonzero(run.genomes >= min_children)


def envs_per_genome(run: RunRows, variant: str) -> np.ndarray:
    """m_k: environments started per genome evaluation at each size (NaN without genomes)."""
    return np.divide(
        run.envs[variant],
        run.genomes,
        out=np.full(run.genomes.shape, np.nan),
        where=run.genomes > 0,
    )


def run_slope(
    run: RunRows, variant: str, min_children: int = MIN_CHILDREN, min_sizes: int = MIN_SIZES
) -> float | None:
    """The least-squares slope of m_k against k over the sizes with at least
    ``min_children`` genome evaluations; None for fewer than ``min_sizes`` such sizes."""
    at = counted_sizes(run, min_children)
    if at.size < max(min_sizes, 2):
        return None
    return least_squares_slope(run.sizes[at], envs_per_genome(run, variant)[at])


@dataclass(frozen=True)
class Slopes:
    """One variant's per-run slopes of m_k, their mean with its t interval, and the line
    through every counted (run, k) point."""

    per_run: dict[str, float]
    mean: Interval
    sd: float
    pooled_line: tuple[float, float] | None  # (intercept, slope)
    points: int


def variant_slopes(
    runs: list[RunRows], variant: str, min_children: int = MIN_CHILDREN, min_sizes: int = MIN_SIZES
) -> Slopes:
    """The runs' slopes of m_k (:func:`run_slope`), their mean and t interval over the runs
    with a slope, and the least-squares line through every counted (run, k) point."""
    per_run = {
        r.name: s for r in runs if (s := run_slope(r, variant, min_children, min_sizes)) is not None
    }
    values = np.array(list(per_run.values()), dtype=float)
    xs = [float(r.sizes[i]) for r in runs for i in counted_sizes(r, min_children)]
    ys = [
        float(envs_per_genome(r, variant)[i]) for r in runs for i in counted_sizes(r, min_children)
    ]
    line = None
    if len(set(xs)) >= 2:
        slope, intercept = fit(_array(xs), _array(ys), 1).coefficients
        line = (intercept, slope)
    sd = float(values.std(ddof=1)) if values.size > 1 else math.nan
    return Slopes(per_run, t_interval(values), sd, line, len(xs))


# ------------------------------------------------------------------------ per k
def _interval(values: list[float]) -> dict[str, Any]:
    iv = t_interval(values)
    return {"mean": _num(iv.mean), "ci": [_num(iv.lo), _num(iv.hi)], "runs": iv.n}


def _num(x: float | None) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def _at_k(runs: list[RunRows], k: int) -> list[tuple[RunRows, int]]:
    """(run, index of size k) for the runs with rows at size k."""
    return [(r, i) for r in runs if (i := r.at(k)) is not None]


def _pooled(at_k: list[tuple[RunRows, int]], part: Any) -> float | None:
    """The sum of ``part(run, i)`` over the sum of the genomes: a mean weighted by genomes."""
    den = sum(float(r.genomes[i]) for r, i in at_k)
    return sum(float(part(r, i)) for r, i in at_k) / den if den else None


def _front_level(at_k: list[tuple[RunRows, int]]) -> dict[str, list[float]] | None:
    """Per level (best, min, mean) and objective, the mean over the runs that hold it."""
    levels: dict[str, list[list[float]]] = {}
    for r, i in at_k:
        for key, rows in (r.front or {}).items():
            if rows[i] is not None:
                levels.setdefault(key, []).append(rows[i])
    if not levels:
        return None
    return {key: [float(x) for x in np.mean(rows, axis=0)] for key, rows in levels.items()}


def _rate(
    at_k: list[tuple[RunRows, int]], counted: list[tuple[RunRows, int]], part: Any
) -> dict[str, Any]:
    """A per-genome rate: its mean and interval over the ``counted`` runs, pooled over all."""
    return {
        **_interval([float(part(r, i) / r.genomes[i]) for r, i in counted]),
        "pooled": _num(_pooled(at_k, part)),
    }


def per_k_table(runs: list[RunRows], min_children: int = MIN_CHILDREN) -> list[dict[str, Any]]:
    """Per training-set size pooled over runs: the genome evaluations (E_k; all evaluations
    too where every run has per-epoch rows) over the runs that conquered k (a size they
    finished); m_k per variant, its mean and t interval over the runs with at least
    ``min_children`` genomes there and pooled over all runs weighted by their genomes; steps
    per genome likewise (per-epoch rows); the front's mean level when the epoch ended."""
    out = []
    for k in sorted({int(k) for r in runs for k in r.sizes}):
        at_k = _at_k(runs, k)
        # the runs that finished size k; one without genomes there (conquered on its
        # re-evaluated front) evaluated none
        done = [(r, r.at(k)) for r in runs if r.reached >= k]
        counted = [(r, i) for r, i in at_k if r.genomes[i] >= min_children]
        row: dict[str, Any] = {
            "k": k,
            "runs_at_k": len(at_k),
            "genomes_pooled": int(sum(r.genomes[i] for r, i in at_k)),
            "genomes": _interval([0.0 if i is None else float(r.genomes[i]) for r, i in done]),
            "m": {v: _rate(at_k, counted, lambda r, i, v=v: r.envs[v][i]) for v in VARIANTS},
        }
        if done and all(r.evaluations is not None for r, _ in done):
            row["evaluations"] = _interval(
                [0.0 if i is None else float(r.evaluations[i]) for r, i in done]  # type: ignore[index]
            )
        stepped = [(r, i) for r, i in at_k if r.steps is not None]
        if stepped:
            row["steps_per_genome"] = {
                v: _rate(
                    stepped,
                    [(r, i) for r, i in stepped if r.genomes[i] >= min_children],
                    lambda r, i, v=v: r.steps[v][i],
                )
                for v in VARIANTS
            }
        row["front"] = _front_level(at_k)
        out.append(row)
    return out


def run_table(run: RunRows) -> dict[str, Any]:
    """One run's rows: per size the genome evaluations, m_k and (per-epoch rows) all
    evaluations, steps per genome and the front's level."""
    m = {v: [_num(x) for x in envs_per_genome(run, v)] for v in VARIANTS}
    out: dict[str, Any] = {
        "source": "epochs" if run.has_epochs else "envs_per_genome",
        "k": [int(k) for k in run.sizes],
        "genomes": [int(g) for g in run.genomes],
        "m": m,
        "conquered": run.reached,
    }
    if run.has_epochs:
        assert run.evaluations is not None and run.steps is not None
        out["evaluations"] = [int(e) for e in run.evaluations]
        out["steps_per_genome"] = {
            v: [_num(s / g) if g else None for s, g in zip(run.steps[v], run.genomes, strict=True)]
            for v in VARIANTS
        }
        out["front"] = run.front
    return out


# ------------------------------------------------------------------ Kaplan-Meier per k
def conquest_times(runs: list[RunRows], k: int, variant: str) -> tuple[list[float], list[bool]]:
    """Per run the cumulative steps (``variant``) at which it conquered k, or, censored, its
    whole cost when it did not; a run that records no whole cost per variant is left out."""
    times, observed = [], []
    for r in runs:
        series = r.conquered[variant]
        if len(series) >= k:
            times.append(float(series[k - 1]))
            observed.append(True)
        elif r.totals is not None:
            times.append(float(r.totals[variant]))
            observed.append(False)
    return times, observed


def km_medians(runs: list[RunRows], level: float = LEVEL) -> dict[str, list[Median]]:
    """Per variant and k = 1 .. the most any run conquered, the Kaplan-Meier median of the
    cumulative steps to conquer k."""
    most = max((r.reached for r in runs), default=0)
    return {
        v: [km_median(kaplan_meier(*conquest_times(runs, k, v)), level) for k in range(1, most + 1)]
        for v in VARIANTS
    }


def median_ratios(medians: dict[str, list[Median]]) -> dict[str, list[float | None]]:
    """Per variant and k, its Kaplan-Meier median over the one without stopping."""
    base = medians[BASELINE]
    return {
        v: [
            m.median / b.median if m.median is not None and b.median else None
            for m, b in zip(medians[v], base, strict=True)
        ]
        for v in VARIANTS
    }


# --------------------------------------------------------------------- C(K) check
def reconstructed_cost(run: RunRows, variant: str) -> np.ndarray | None:
    """C(K) per size in the rows, cumulative: the sum over sizes up to K of E_k m_k t_k.
    From per-epoch rows E_k m_k t_k is the steps of the genome evaluations plus a full
    environment per re-evaluation (and what the variant counts of the results of an earlier
    epoch taken at size k: distributed runs); from envs_per_genome (no re-evaluations, no
    steps per size) it is the genomes' environments times the run's mean steps per
    environment started in that variant. None where that mean is not known."""
    if run.steps is not None and run.evaluations is not None and run.steps_per_env:
        reevals = (run.evaluations - run.genomes) * run.steps_per_env
        stale = run.stale_steps[variant] if run.stale_steps else 0.0
        return np.cumsum(run.steps[variant] + reevals + stale)
    if not run.totals or not run.env_totals or not run.env_totals[variant]:
        return None
    per_env = run.totals[variant] / run.env_totals[variant]
    return np.cumsum(run.envs[variant] * per_env)


def cost_check(run: RunRows, variant: str) -> dict[str, Any] | None:
    """The model's C(K) against the cost measured at each conquest K and at the run's end."""
    model = reconstructed_cost(run, variant)
    if model is None:
        return None
    measured, modelled = [], []
    for k, cost in enumerate(run.conquered[variant], 1):
        # every evaluation at sizes up to K came before K's conquest
        upto = np.flatnonzero(run.sizes <= k)
        modelled.append(float(model[upto[-1]]) if upto.size else 0.0)
        measured.append(float(cost))
    end = float(run.totals[variant]) if run.totals else None
    return {
        "modelled": modelled,
        "measured": measured,
        "end_modelled": float(model[-1]) if model.size else 0.0,
        "end_measured": end,
    }


def ratio_summary(checks: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Over runs, the modelled over the measured cost at each run's last conquest and at its
    end: mean, least and most."""
    last = [
        c["modelled"][-1] / c["measured"][-1] for c in checks if c["measured"] and c["measured"][-1]
    ]
    end = [c["end_modelled"] / c["end_measured"] for c in checks if c["end_measured"]]
    if not end:
        return None

    def stats(values: list[float]) -> dict[str, Any]:
        if not values:
            return {"mean": None, "min": None, "max": None, "runs": 0}
        return {
            "mean": float(np.mean(values)),
            "min": min(values),
            "max": max(values),
            "runs": len(values),
        }

    return {"at_last_conquest": stats(last), "at_end": stats(end)}


# -------------------------------------------------------------------- one task
def _median_json(m: Median, k: int) -> dict[str, Any]:
    return {
        "k": k,
        "median": m.median,
        "ci": [m.lo, m.hi],
        "runs": m.subjects,
        "conquered": m.observed,
    }


def task_cost_model(
    named_tables: list[tuple[str, dict[str, Any]]],
    min_children: int = MIN_CHILDREN,
    min_sizes: int = MIN_SIZES,
    level: float = LEVEL,
) -> dict[str, Any]:
    """The cost model of one task's runs (one per seed: (name, cost table)) as plain data."""
    runs = [r for name, table in named_tables if (r := run_rows(name, table)) is not None]
    variants: dict[str, Any] = {}
    for v in VARIANTS:
        s = variant_slopes(runs, v, min_children, min_sizes)
        checks = {r.name: c for r in runs if (c := cost_check(r, v)) is not None}
        variants[v] = {
            "slope_mean": _num(s.mean.mean),
            "slope_ci": [_num(s.mean.lo), _num(s.mean.hi)],
            "slope_sd": _num(s.sd),
            "runs": s.mean.n,
            "slopes": s.per_run,
            "pooled_line": None
            if s.pooled_line is None
            else {"intercept": s.pooled_line[0], "slope": s.pooled_line[1], "points": s.points},
            "cost_check": {"runs": checks, "ratio": ratio_summary(list(checks.values()))},
        }
    medians = km_medians(runs, level)
    ratios = median_ratios(medians)
    return {
        "runs": len(runs),
        "left_out": [name for name, table in named_tables if run_rows(name, table) is None],
        "sources": sorted({"epochs" if r.has_epochs else "envs_per_genome" for r in runs}),
        "variants": variants,
        "per_k": per_k_table(runs, min_children),
        "per_run": {r.name: run_table(r) for r in runs},
        "kaplan_meier": {
            v: [_median_json(m, k) for k, m in enumerate(ms, 1)] for v, ms in medians.items()
        },
        "median_ratio": ratios,
    }
