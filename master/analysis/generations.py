"""Fig. 7 (Bongard 2011): the cumulative cost of symbolic regression per generation with and
without stopping, across seeds and target depths; its text (fig7.txt) and figure.

Inputs are compact per-run cost tables (``costs.cost_table``, the format of
bench/symreg_paper.py) or symreg run directories. Runs with and without stopping of one
(target depth, seed) form the exactness pair: their ``front_history_sha256`` must be equal.
Over the seeds of each depth: the mean cumulative cost per generation with a 95 % bootstrap
band (seeds resampled with replacement, an explicitly seeded generator), the quadratic fit of
the mean, each seed's own quadratic coefficient with a bootstrap interval of their mean, and
the saving 1 - with/without at the last generation with its interval."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.analysis.costs import MODES, load_cost_tables
from evo_iupg.master.analysis.formatting import poly_text, sci
from evo_iupg.master.analysis.stats import (
    BOOTSTRAP_SEED,
    LEVEL,
    RESAMPLES,
    Fit,
    Interval,
    a2_interval,
    bootstrap_mean,
    fit,
    mean_interval,
)
from evo_iupg.master.rundir import PATH_BYTES

MODE_LABELS = {"none": "no stopping", "both": "stopping (within and between)"}
METRICS = {"steps": "point evaluations", "cpu_s": "CPU seconds"}
DEFAULT_DEPTH = 7
MIN_GENERATIONS = 3  # a quadratic fit of cost against generation needs three points
# the paper's depth-7 fits as it states them, y = run time in hours (Bongard 2011, Fig. 7)
PAPER_FITS = {
    "none": "1.49e-5 x^2 - 1.19e-5 x - 0.03, r^2 = 0.9999998",
    "both": "-2.06e-6 x^2 + 6.36e-4 x - 0.02, r^2 = 0.9991",
}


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
        # the same t-widened bootstrap interval as Table II's (percentile intervals over a
        # handful of seeds are too narrow); a2 of the mean curve = the mean of the seeds' a2
        a2_interval(x, per_seed),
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
    """Every depth with at least one complete pair, and the runs left out: those too short to
    fit (a budget can end a run before its third generation) and those of depths without a
    complete pair. No complete pair at all is bad input."""
    fitted, left_out = [], []
    for label, t in tables:
        if t.get("target_depth") is None:  # another crowding task than symreg
            left_out.append(f"{label} (task {t.get('task')}: Fig. 7 is per symreg target depth)")
        elif len(t["generation"]) < MIN_GENERATIONS:
            left_out.append(f"{label} ({len(t['generation'])} generations)")
        elif t["stopping"] not in MODES:
            left_out.append(f"{label} (stopping {t['stopping']})")
        else:
            fitted.append((label, t))
    by_depth = pair_runs(fitted)
    results = [depth_result(d, runs) for d, runs in by_depth.items() if runs.pairs]
    orphans = left_out + [
        label for runs in by_depth.values() if not runs.pairs for label in runs.unpaired
    ]
    if not results:
        raise BadInput(
            f"no seed has runs both with and without stopping of at least {MIN_GENERATIONS} "
            f"generations, as a quadratic fit needs ({', '.join(orphans)})"
        )
    return results, orphans


# ------------------------------------------------------------------ Fig. 7 text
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
        "Quadratic coefficient a2 of each seed's own curve; their mean (the mean curve's a2) "
        "[95 % interval: a2 +- t(n-1) sqrt(n/(n-1)) x the spread of a2 refitted to bootstrap "
        "resamples of the seeds]:",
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
        lines.append(
            f"left out (fewer than {MIN_GENERATIONS} generations, stopping other than none "
            f"and both, or no complete pair at their depth): {', '.join(orphans)}"
        )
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
    (out_dir / "fig7.txt").write_text(text, encoding="utf-8", errors=PATH_BYTES)
    written.append(out_dir / "fig7.txt")
    return text, written, results
