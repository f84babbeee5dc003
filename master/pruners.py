"""Unsafe pruners replayed on the traces of a run without stopping, beside the safe rule.

A run with ``--stopping none`` logs every child's per-environment values in the order it
visited them. Two common heuristic pruners are replayed on those logs, each deciding from what
it would have known at the time (earlier children only):

- **median**: at the checkpoint after each environment, a child whose running mean is below the
  median of earlier children's running means at the same checkpoint (same training set), in
  every objective, is stopped (as Optuna's median pruner, per environment);
- **halving**: asynchronous successive halving over environments with rate 2: at rungs after
  1, 2, 4, ... environments a child goes on only if its running mean (summed over objectives)
  is in the top half of the earlier children's at that rung (same training set).

For each: the steps it would have saved and the **innocents convicted**, children it would have
stopped that in fact joined the front. The safe rule's line comes from the same log (the exact
ws1bs1 counterfactual); it convicts no innocent by construction, and the count says so.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from evo_iupg.common.core.accounting import variant_steps

#: earlier children a pruner needs at a checkpoint before it acts
MIN_HISTORY = 5
#: the safe rule's row of a pruner table
SAFE = "safe (ws1bs1)"


@dataclass(frozen=True)
class Child:
    """One child evaluation of a full run: values in visiting order."""

    epoch: int
    values: tuple[tuple[float, ...], ...]  # per environment in the order visited
    steps_per_env: int
    joined_front: bool
    safe_steps: int  # what the safe rule (ws1bs1) would have simulated

    @property
    def full_steps(self) -> int:
        return len(self.values) * self.steps_per_env


@dataclass(frozen=True)
class PrunerOutcome:
    name: str
    children: int
    stopped: int
    steps_full: int
    steps_pruned: int
    innocents_convicted: int

    @property
    def saved(self) -> float:
        return 1.0 - self.steps_pruned / self.steps_full if self.steps_full else 0.0


def children_from_events(events: Iterable[dict[str, Any]], steps_per_env: int) -> list[Child]:
    """The child evaluations of a run's events (initial genomes and re-evaluations left out)."""
    out = []
    for e in events:
        if e.get("type") != "evaluation" or e.get("kind") != "child":
            continue
        values = e.get("values") or {}
        envs = e.get("envs") or []
        if len(values) != len(envs) or e.get("stopped_env") is not None:
            continue  # not simulated in full: not a run without stopping
        fd = e.get("first_dominated")
        where = None if fd is None else (int(fd[0]), int(fd[1]))
        safe = variant_steps(len(envs), steps_per_env, where)["ws1bs1"]
        out.append(
            Child(
                epoch=int(e["epoch"]),
                values=tuple(tuple(float(x) for x in values[str(env)]) for env in envs),
                steps_per_env=steps_per_env,
                joined_front=bool(e.get("joined_front")),
                safe_steps=safe,
            )
        )
    return out


def running_means(values: Sequence[Sequence[float]]) -> np.ndarray:
    """Row p: the mean over the first p + 1 environments, per objective."""
    arr = np.asarray(values, dtype=np.float64)
    return np.cumsum(arr, axis=0) / np.arange(1, len(arr) + 1)[:, None]


def median_pruner(children: Sequence[Child]) -> PrunerOutcome:
    history: dict[tuple[int, int], list[np.ndarray]] = defaultdict(list)
    return _replay("median", children, history, _median_stop)


def halving_pruner(children: Sequence[Child]) -> PrunerOutcome:
    history: dict[tuple[int, int], list[np.ndarray]] = defaultdict(list)
    return _replay("halving", children, history, _halving_stop)


def _median_stop(p: int, mean: np.ndarray, earlier: list[np.ndarray]) -> bool:
    if len(earlier) < MIN_HISTORY:
        return False
    median = np.median(np.vstack(earlier), axis=0)
    return bool(np.all(mean < median))


def _halving_stop(p: int, mean: np.ndarray, earlier: list[np.ndarray]) -> bool:
    if (p + 1) & p or len(earlier) < MIN_HISTORY:  # rungs after 1, 2, 4, 8 ... environments
        return False
    scores = np.array([float(np.sum(m)) for m in earlier])
    return float(np.sum(mean)) < float(np.quantile(scores, 0.5))


def _replay(
    name: str,
    children: Sequence[Child],
    history: dict[tuple[int, int], list[np.ndarray]],
    stops: Callable[[int, np.ndarray, list[np.ndarray]], bool],
) -> PrunerOutcome:
    stopped = innocents = pruned = full = 0
    for child in children:
        means = running_means(child.values)
        cut_at = None
        for p in range(len(child.values) - 1):  # no decision after the last environment
            key = (child.epoch, p)
            if cut_at is None and stops(p, means[p], history[key]):
                cut_at = p
            history[key].append(means[p])  # what it would have seen is the truth either way
        full += child.full_steps
        if cut_at is None:
            pruned += child.full_steps
        else:
            stopped += 1
            innocents += child.joined_front
            pruned += (cut_at + 1) * child.steps_per_env
    return PrunerOutcome(name, len(children), stopped, full, pruned, innocents)


def safe_rule(children: Sequence[Child]) -> PrunerOutcome:
    stopped = [c for c in children if c.safe_steps < c.full_steps]
    return PrunerOutcome(
        SAFE,
        len(children),
        len(stopped),
        sum(c.full_steps for c in children),
        sum(c.safe_steps for c in children),
        sum(c.joined_front for c in stopped),
    )


def pruner_table(children: Sequence[Child]) -> list[PrunerOutcome]:
    return [safe_rule(children), median_pruner(children), halving_pruner(children)]


def run_pruner_table(
    events: Iterable[dict[str, Any]], stopping: Any, steps_per_env: int
) -> list[PrunerOutcome] | None:
    """The pruner table of a Pareto-GA run, or None: only a run without stopping simulated its
    children in full, so only its traces say what a pruner would have seen."""
    if stopping != "none" or steps_per_env <= 0:
        return None
    children = children_from_events(events, steps_per_env)
    return pruner_table(children) if children else None


def outcomes_to_json(rows: Sequence[PrunerOutcome]) -> list[dict[str, Any]]:
    return [asdict(r) for r in rows]


def outcomes_from_json(data: Any) -> list[PrunerOutcome]:
    """The rows :func:`outcomes_to_json` wrote; ValueError naming what is wrong."""
    names = [f.name for f in fields(PrunerOutcome)]
    if not isinstance(data, list):
        raise ValueError("not a list of rows")
    rows = []
    for row in data:
        if not isinstance(row, dict) or sorted(row) != sorted(names):
            raise ValueError(f"a row is not an object of {', '.join(names)}")
        counts = [row[n] for n in names[1:]]
        if not isinstance(row["name"], str) or not all(
            isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in counts
        ):
            raise ValueError(f"row {row.get('name')!r}: a count is not a whole number >= 0")
        rows.append(PrunerOutcome(**row))
    return rows


def format_pruner_table(rows: Sequence[PrunerOutcome]) -> list[str]:
    lines = [
        "| rule | children | stopped | steps saved | innocents convicted |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.name} | {r.children} | {r.stopped} | {100 * r.saved:.1f} % "
            f"| {r.innocents_convicted} |"
        )
    return lines
