"""Per-epoch rows of a Pareto-GA shaping run, from its events: what the cost model needs of
every training-set size k, one column per quantity and one entry per epoch (``cost.json``'s
``epochs``, beside ``envs_per_genome``).

Per epoch (the run's training set had k environments):

- ``evaluations``: the evaluations counted at size k (init, child and re-evaluations: they
  sum to the run's ``evaluations``); ``genomes`` the init and child ones among them (the ones
  stopping can cut, Fig. 6's), ``children`` the child ones;
- ``steps_simulated``: the steps simulated by the results taken while the set had size k,
  the discarded ones (stale epoch, void stops, duplicates) too: they sum to the run's
  ``steps_simulated``;
- ``envs_by_variant`` and ``steps_by_variant``: the environments the genome evaluations
  started and the steps they simulated, as every variant would have (exact, from each
  evaluation's ``first_dominated``). A re-evaluation runs its one new environment in full in
  every variant (it is never stoppable), so with ``evaluations - genomes`` re-evaluations of
  ``steps_per_env`` steps each and the results of an earlier epoch taken while the set had
  size k (``stale_envs_by_variant``, ``stale_steps_by_variant``: distributed runs only;
  accounted, not evaluations) these sum to the run's ``envs_by_variant`` and
  ``steps_by_variant``;
- ``front_size``, ``front_best``, ``front_min``, ``front_mean``: the first front when the
  epoch ended (its conquest, or the run's end), replayed from the events: per objective the
  best member's value, the least and the mean, over the training set of that epoch;
- ``dominated_in_first``: of the genome evaluations, those whose bound was first dominated in
  the first environment they ran (with recency the newest): ``genomes`` minus it is the cost
  model's ``q`` count (docs/results.md);
- ``child_value``: per objective, the mean value of the environments the children of the
  epoch simulated to their end (a stopped child's finished ones too): ``Hmax`` minus it is
  the deficit ``d`` of the cost model's theory (docs/results.md).

None when the events lack what the rows need (training-set sizes, environments, where each
bound was dominated)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from evo_iupg.common.core.accounting import VARIANTS, envs_by_variant, variant_steps
from evo_iupg.common.core.dominance import STRICT, Front
from evo_iupg.common.core.errors import BadInput

Event = dict[str, Any]

COUNT_KEYS = ("k", "evaluations", "genomes", "children", "steps_simulated", "front_size")
VARIANT_KEYS = (
    "envs_by_variant",
    "steps_by_variant",
    "stale_envs_by_variant",
    "stale_steps_by_variant",
)
LEVEL_KEYS = ("front_best", "front_min", "front_mean")
#: rows added since the first cost files with epochs: checked where present; a file without
#: them is rebuilt from its events where they are kept (costs.load_run_costs)
LATER_KEYS = ("dominated_in_first", "child_value")
GENOME_KINDS = ("init", "child")


@dataclass
class _Epoch:
    evaluations: int = 0
    genomes: int = 0
    children: int = 0
    dominated_in_first: int = 0
    steps_simulated: int = 0
    envs: dict[str, int] = field(default_factory=lambda: dict.fromkeys(VARIANTS, 0))
    steps: dict[str, int] = field(default_factory=lambda: dict.fromkeys(VARIANTS, 0))
    stale_envs: dict[str, int] = field(default_factory=lambda: dict.fromkeys(VARIANTS, 0))
    stale_steps: dict[str, int] = field(default_factory=lambda: dict.fromkeys(VARIANTS, 0))
    front: np.ndarray | None = None  # members x objectives when the epoch ended
    child_sums: np.ndarray | None = None  # per objective, summed over children's finished envs
    child_envs: int = 0


class FrontReplay:
    """The first front, replayed from the events that change it: a full evaluation that joined
    (evicting what it dominates, by the run's rule), a front shrink, a re-evaluated member
    discarded, and the rebuilt front of each shaping step (its members by genome id, their
    slots from their evaluations)."""

    def __init__(self, rule: str = STRICT) -> None:
        self.front = Front(rule)
        self.slot_of: dict[int, int] = {}  # genome id -> slot, from its evaluations

    def take(self, e: Event) -> None:
        kind = e.get("type")
        if kind == "evaluation":
            self.slot_of[int(e["genome_id"])] = int(e["slot"])
            if e.get("joined_front"):
                self.front.insert(int(e["slot"]), np.asarray(e["fitness"], dtype=float))
        elif kind == "front_shrink" or (kind == "discarded_genome" and e.get("kind") == "reeval"):
            self.front.remove(int(e["slot"]))
        elif kind == "front_rebuilt":
            members = [(self.slot_of[int(m["genome_id"])], m["fitness"]) for m in e["members"]]
            self.front.rebuild(members)

    def matrix(self) -> np.ndarray:
        return np.array(self.front.matrix(), dtype=float)


def _has_what_rows_need(evals: list[Event]) -> bool:
    need = ("training_set_size", "first_dominated", "genome_id", "slot")
    return bool(evals) and all(
        all(k in e for k in need) and isinstance(e.get("envs"), list) for e in evals
    )


def _add_variants(
    envs: dict[str, int], steps: dict[str, int], e: Event, steps_per_env: int
) -> None:
    """Add what every variant would have started and simulated for ``e``'s job."""
    fd = e["first_dominated"]
    where = None if fd is None else (int(fd[0]), int(fd[1]))
    n = len(e["envs"])
    for v, count in envs_by_variant(n, where).items():
        envs[v] += count
    for v, count in variant_steps(n, steps_per_env, where).items():
        steps[v] += count


def _add_evaluation(row: _Epoch, e: Event, steps_per_env: int) -> None:
    row.evaluations += 1
    if e.get("kind") in GENOME_KINDS:
        row.genomes += 1
        row.children += e.get("kind") == "child"
        row.dominated_in_first += e["first_dominated"] is not None and e["first_dominated"][0] == 0
        _add_variants(row.envs, row.steps, e, steps_per_env)
    values = e.get("values")
    if e.get("kind") == "child" and isinstance(values, dict) and values:
        finished = np.asarray(list(values.values()), dtype=float)
        total = finished.sum(axis=0)
        row.child_sums = total if row.child_sums is None else row.child_sums + total
        row.child_envs += finished.shape[0]


def _level(front: np.ndarray | None, reduce: Any) -> list[float] | None:
    if front is None or front.size == 0:
        return None
    return [float(x) for x in reduce(front, axis=0)]


def epoch_rows(
    events: list[Event], steps_per_env: int, rule: str = STRICT
) -> dict[str, Any] | None:
    """The per-epoch rows of a Pareto-GA run's events (see the module's docstring), or None
    when the events lack what they need."""
    evals = [e for e in events if e.get("type") == "evaluation"]
    if not _has_what_rows_need(evals) or steps_per_env < 1:
        return None
    rows: dict[int, _Epoch] = {}
    replay = FrontReplay(rule)
    k, counted = 1, 0  # the current size; the steps simulated counted into rows so far
    for e in events:
        kind = e.get("type")
        if kind == "new_environment":
            k = int(e["k"])
        elif kind == "evaluation":
            k = int(e["training_set_size"])
            row = rows.setdefault(k, _Epoch())
            _add_evaluation(row, e, steps_per_env)
            # the run's running count: this result's steps and any discarded since the last
            now = int(e.get("steps_simulated", counted))
            row.steps_simulated += now - counted
            counted = now
        elif kind in ("dropped_result", "void_stop") and "steps_simulated" in e:
            row = rows.setdefault(k, _Epoch())
            row.steps_simulated += int(e["steps_simulated"])
            counted += int(e["steps_simulated"])
            if "first_dominated" in e and isinstance(e.get("envs"), list):  # a stale result
                _add_variants(row.stale_envs, row.stale_steps, e, steps_per_env)
        replay.take(e)
        if kind == "shaping":
            rows.setdefault(int(e["k"]), _Epoch()).front = replay.matrix()
    last = rows.setdefault(k, _Epoch())
    if last.front is None:  # the epoch the run ended in
        last.front = replay.matrix()
    return _columns(rows)


def _columns(rows: dict[int, _Epoch]) -> dict[str, Any]:
    sizes = sorted(rows)
    fronts = [rows[n].front for n in sizes]
    return {
        "k": sizes,
        "evaluations": [rows[n].evaluations for n in sizes],
        "genomes": [rows[n].genomes for n in sizes],
        "children": [rows[n].children for n in sizes],
        "dominated_in_first": [rows[n].dominated_in_first for n in sizes],
        "steps_simulated": [rows[n].steps_simulated for n in sizes],
        "envs_by_variant": {v: [rows[n].envs[v] for n in sizes] for v in VARIANTS},
        "steps_by_variant": {v: [rows[n].steps[v] for n in sizes] for v in VARIANTS},
        "stale_envs_by_variant": {v: [rows[n].stale_envs[v] for n in sizes] for v in VARIANTS},
        "stale_steps_by_variant": {v: [rows[n].stale_steps[v] for n in sizes] for v in VARIANTS},
        "front_size": [0 if f is None else int(f.shape[0]) for f in fronts],
        "front_best": [_level(f, np.max) for f in fronts],
        "front_min": [_level(f, np.min) for f in fronts],
        "front_mean": [_level(f, np.mean) for f in fronts],
        "child_value": [
            None
            if rows[n].child_sums is None
            else [float(x) for x in rows[n].child_sums / rows[n].child_envs]
            for n in sizes
        ],
    }


def _numbers(series: Any, n: int) -> bool:
    return (
        isinstance(series, list)
        and len(series) == n
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in series)
    )


def _levels(series: Any, n: int) -> bool:
    if not isinstance(series, list) or len(series) != n:
        return False
    given = [row for row in series if row is not None]
    width = len(given[0]) if given else 0
    return all(_numbers(row, width) for row in given)


def checked_epochs(epochs: Any, where: str) -> Any:
    """``epochs`` (None, or the rows of :func:`epoch_rows`) if usable, else BadInput naming
    ``where`` and the problem."""
    if epochs is None:
        return None
    if not isinstance(epochs, dict) or not isinstance(epochs.get("k"), list):
        raise BadInput(f"{where}: epochs is not an object of lists")
    n = len(epochs["k"])
    if not all(_numbers(epochs.get(key), n) for key in COUNT_KEYS):
        raise BadInput(f"{where}: epochs' counts are not {n} numbers each")
    if epochs["k"] != sorted(set(epochs["k"])):
        raise BadInput(f"{where}: epochs' k is not increasing")
    for key in VARIANT_KEYS:
        by_variant = epochs.get(key)
        if not isinstance(by_variant, dict) or not all(
            _numbers(by_variant.get(v), n) for v in VARIANTS
        ):
            raise BadInput(f"{where}: epochs' {key} lacks {n} numbers for a variant")
    if not all(_levels(epochs.get(key), n) for key in LEVEL_KEYS):
        raise BadInput(f"{where}: epochs' front levels are not {n} rows of numbers or null")
    if "dominated_in_first" in epochs and not _numbers(epochs["dominated_in_first"], n):
        raise BadInput(f"{where}: epochs' dominated_in_first is not {n} numbers")
    if "child_value" in epochs and not _levels(epochs["child_value"], n):
        raise BadInput(f"{where}: epochs' child_value is not {n} rows of numbers or null")
    return epochs
