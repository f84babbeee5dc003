"""Across runs: the cost of shaping per stopping variant (Bongard 2011, Fig. 5 and Table II).

For every run, each conquest event records, for all four WS x BS variants, the steps that
variant would have simulated up to that moment (exact counterfactuals). The mean over
runs of that cost against k (environments conquered), with linear and quadratic fits, shows
how run time grows: the paper reports polynomial growth without stopping and nearly linear
growth with both kinds. The nonlinear contribution is a2 / (a1 + a2) of the quadratic fit
a2 k^2 + a1 k + a0.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from evo_iupg.common.core.accounting import VARIANTS
from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.rundir import SUMMARY, read_json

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
