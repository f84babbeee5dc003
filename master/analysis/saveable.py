"""Saved against saveable, over runs: for each Pareto-GA run without stopping, what safe
stopping (ws1bs1) would have saved in every environment order, against hindsight (the best
order known only afterwards) and the floor (no order gets below it), and what the unsafe
pruners replayed on its traces save and whom they convict; then the same pooled over the runs.

Every figure is an exact counterfactual of one run's log: a run without stopping simulates
everything, so the steps each rule would have simulated are counted, not estimated. The
pooled saving is of the summed steps (a run's weight is its length); the ratios are given as
their range over runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import astuple, dataclass

from evo_iupg.common.core.counterfactual import FLOOR, HINDSIGHT
from evo_iupg.common.core.ordering import ORDER_NAMES
from evo_iupg.master.analysis.formatting import counted, sci
from evo_iupg.master.analysis.sources import RunCosts
from evo_iupg.master.pruners import SAFE, PrunerOutcome, outcomes_from_json

#: the pruners' rows besides the safe rule's, in the order run_pruner_table gives them
UNSAFE = ("median", "halving")


@dataclass(frozen=True)
class Saveable:
    """One run's figures: steps without stopping (ws0bs0), ws1bs1's steps per order, the
    run's own order, and its pruner table (empty when its traces held no child)."""

    name: str
    seed: object
    conquered: int
    full: int
    by_order: dict[str, int]
    order: str
    pruners: tuple[PrunerOutcome, ...]
    #: per training-set size n (the steps between conquering n - 1 environments and n, or
    #: the run's end): (n, steps without stopping, ws1bs1's steps per order); empty for a
    #: table written before the orders were kept per conquest
    stages: tuple[tuple[int, int, dict[str, int]], ...] = ()

    def saved(self, name: str) -> float:
        return 1.0 - self.by_order[name] / self.full

    def efficiency(self, bound: str) -> float:
        """The run's order's steps over hindsight's or the floor's (1: nothing left)."""
        return self.by_order[self.order] / self.by_order[bound]


def saveable_runs(runs: Sequence[RunCosts]) -> list[Saveable]:
    """The runs whose cost tables hold every order's steps (runs without stopping)."""
    out = []
    for r in runs:
        t = r.table
        by_order = t.get("steps_by_order")
        full = (t.get("steps_by_variant") or {}).get("ws0bs0")
        order = str(t["config"].get("order", ORDER_NAMES[0]))
        if not by_order or not full or not {order, HINDSIGHT, FLOOR} <= set(by_order):
            continue
        pruners = outcomes_from_json(t["pruners"]) if t.get("pruners") else []
        out.append(
            Saveable(
                r.name,
                t["seed"],
                len(t["conquered"]["k"]),
                int(full),
                {k: int(v) for k, v in by_order.items()},
                order,
                tuple(pruners),
                stages(t["conquered"], int(full), by_order),
            )
        )
    return out


def stages(
    conquered: dict, full: int, by_order: dict[str, int]
) -> tuple[tuple[int, int, dict[str, int]], ...]:
    """What each training-set size cost, from the cumulative steps at every conquest and
    the run's totals (the last size is the one the run ended at, unless it conquered all)."""
    at = conquered.get("steps_by_order")
    if not at or set(at) != set(by_order):
        return ()
    cumulative_full = [*conquered["steps"]["ws0bs0"], full]
    cumulative = {o: [*at[o], by_order[o]] for o in by_order}
    out = []
    before_full, before = 0, dict.fromkeys(by_order, 0)
    for i, total in enumerate(cumulative_full):
        spent = total - before_full
        if spent > 0:
            out.append((i + 1, spent, {o: cumulative[o][i] - before[o] for o in by_order}))
        before_full, before = total, {o: cumulative[o][i] for o in by_order}
    return tuple(out)


def _pct(x: float) -> str:
    return f"{100.0 * x:.1f} %"


def _span(values: Sequence[float]) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.3f}" if f"{lo:.3f}" == f"{hi:.3f}" else f"{lo:.3f}-{hi:.3f}"


def pooled_pruners(runs: Sequence[Saveable]) -> list[PrunerOutcome]:
    """Each rule's outcome summed over the runs that have a pruner table."""
    by_name: dict[str, list[PrunerOutcome]] = {}
    for run in runs:
        for p in run.pruners:
            by_name.setdefault(p.name, []).append(p)
    return [
        PrunerOutcome(name, *map(sum, zip(*(astuple(p)[1:] for p in rows), strict=True)))
        for name, rows in by_name.items()
    ]


def _rule_cell(p: PrunerOutcome | None) -> str:
    return "-" if p is None else f"{_pct(p.saved)} / {p.innocents_convicted}"


def saveable_lines(runs: Sequence[RunCosts]) -> list[str]:
    """The saved-against-saveable table of the runs without stopping among ``runs`` (none:
    no lines)."""
    rows = saveable_runs(runs)
    if not rows:
        return []
    orders = [o for o in ORDER_NAMES if all(o in r.by_order for r in rows)]
    head = [*orders, HINDSIGHT, FLOOR]
    lines = [
        f"Saved against saveable ({counted(len(rows), 'run')} without stopping; exact "
        "counterfactuals of each run's log): the steps safe stopping (ws1bs1) saves against "
        "no stopping under each environment order, hindsight and the floor; its own order's "
        "steps over hindsight's and the floor's (1: nothing left to save); and over the child "
        "evaluations, each rule's saving / innocents convicted (children it stops that in fact "
        "joined the front):",
        "",
        "| run | seed | conquered | steps without stopping | "
        + " | ".join(f"saved, {o}" for o in head)
        + " | order / hindsight | order / floor | children | safe | "
        + " | ".join(f"{u} pruner" for u in UNSAFE)
        + " |",
        "|---|---|---|---|" + "---|" * len(head) + "---|---|---|---|" + "---|" * len(UNSAFE),
    ]
    for r in rows:
        by_rule = {p.name: p for p in r.pruners}
        safe = by_rule.get(SAFE)
        cells = [
            r.name,
            str(r.seed),
            str(r.conquered),
            sci(r.full),
            *(_pct(r.saved(o)) for o in head),
            f"{r.efficiency(HINDSIGHT):.3f}",
            f"{r.efficiency(FLOOR):.3f}",
            str(safe.children) if safe else "-",
            _rule_cell(safe),
            *(_rule_cell(by_rule.get(u)) for u in UNSAFE),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    if len(rows) > 1:
        lines += _pooled_lines(rows, head)
    return lines + stage_lines(rows, head)


def _pooled_lines(rows: Sequence[Saveable], head: Sequence[str]) -> list[str]:
    full = sum(r.full for r in rows)
    pooled = {o: 1.0 - sum(r.by_order[o] for r in rows) / full for o in head}
    rules = {p.name: p for p in pooled_pruners(rows)}
    safe_pooled = rules.get(SAFE)
    row = (
        "| **pooled** | | | "
        + sci(full)
        + " | "
        + " | ".join(_pct(pooled[o]) for o in head)
        + f" | {_span([r.efficiency(HINDSIGHT) for r in rows])} "
        + f"| {_span([r.efficiency(FLOOR) for r in rows])} | "
        + (str(safe_pooled.children) if safe_pooled else "-")
        + f" | {_rule_cell(safe_pooled)} | "
        + " | ".join(_rule_cell(rules.get(u)) for u in UNSAFE)
        + " |"
    )
    return [
        row,
        "",
        "pooled: savings of the steps summed over the runs; the ratios' range over the runs",
    ]


def stage_lines(rows: Sequence[Saveable], head: Sequence[str]) -> list[str]:
    """The same savings per training-set size, pooled over the runs that spent steps at it."""
    by_size: dict[int, list[tuple[int, dict[str, int]]]] = {}
    for r in rows:
        for size, spent, steps in r.stages:
            by_size.setdefault(size, []).append((spent, steps))
    if not by_size:
        return []
    order = rows[0].order if all(r.order == rows[0].order for r in rows) else None
    lines = [
        "",
        "By training-set size n (the steps from conquering n - 1 environments to conquering n, "
        "or to the run's end), pooled over the runs that spent steps at n:",
        "",
        "| n | runs | steps without stopping | "
        + " | ".join(f"saved, {o}" for o in head)
        + (f" | {order} / hindsight | {order} / floor |" if order else " |"),
        "|---|---|---|" + "---|" * len(head) + ("---|---|" if order else ""),
    ]
    for size in sorted(by_size):
        spent = sum(s for s, _ in by_size[size])
        steps = {o: sum(st[o] for _, st in by_size[size]) for o in head}
        cells = [str(size), str(len(by_size[size])), sci(spent)]
        cells += [_pct(1.0 - steps[o] / spent) for o in head]
        if order:
            cells += [f"{steps[order] / steps[b]:.3f}" for b in (HINDSIGHT, FLOOR)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines
