"""The controlled test of the cost model's theory: the cap sweep's table, per cell.

    python bench/cap_sweep.py docs/data/campaign_cap_sweep          # the table (markdown)
    python bench/cap_sweep.py docs/data/campaign_cap_sweep --json sweep.json

Reads every finished run of the campaign (deploy/campaigns/cap_sweep.toml) through its compact
cost table (cost.json, written from the events when missing) and groups the runs by cell
(environment, threshold, cap). Per cell: the runs done and their successes; the measured slope
of m_k (environments started per genome with both kinds of stopping) against k, mean and 95 %
t interval over the runs that have one (evo report's cost model: sizes with at least 30
genomes, runs with at least 3 such sizes); the slope the theory predicts from each run's own
rows; and q, the share of genome evaluations at k >= 2 not dominated in the first environment
they ran.

The prediction (docs/results.md, "Polynomial to linear"): with start value c (Hmax = 1
uncapped, theta capped), front level b_k (cost.json's front_mean, averaged over objectives) and
the children's mean value v_k on the environments they finished (child_value), a child is first
dominated after about m*_k = k (c - b_k) / (c - v_k) environments, clipped to [1, k]; the
predicted slope is the least-squares slope of m*_k over the same sizes as the measured one.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from evo_iupg.master.analysis.cost_model import (
    MIN_CHILDREN,
    MIN_SIZES,
    counted_sizes,
    least_squares_slope,
    run_rows,
    run_slope,
)
from evo_iupg.master.analysis.costs import load_run_costs
from evo_iupg.master.analysis.stats import t_interval

VARIANT = "ws1bs1"


def cell_of(config: dict[str, Any]) -> tuple[str, float, str]:
    """(environment, threshold, cap) of a run's config."""
    env = str(config.get("env_id", "")).split("/")[-1]
    return env, float(config["thresholds"][0]), str(config.get("cap", "none"))


def predicted_m(epochs: dict[str, Any], i: int, start: float) -> float | None:
    """m*_k at row ``i`` of the per-epoch rows: k (c - b) / (c - v), clipped to [1, k]."""
    k = epochs["k"][i]
    front, child = epochs["front_mean"][i], epochs.get("child_value", [None] * (i + 1))[i]
    if front is None or child is None:
        return None
    b, v = float(np.mean(front)), float(np.mean(child))
    if start - v <= 0:
        return float(k)  # no deficit: nothing falls, the child runs every environment
    return float(min(k, max(1.0, k * (start - b) / (start - v))))


def run_figures(table: dict[str, Any], name: str) -> dict[str, Any]:
    """One run's measured slope, predicted slope and q."""
    rows = run_rows(name, table)
    config = table.get("config") or {}
    epochs = table.get("epochs")
    out: dict[str, Any] = {"success": bool(table.get("success")), "slope": None}
    out["conquered"] = len(table["conquered"]["k"]) if table.get("conquered") else 0
    if rows is None:
        return out
    out["slope"] = run_slope(rows, VARIANT)
    if not epochs:
        return out
    start = float(config["thresholds"][0]) if config.get("cap") == "threshold" else 1.0
    at = counted_sizes(rows, MIN_CHILDREN)
    pairs = [(rows.sizes[i], predicted_m(epochs, int(i), start)) for i in at]
    pairs = [(k, m) for k, m in pairs if m is not None]
    if len(pairs) >= max(MIN_SIZES, 2):
        out["predicted"] = least_squares_slope([k for k, _ in pairs], [m for _, m in pairs])
    later = [i for i, k in enumerate(epochs["k"]) if k >= 2 and epochs["genomes"][i]]
    genomes = sum(epochs["genomes"][i] for i in later)
    if genomes:
        first = sum(epochs["dominated_in_first"][i] for i in later)
        out["q"] = 1.0 - first / genomes
    return out


def _mean_ci(values: list[float]) -> dict[str, Any]:
    iv = t_interval(values)
    return {"mean": iv.mean, "ci": [iv.lo, iv.hi], "runs": iv.n}


def sweep_table(campaign: Path) -> list[dict[str, Any]]:
    index = json.loads((campaign / "campaign.json").read_text())
    cells: dict[tuple[str, float, str], list[dict[str, Any]]] = defaultdict(list)
    for run in index["runs"]:
        if run.get("status") != "done":
            continue
        table = load_run_costs(campaign / "runs" / run["name"])
        cells[cell_of(table.get("config") or {})].append(run_figures(table, run["name"]))
    out = []
    for (env, theta, cap), runs in sorted(cells.items()):
        slopes = [r["slope"] for r in runs if r.get("slope") is not None]
        predicted = [r["predicted"] for r in runs if r.get("predicted") is not None]
        qs = [r["q"] for r in runs if r.get("q") is not None]
        out.append(
            {
                "env": env,
                "threshold": theta,
                "cap": cap,
                "runs": len(runs),
                "successes": sum(r["success"] for r in runs),
                "conquered_median": float(np.median([r["conquered"] for r in runs])),
                "slope": _mean_ci(slopes),
                "predicted": _mean_ci(predicted),
                "q": float(np.mean(qs)) if qs else None,
            }
        )
    return out


def _f(x: float | None, digits: int = 2) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| environment | theta | cap | runs | successes | conquered (median) | runs with a slope "
        "| slope of m_k [95 % CI] | predicted | q |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s, p = r["slope"], r["predicted"]
        ci = f" [{_f(s['ci'][0])}, {_f(s['ci'][1])}]" if s["runs"] > 1 else ""
        lines.append(
            f"| {r['env']} | {r['threshold']:g} | {r['cap']} | {r['runs']} | {r['successes']} "
            f"| {r['conquered_median']:g} | {s['runs']} | {_f(s['mean'])}{ci} "
            f"| {_f(p['mean'])} | {_f(r['q'])} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("campaign", type=Path)
    parser.add_argument("--json", type=Path, help="also write the table as JSON")
    args = parser.parse_args(argv)
    if not (args.campaign / "campaign.json").is_file():
        print(f"cap_sweep: {args.campaign} is not a campaign directory", file=sys.stderr)
        return 2
    rows = sweep_table(args.campaign)
    print(markdown(rows))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
