"""The cost model in ``evo report``: ``cost_model.json`` (every task's model as plain data,
:func:`~evo_iupg.master.analysis.cost_model.task_cost_model`), the "Cost model" section of
report.md and, per task with slopes, ``cost-model-<task>.png/.svg`` (Fig. 6 over all its
runs weighted by the genomes evaluated, beside the per-run slopes)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from evo_iupg.common.core.accounting import VARIANTS
from evo_iupg.master.analysis.cost_model import MIN_CHILDREN, MIN_SIZES, task_cost_model
from evo_iupg.master.analysis.formatting import counted, sci
from evo_iupg.master.analysis.stats import LEVEL
from evo_iupg.master.rundir import atomic_write_json

COST_MODEL_FILE = "cost_model.json"
COST_MODEL_FORMAT = 1
SLOPE_VARIANT = "ws1bs1"  # the figure's: what within and between stopping start
STOPPING_VARIANTS = ("ws1bs0", "ws0bs1", "ws1bs1")


def cost_model(
    tasks: list[tuple[str, str, list[tuple[str, dict[str, Any]]]]], command: str
) -> dict:
    """The cost model of every task: (label, slug, [(run name, cost table)], one run per
    seed) -> the contents of cost_model.json."""
    return {
        "format": COST_MODEL_FORMAT,
        "made_by": command,
        "min_children": MIN_CHILDREN,
        "min_sizes": MIN_SIZES,
        "level": LEVEL,
        "tasks": {
            label: {"slug": slug, **task_cost_model(tables)} for label, slug, tables in tasks
        },
    }


# --------------------------------------------------------------------------- text
def _f(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _s(x: float | None) -> str:
    return "-" if x is None else sci(x)


def _ci(mean: float | None, ci: list[float | None], fmt: Any = _f) -> str:
    if mean is None:
        return "-"
    if ci[0] is None and ci[1] is None:
        return fmt(mean)
    return f"{fmt(mean)} [{fmt(ci[0]) if ci[0] is not None else '-'}, " + (
        f"{fmt(ci[1])}]" if ci[1] is not None else "not reached]"
    )


def _slope_lines(model: dict[str, Any]) -> list[str]:
    lines = [
        f"Slope of m_k (environments started per genome evaluation, init and child) against "
        f"k, per run: least squares over the sizes with at least {MIN_CHILDREN} genomes "
        f"evaluated, runs with at least {MIN_SIZES} such sizes; mean over runs with its "
        f"{100 * LEVEL:.0f} % t interval; the line through every counted (run, k) point:",
        "",
        "| variant | runs with a slope | slope mean [95 % CI] | sd | per-run range "
        "| line through all points |",
        "|---|---|---|---|---|---|",
    ]
    for v in VARIANTS:
        d = model["variants"][v]
        slopes = list(d["slopes"].values())
        span = f"{min(slopes):.3f}-{max(slopes):.3f}" if slopes else "-"
        line = d["pooled_line"]
        fitted = (
            f"{line['intercept']:.3f} + {line['slope']:.3f} k ({line['points']} points)"
            if line
            else "-"
        )
        lines.append(
            f"| {v} | {d['runs']} | {_ci(d['slope_mean'], d['slope_ci'])} "
            f"| {_f(d['slope_sd'])} | {span} | {fitted} |"
        )
    per_run = model["variants"][SLOPE_VARIANT]["slopes"]
    if per_run:
        lines += [
            "",
            f"Per-run slopes ({SLOPE_VARIANT}): "
            + ", ".join(f"{name} {s:.3f}" for name, s in per_run.items()),
        ]
    return lines


def _front_text(front: dict[str, list[float]] | None) -> str:
    if not front or "front_best" not in front:
        return "-"
    return ", ".join(f"{x:.3f}" for x in front["front_best"])


def _per_k_lines(model: dict[str, Any]) -> list[str]:
    rows = model["per_k"]
    has_steps = any("steps_per_genome" in r for r in rows)
    has_evals = any("evaluations" in r for r in rows)
    head = (
        "| k | runs with genomes at k | E_k: genomes per run (runs that conquered k) "
        + ("| E_k: evaluations per run " if has_evals else "")
        + "| m_k ws0bs1 | m_k ws1bs1 | m_k ws1bs1 pooled "
        + ("| steps per genome ws0bs0 | steps per genome ws1bs1 " if has_steps else "")
        + "| front best at the epoch's end |"
    )
    lines = [
        f"Per k, over the runs (mean [95 % t interval]; m_k over the runs with at least "
        f"{MIN_CHILDREN} genomes at k; pooled: every run's genomes at k, weighted by them):",
        "",
        head,
        "|---" * (head.count("|") - 1) + "|",
    ]
    for r in rows:
        g = r["genomes"]
        cells = [str(r["k"]), str(r["runs_at_k"]), _ci(g["mean"], g["ci"], _s) + f" ({g['runs']})"]
        if has_evals:
            e = r.get("evaluations")
            cells.append("-" if e is None else _ci(e["mean"], e["ci"], _s))
        for v in ("ws0bs1", "ws1bs1"):
            m = r["m"][v]
            cells.append(_ci(m["mean"], m["ci"]) + f" ({m['runs']})")
        cells.append(_f(r["m"]["ws1bs1"]["pooled"]))
        if has_steps:
            steps = r.get("steps_per_genome") or {}
            for v in ("ws0bs0", "ws1bs1"):
                cells.append(_s(steps[v]["pooled"]) if v in steps else "-")
        cells.append(_front_text(r["front"]))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _km_lines(model: dict[str, Any]) -> list[str]:
    km, ratio = model["kaplan_meier"], model["median_ratio"]
    if not km["ws0bs0"]:
        return ["Kaplan-Meier: no run conquered an environment"]
    lines = [
        "Kaplan-Meier median of the cumulative steps to conquer k, every run that did not "
        "conquer k censored at its end (its whole cost in that variant), with its 95 % "
        "interval (Brookmeyer-Crowley, log-log); the ratio of each median to no stopping's:",
        "",
        "| k | runs conquered k | " + " | ".join(VARIANTS) + " | "
        + " | ".join(f"{v} / ws0bs0" for v in STOPPING_VARIANTS) + " |",
        "|---|---|" + "---|" * (len(VARIANTS) + len(STOPPING_VARIANTS)),
    ]  # fmt: skip
    for i, base in enumerate(km["ws0bs0"]):
        cells = [str(base["k"]), f"{base['conquered']} of {base['runs']}"]
        for v in VARIANTS:
            m = km[v][i]
            cells.append("not reached" if m["median"] is None else _ci(m["median"], m["ci"], _s))
        cells += [_f(ratio[v][i]) for v in STOPPING_VARIANTS]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _check_lines(model: dict[str, Any]) -> list[str]:
    sources = " and ".join(model["sources"]) or "-"
    lines = [
        f"C(K) = sum over k <= K of E_k m_k t_k from the rows ({sources}) against the cost "
        "measured: modelled / measured at each run's last conquest and at its end, mean "
        "[least, most] over runs. From per-epoch rows, t_k is each size's steps per "
        "environment started and the re-evaluations count; from envs_per_genome, t is the "
        "run's mean steps per environment started and the re-evaluations are not in E_k:",
        "",
        "| variant | at the last conquest | at the end | runs |",
        "|---|---|---|---|",
    ]
    for v in VARIANTS:
        r = model["variants"][v]["cost_check"]["ratio"]
        if r is None:
            lines.append(f"| {v} | - | - | 0 |")
            continue
        a, b = r["at_last_conquest"], r["at_end"]
        lines.append(
            f"| {v} | {_f(a['mean'])} [{_f(a['min'])}, {_f(a['max'])}] "
            f"| {_f(b['mean'])} [{_f(b['min'])}, {_f(b['max'])}] | {b['runs']} |"
        )
    return lines


def cost_model_lines(model: dict[str, Any]) -> list[str]:
    """The "Cost model" section of report.md."""
    lines = [
        "## Cost model: environments per genome, the cost to conquer k",
        "",
        "C(K) = sum_k E_k m_k t_k: E_k evaluations at training-set size k, m_k environments "
        "each starts (between stopping cuts it), t_k steps per environment started (within "
        "stopping cuts it). One run per seed; every variant from the exact counterfactuals "
        f"of the same runs. All of it is in {COST_MODEL_FILE}.",
    ]
    for label, task in model["tasks"].items():
        lines += ["", f"### {label}", ""]
        if not task["runs"]:
            lines.append("no run records environments per genome")
            continue
        lines.append(f"{counted(task['runs'], 'run')}; rows from {', '.join(task['sources'])}")
        if task["left_out"]:
            lines.append(f"left out (no environments per genome): {', '.join(task['left_out'])}")
        sloped = task["variants"][SLOPE_VARIANT]["runs"] > 0
        if sloped:
            lines += ["", *_slope_lines(task)]
        else:
            lines += [
                "",
                f"no slope of m_k: no run evaluated {MIN_CHILDREN} genomes at each of "
                f"{MIN_SIZES} sizes",
            ]
        lines += ["", *_per_k_lines(task), "", *_km_lines(task)]
        if task["kaplan_meier"]["ws0bs0"]:
            lines += ["", *_check_lines(task)]
        if sloped:
            lines += ["", f"![Cost model: {label}](cost-model-{task['slug']}.png)"]
    return lines


# ------------------------------------------------------------------------ figure
def draw_cost_model(label: str, task: dict[str, Any]) -> Any:
    """Left: m_k (ws1bs1) against k, each run's counted sizes (thin lines) and all runs'
    genomes pooled (points, sized by them), with the line through every counted point.
    Right: the per-run slopes, their mean and its interval."""
    from evo_iupg.master.report import REFERENCE, _new_figure

    v = SLOPE_VARIANT
    fig = _new_figure(4.5)
    left, right = fig.subplots(1, 2, width_ratios=(3, 1))
    for run in task["per_run"].values():
        pts = [(k, m) for k, m, g in zip(run["k"], run["m"][v], run["genomes"], strict=True)
               if g >= MIN_CHILDREN and m is not None]  # fmt: skip
        if pts:
            left.plot(*zip(*pts, strict=True), "-", lw=0.7, alpha=0.4, color="tab:blue")
    rows = [r for r in task["per_k"] if r["m"][v]["pooled"] is not None]
    ks = np.array([r["k"] for r in rows], dtype=float)
    weights = np.array([r["genomes_pooled"] for r in rows], dtype=float)
    if ks.size:
        left.plot(ks, ks, **REFERENCE, label="without between stopping")
        left.scatter(ks, [r["m"][v]["pooled"] for r in rows], s=12 + 200 * weights / weights.max(),
                     color="black", zorder=3, label="all runs, weighted by genomes")  # fmt: skip
    line = task["variants"][v]["pooled_line"]
    if line and ks.size:
        x = np.linspace(ks.min(), ks.max(), 50)
        left.plot(x, line["intercept"] + line["slope"] * x, "k:",
                  label=f"{line['intercept']:.2f} + {line['slope']:.2f} k")  # fmt: skip
    left.set(xlabel="training-set size k", ylabel=f"environments started per genome ({v})")
    left.grid(alpha=0.3)
    left.legend(loc="upper left", fontsize="small")
    slopes = list(task["variants"][v]["slopes"].values())
    jitter = np.linspace(-0.15, 0.15, len(slopes)) if slopes else []
    right.plot(jitter, slopes, "o", mfc="none", color="tab:blue")
    d = task["variants"][v]
    if d["slope_mean"] is not None:
        lo, hi = d["slope_ci"]
        if lo is not None and hi is not None:
            mean = d["slope_mean"]
            right.errorbar([0.3], [mean], yerr=[[mean - lo], [hi - mean]], fmt="ks", capsize=4)
        else:
            right.plot([0.3], [d["slope_mean"]], "ks")
    right.set(xlim=(-0.5, 0.6), xticks=[], ylabel="slope of m_k per run")
    right.grid(alpha=0.3)
    fig.suptitle(
        f"{label}: Fig. 6 over all runs weighted by genomes, and per-run slopes "
        f"({counted(d['runs'], 'run')}, mean and 95 % t interval)",
        fontsize="medium",
    )
    return fig


def write_cost_model(model: dict[str, Any], out_dir: Path) -> list[Path]:
    """cost_model.json and the figure of every task with slopes; the paths written."""
    from evo_iupg.master.report import _save

    out_dir = Path(out_dir)
    path = out_dir / COST_MODEL_FILE
    atomic_write_json(path, model)
    written = [path]
    for label, task in model["tasks"].items():
        if task["runs"] and task["variants"][SLOPE_VARIANT]["runs"]:
            written += _save(draw_cost_model(label, task), out_dir, f"cost-model-{task['slug']}")
    return written
