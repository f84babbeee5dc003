"""Capped objectives (``--set cap=threshold``): each environment's value is min(v, theta), the
bound starts at min(Hmax, theta), and stopping against it is still safe and exact.

The traces mix magnitudes as in test_guard.py (objective 0 around 1e9, objective 1 around
1e-3), with caps inside the range the steps reach, so the cap is hit by some environments and
not by others."""

from __future__ import annotations

import itertools
import json
import math
from fractions import Fraction

import numpy as np
import pytest
from evo_iupg.common.core.bound import bound, env_value, fitness, fitness_ceiling
from evo_iupg.common.core.dominance import RULES, STRICT, dominates
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.evaluator import evaluate
from evo_iupg.common.core.jobs import Stopping
from evo_iupg.common.core.ordering import ORDER_NAMES
from evo_iupg.common.core.task_check import check_task
from evo_iupg.master.run import resolve_spec, run_serial
from harness import in_processes
from hypothesis import given, settings
from hypothesis import strategies as st
from synthetic import SyntheticTask, TraceTask
from test_guard import HMAX, STEPS, job, traces  # the guard tests' mixed-magnitude traces

CAPS = [1e9 - 5e3, 5e-4]  # inside the range the steps reach: hit by some environments only


def capped_fitness(task: TraceTask) -> np.ndarray:
    full = evaluate(task, job(task, np.zeros((0, 2))), 0, Stopping.parse("none"))
    return fitness([full.values[e] for e in task.environments])


def canonical_bounds(data: list, caps: list[float] | None) -> list[np.ndarray]:
    """The correctly rounded (capped) bound before the first step and after every step."""
    n = len(data)
    sums = [[0.0, 0.0] for _ in range(n)]
    done = [0] * n
    out = [bound(sums, done, STEPS, HMAX, caps)]
    for i in range(n):
        for h in data[i]:
            for k in range(2):
                sums[i][k] += h[k]
            done[i] += 1
            out.append(bound(sums, done, STEPS, HMAX, caps))
    return out


@given(data=traces)
@settings(max_examples=150, deadline=None)
def test_the_capped_bound_starts_at_the_cap_falls_stays_above_the_capped_fitness_ends_there(
    data,
):
    trajectory = canonical_bounds(data, CAPS)
    assert list(trajectory[0]) == [min(h, c) for h, c in zip(HMAX, CAPS, strict=True)]
    sums = [[math.fsum([]) + 0.0] * 2 for _ in data]
    for i, env in enumerate(data):
        for h in env:
            for k in range(2):
                sums[i][k] += h[k]
    final = fitness(
        [[env_value(s, STEPS, c) for s, c in zip(row, CAPS, strict=True)] for row in sums]
    )
    assert np.array_equal(trajectory[-1], final)  # bit for bit
    for before, after in itertools.pairwise(trajectory):
        slack = 1e-12 * (1.0 + np.abs(before))  # the float partial sums may round up an ulp
        assert np.all(after <= before + slack)
        assert np.all(after >= final - slack)
    assert np.all(final <= np.array(CAPS))  # no capped fitness exceeds its cap


def exact_capped_bound(data: list, step: int) -> list[Fraction]:
    """The capped bound after ``step`` steps (newest environment first, as ``job`` orders
    them) in rational arithmetic on the float contributions."""
    order = list(reversed(range(len(data))))
    total = [Fraction(0)] * 2
    for i, env in enumerate(order):
        simulated = max(0, min(STEPS, step - i * STEPS))
        for k in range(2):
            s = sum((Fraction(h[k]) for h in data[env][:simulated]), Fraction(0))
            term = (s + (STEPS - simulated) * Fraction(HMAX[k])) / STEPS
            total[k] += min(term, Fraction(CAPS[k]))
    return [x / len(data) for x in total]


def recency_bounds(data: list) -> list[np.ndarray]:
    """The canonical capped bound after every step in the evaluator's order."""
    return canonical_bounds(list(reversed(data)), CAPS)[1:]


@pytest.mark.parametrize("rule", RULES)
@given(data=traces, pick=st.integers(0, 10_000), nudge=st.integers(-2, 2))
@settings(max_examples=120, deadline=None)
def test_the_capped_hot_loop_never_stops_where_the_exact_capped_bound_would_not(
    rule, data, pick, nudge
):
    task = TraceTask(data, HMAX, CAPS)
    bounds = recency_bounds(data)
    bar = bounds[pick % len(bounds)].copy()
    for _ in range(abs(nudge)):  # within a few ulps of the bound: the hardest case for a guard
        bar = np.nextafter(bar, np.inf if nudge > 0 else -np.inf)
    res = evaluate(task, job(task, bar[None, :], rule), 0, Stopping.parse("both"))
    if res.first_dominated is None:
        return
    position, step = res.first_dominated
    ceiling = [Fraction(c) for c in fitness_ceiling(HMAX, STEPS, CAPS)]
    exact = [
        min(x, c)
        for x, c in zip(exact_capped_bound(data, position * STEPS + step), ceiling, strict=True)
    ]
    if rule == STRICT:
        assert all(Fraction(b) > x for b, x in zip(bar, exact, strict=True))
    else:
        assert all(Fraction(b) >= x for b, x in zip(bar, exact, strict=True))
        assert any(Fraction(b) > x for b, x in zip(bar, exact, strict=True))
    assert dominates(bar, capped_fitness(task), rule)  # and the stop was safe


@pytest.mark.parametrize("rule", RULES)
@given(data=traces)
@settings(max_examples=80, deadline=None)
def test_a_bar_equal_to_the_capped_fitness_never_stops_the_candidate(rule, data):
    task = TraceTask(data, HMAX, CAPS)
    f = capped_fitness(task)
    res = evaluate(task, job(task, f[None, :], rule), 0, Stopping.parse("both"))
    assert res.first_dominated is None and res.stopped is None


@given(data=traces)
@settings(max_examples=60, deadline=None)
def test_the_capped_hot_loop_stops_where_the_canonical_capped_bound_is_clearly_dominated(data):
    task = TraceTask(data, HMAX, CAPS)
    for j, u in enumerate(recency_bounds(data), start=1):
        above = u + 1e-9 * np.array(HMAX)
        res = evaluate(task, job(task, above[None, :]), 0, Stopping.parse("none"))
        assert res.first_dominated is not None
        position, step = res.first_dominated
        assert position * STEPS + step <= j


def test_an_objective_without_a_cap_is_computed_bit_for_bit_as_without_capping():
    rng = np.random.default_rng(5)
    data = np.stack([1e9 - rng.random((3, STEPS)) * 1e4, rng.uniform(-1e-3, 1e-3, (3, STEPS))], 2)
    data = data.tolist()
    plain = evaluate(TraceTask(data, HMAX), job(TraceTask(data, HMAX), np.zeros((0, 2))), 0,
                     Stopping.parse("none"))  # fmt: skip
    task = TraceTask(data, HMAX, [math.inf, math.inf])
    capped = evaluate(task, job(task, np.zeros((0, 2))), 0, Stopping.parse("none"))
    assert capped.values == plain.values


def shaped_traces(k: int, t: int, old: float, new: float) -> list:
    """k environments of two objectives, ``old`` per step in the k - 1 older ones and ``new``
    in the newest (the last, which recency evaluates first)."""
    return [[[old, old]] * t for _ in range(k - 1)] + [[[new, new]] * t]


@pytest.mark.parametrize("k", [2, 4, 8, 12])
def test_with_the_cap_a_child_short_on_the_newest_environment_stops_in_it_whatever_k(k):
    """The theory of docs/results.md in one case: a front member has conquered the k - 1 old
    environments (at or above theta = 0.5) and scores 0.4 on the new one; a child scores 0.55
    on the old ones and 0.3 on the new. Capped, the child is dominated inside the first
    environment it runs for every k; uncapped (unknown environments at Hmax = 1) only after
    about (0.4 k + 0.05) / 0.45 environments: a share of k."""
    t, theta = 20, 0.5
    member = shaped_traces(k, t, 0.6, 0.4)
    child = shaped_traces(k, t, 0.55, 0.3)
    for caps in ([theta, theta], None):
        bar = capped_fitness(TraceTask(member, [1.0, 1.0], caps))
        task = TraceTask(child, [1.0, 1.0], caps)
        res = evaluate(task, job(task, bar[None, :]), 0, Stopping.parse("both"))
        assert res.first_dominated is not None
        position = res.first_dominated[0]
        if caps is not None:
            assert position == 0
        else:
            assert position + 1 >= math.floor((0.4 * k + 0.05) / 0.45)
            assert position + 1 >= 0.85 * k


def test_the_cap_key_is_checked_and_tasks_that_couple_environments_leave_those_uncapped():
    with pytest.raises(BadInput, match="'cap'"):
        resolve_spec("quadruped", "tiny", "both", None, {"cap": "thresholds"}, 1)
    from evo_iupg.master.run import build

    spec = resolve_spec("arm", "tiny", "both", None, {"cap": "threshold", "objectives": "111"}, 1)
    task, _ = build(spec)
    g, _a, lift = task.thresholds()
    assert task.caps == (g, math.inf, lift)  # A couples the environments: never capped
    task.close()


class LeakyTask(SyntheticTask):
    """Says it couples nothing, but objective 1 depends on which environments ran before."""

    def episode_in(self, genome, env_id, rng, training_set, done):
        shift = 0.1 * len([e for e in done if e != env_id])
        steps = self.episode(genome, env_id, rng)
        while True:
            try:
                h = next(steps)
            except StopIteration as end:
                return end.value  # its trace: what tells the next environment this one ran
            yield (h[0], max(0.0, h[1] - shift))

    def replay_contributions(self, env_id, steps, extra, training_set, done):
        return steps


def test_check_names_an_objective_that_depends_on_other_environments_but_is_not_declared():
    config = {k: f.default for k, f in SyntheticTask.config_fields().items()}
    assert check_task(SyntheticTask(dict(config))) == []
    problems = check_task(LeakyTask({**config, "cap": "threshold"}))
    assert any("objective 1" in p and "coupled_objectives" in p for p in problems), problems


def run(tmp_path, task, sets, stopping, name, seed):
    spec = resolve_spec(task, "tiny", stopping, None, {**sets, "cap": "threshold"}, seed)
    run_serial(spec, tmp_path / name, show_progress=False)
    return json.loads((tmp_path / name / "summary.json").read_text())


TARGETS = {"env_id": "evo_iupg/TargetsFar-v0", "policy": "linear", "thresholds": "0.6"}
PAIRS = [
    ("quadruped", {}, 3),
    ("quadruped", {"dominance": "pareto"}, 3),
    ("arm", {"objectives": "010", "dominance": "pareto", "budget.evaluations": 20}, 1),
    ("arm", {"objectives": "111", "dominance": "pareto", "budget.evaluations": 20}, 1),
    ("gym", TARGETS, 1),
]


@pytest.mark.parametrize(
    ("task", "sets", "seed"),
    PAIRS,
    ids=["quadruped", "quadruped-pareto", "arm010", "arm111", "gym"],
)
def test_the_capped_exactness_pair_same_history_and_the_counterfactual_cost_exact(
    tmp_path, task, sets, seed
):
    full, cut = in_processes(
        run,
        (tmp_path, task, sets, "none", "none", seed),
        (tmp_path, task, sets, "both", "both", seed),
    )
    assert cut["front_history_sha256"] == full["front_history_sha256"]
    assert cut["evaluations"] == full["evaluations"]
    assert (
        cut["steps_simulated"]
        == full["steps_by_variant"]["ws1bs1"]
        == full["steps_by_order"]["recency"]
    )
    if task != "arm" or sets["objectives"] != "010":  # 010's one objective, A, is never capped
        assert cut["steps_simulated"] < full["steps_simulated"]  # not vacuous: it stopped some


def test_every_order_of_a_capped_run_costs_what_the_full_capped_run_counted_for_it(tmp_path):
    orders = ("insertion", "parent", "population")
    full, *cuts = in_processes(
        run,
        (tmp_path, "quadruped", {}, "none", "none", 3),
        *((tmp_path, "quadruped", {"order": o}, "both", o, 3) for o in orders),
    )
    by_order = full["steps_by_order"]
    for order, cut in zip(orders, cuts, strict=True):
        assert cut["front_history_sha256"] == full["front_history_sha256"], order
        assert cut["steps_simulated"] == by_order[order], order
    assert by_order["floor"] <= by_order["hindsight"] <= min(by_order[o] for o in ORDER_NAMES)


def test_a_distributed_capped_run_caps_every_value_its_workers_return_and_stops_some(tmp_path):
    """Workers build the task from the run's config, so they cap as the master does: no
    logged per-environment value exceeds its threshold, and stopping acted."""
    from cli_runner import evo

    out = tmp_path / "dist"
    sets = ["--set", "cap=threshold", "--set", "thresholds=0.2,0.15,0.2"]  # small's: some stop
    res = evo("run", "quadruped", "--preset", "tiny", "--seed", "4", "--workers", "2", "--quiet",
              *sets, "--set", "budget.evaluations=120", "--out", str(out), timeout=240)  # fmt: skip
    assert res.returncode == 0, res.stderr
    config = json.loads((out / "config.json").read_text())["config"]
    caps = config["thresholds"]
    values = [
        v
        for line in (out / "events.jsonl").read_text().splitlines()
        if (e := json.loads(line)).get("type") == "evaluation"
        for v in (e.get("values") or {}).values()
    ]
    assert values and all(x <= c for row in values for x, c in zip(row, caps, strict=True))
    assert any(x == c for row in values for x, c in zip(row, caps, strict=True))  # the cap bit
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped_evaluations"] > 0
    assert summary["steps_by_variant"]["ws1bs1"] < summary["steps_by_variant"]["ws0bs0"]
