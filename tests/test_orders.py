"""Environment orders and dominance rules: exact counterfactual costs from one full run, the
exactness pair under every order and rule, and hindsight <= every order, floor <= hindsight."""

from __future__ import annotations

import json

import numpy as np
import pytest
from evo_iupg.common.core.accounting import variant_steps
from evo_iupg.common.core.counterfactual import floor_steps
from evo_iupg.common.core.dominance import RULES
from evo_iupg.common.core.evaluator import evaluate
from evo_iupg.common.core.jobs import Job, Stopping
from evo_iupg.common.core.ordering import (
    ORDER_NAMES,
    parent_order,
    population_order,
    recency_order,
)
from evo_iupg.master.run import resolve_spec, run_serial
from harness import in_processes
from hypothesis import given, settings
from hypothesis import strategies as st
from synthetic import TraceTask

TASKS = [
    ("symreg", {}),
    ("quadruped", {}),
    # its tiny evaluations are the slowest: 20 already grow 4 environments, and every order
    # cuts some steps (2553-2554 of 2560 for seed 1)
    ("arm", {"objectives": "111", "budget.evaluations": 20}),
]
# seeds whose runs stop some under both dominance rules, and cheaply: quadruped 11 conquers
# all 12 environments in 73 evaluations (6060 steps; seed 0 simulates 17070 in its 80)
SEEDS = {"arm": 1, "quadruped": 11}
ALL = (*ORDER_NAMES, "hindsight", "floor")


def run(tmp_path, task, sets, stopping, name, seed=3):
    spec = resolve_spec(task, "tiny", stopping, None, sets, seed)
    run_serial(spec, tmp_path / name, show_progress=False)
    return json.loads((tmp_path / name / "summary.json").read_text())


@pytest.mark.parametrize(("task", "sets"), TASKS, ids=[t for t, _ in TASKS])
def test_each_orders_run_with_stopping_costs_what_the_full_run_counted_for_it(tmp_path, task, sets):
    orders = ("insertion", "parent", "population")
    seed = SEEDS.get(task, 3)
    full, *cuts = in_processes(
        run,
        (tmp_path, task, sets, "none", "none", seed),
        *((tmp_path, task, {**sets, "order": order}, "both", order, seed) for order in orders),
    )
    by_order = full["steps_by_order"]
    assert set(by_order) == set(ALL)
    assert by_order["recency"] == full["steps_by_variant"]["ws1bs1"]
    for order, cut in zip(orders, cuts, strict=True):
        assert cut["front_history_sha256"] == full["front_history_sha256"], order
        assert cut["steps_simulated"] == by_order[order], order
    # not vacuous: in every order stopping cut something
    assert all(by_order[o] < full["steps_simulated"] for o in ORDER_NAMES), by_order
    assert by_order["floor"] <= by_order["hindsight"] <= min(by_order[o] for o in ORDER_NAMES)


@pytest.mark.parametrize(("task", "sets"), TASKS, ids=[t for t, _ in TASKS])
def test_the_exactness_pair_holds_under_pareto_dominance(tmp_path, task, sets):
    sets = {**sets, "dominance": "pareto"}
    seed = SEEDS.get(task, 0)
    full, cut = in_processes(
        run,
        (tmp_path, task, sets, "none", "none", seed),
        (tmp_path, task, sets, "both", "both", seed),
    )
    assert cut["front_history_sha256"] == full["front_history_sha256"]
    assert cut["steps_simulated"] == full["steps_by_variant"]["ws1bs1"] < full["steps_simulated"]


def test_parent_and_population_orders_put_the_weakest_environments_first():
    ts = [0, 1, 2, 3]
    assert parent_order(ts, None) == recency_order(ts) == (3, 2, 1, 0)
    # never seen by the parent first (3), then its worst (1) ... best (0); ties keep recency
    assert parent_order(ts, {0: [0.9, 0.9], 1: [0.1, 0.2], 2: [0.5, 0.5]}) == (3, 1, 2, 0)
    front = [{0: [0.2], 1: [0.8], 2: [0.5], 3: [0.8]}, {0: [0.4], 1: [0.6], 2: [0.5], 3: [0.8]}]
    assert population_order(ts, front) == (0, 2, 1, 3)


@st.composite
def evaluations(draw):
    n_envs = draw(st.integers(2, 4))
    t = draw(st.integers(1, 5))
    level = st.floats(0.0, 1.0)
    traces = [[[draw(level), draw(level)] for _ in range(t)] for _ in range(n_envs)]
    bar = np.array([[draw(level), draw(level)] for _ in range(draw(st.integers(1, 3)))])
    perms = [tuple(draw(st.permutations(range(n_envs)))) for _ in range(3)]
    return traces, bar, perms, draw(st.sampled_from(RULES))


@given(evaluations())
@settings(max_examples=150, deadline=None)
def test_hindsight_is_no_worse_than_any_order_and_the_floor_no_worse_than_hindsight(case):
    traces, bar, perms, rule = case
    task = TraceTask(traces, [1.0, 1.0])
    envs = tuple(range(len(traces)))
    orders = {f"o{i}": p for i, p in enumerate(perms)}
    job = Job(1, 1, None, 0, 0, perms[0], envs, bar=bar, rule=rule, orders=orders)
    res = evaluate(task, job, 0, Stopping.parse("none"))
    costs = res.steps_by_order
    assert costs["hindsight"] <= min(costs[o] for o in orders)
    assert costs["floor"] <= costs["hindsight"]
    # the order the job ran in is accounted exactly: what ws1bs1 costs
    own = variant_steps(len(envs), task.steps_per_env, res.first_dominated)["ws1bs1"]
    assert costs["o0"] == own
    # and every order's count is what a run in that order with stopping simulates
    for name, order in orders.items():
        again = Job(1, 1, None, 0, 0, order, envs, bar=bar, rule=rule)
        assert evaluate(task, again, 0, Stopping.parse("both")).steps_simulated == costs[name]


def test_the_report_prints_orders_efficiency_and_the_pruner_table(tmp_path):
    from evo_iupg.master.report import write_report

    run(tmp_path, "quadruped", {}, "none", "none", SEEDS["quadruped"])
    write_report(tmp_path / "none", tmp_path / "r")
    text = (tmp_path / "r" / "summary.txt").read_text()
    summary = json.loads((tmp_path / "none" / "summary.json").read_text())
    for name, steps in summary["steps_by_order"].items():
        assert f"  {name}: {steps} steps" in text
    assert "recency / hindsight = " in text and "recency / floor = " in text
    safe = next(line for line in text.splitlines() if "| safe (ws1bs1) |" in line)
    assert safe.rstrip().endswith("| 0 |")  # the safe rule convicts no innocent
    assert "| median |" in text and "| halving |" in text


def floor_by_enumeration(steps, known, bars, hmax, t, n_training, rule):
    """The floor by its definition: try every number m of steps, each objective taking its m
    largest losses, against every row; the first m at which a row dominates."""
    h = np.array([s for env in steps for s in steps[env]], dtype=float)
    hmax = np.asarray(hmax, dtype=float)
    losses = np.sort(np.maximum(hmax - h, 0.0), axis=0)[::-1]
    known_sum = sum((np.asarray(v, dtype=float) for v in known.values()), np.zeros(len(hmax)))
    total = len(h)
    for m in range(1, total + 1):
        bound = (known_sum + len(steps) * hmax - losses[:m].sum(axis=0) / t) / n_training
        for bar in bars:
            for row in np.asarray(bar, dtype=float).reshape(-1, len(hmax)):
                if (row > bound).all() if rule == "strict" else (row >= bound).all():
                    return m
    return total


@given(
    st.integers(1, 3),
    st.integers(1, 6),
    st.integers(1, 3),
    st.integers(0, 2),
    st.sampled_from(sorted(RULES)),
    st.integers(0, 2**31 - 1),
)
@settings(max_examples=200, deadline=None)
def test_the_vectorised_floor_equals_the_floor_by_enumeration(k, t, n, n_known, rule, seed):
    rng = np.random.default_rng(seed)
    hmax = rng.uniform(0.5, 2.0, k)
    steps = {env: rng.uniform(0.0, 1.0, (t, k)) * hmax for env in range(n)}
    known = {100 + i: rng.uniform(0.0, 1.0, k) * hmax for i in range(n_known)}
    e = n + n_known
    bars = [rng.uniform(0.0, 1.0, (int(rng.integers(0, 4)), k)) * hmax for _ in range(2)]
    got = floor_steps(steps, known, bars, hmax, t, e, rule)
    assert got == floor_by_enumeration(steps, known, bars, hmax, t, e, rule)
