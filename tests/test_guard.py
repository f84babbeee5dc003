"""The hot loop's incremental bound and its rounding guard against the canonical bound.

Traces mix magnitudes (objective 0 around 1e9 with small differences, objective 1 around 1e-3)
so that the incremental float arithmetic really differs from the correctly rounded bound.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from evo_iupg.common.core.bound import bound, fitness, fitness_ceiling
from evo_iupg.common.core.dominance import PARETO, RULES, STRICT, dominates
from evo_iupg.common.core.evaluator import evaluate
from evo_iupg.common.core.jobs import Job, Stopping
from hypothesis import given, settings
from hypothesis import strategies as st
from synthetic import TraceTask

HMAX = [1e9, 1e-3]
STEPS = 5


def step_values() -> st.SearchStrategy:
    big = st.floats(0.0, 1.0).map(lambda x: 1e9 - x * 1e4)
    small = st.floats(-1.0, 1.0).map(lambda x: x * 1e-3)
    return st.tuples(big, small).map(list)


traces = st.lists(st.lists(step_values(), min_size=STEPS, max_size=STEPS), min_size=1, max_size=4)


def job(task: TraceTask, bar: np.ndarray, rule: str = STRICT) -> Job:
    envs = task.environments
    return Job(1, 7, None, 0, 0, tuple(reversed(envs)), envs, bar=bar, rule=rule)


def canonical_bounds(task: TraceTask) -> list[np.ndarray]:
    """The correctly rounded bound after every step, in the evaluator's order (newest first)."""
    order = list(reversed(task.environments))
    n = len(order)
    sums = [[0.0, 0.0] for _ in range(n)]
    done = [0] * n
    out = []
    for i, env in enumerate(order):
        for h in task.traces[env]:
            for k in range(2):
                sums[i][k] += h[k]  # the same float accumulation as the episode loop
            done[i] += 1
            out.append(bound(sums, done, STEPS, HMAX))
    return out


def final_fitness(task: TraceTask) -> np.ndarray:
    full = evaluate(task, job(task, np.zeros((0, 2))), 0, Stopping.parse("none"))
    return fitness([full.values[e] for e in task.environments])


def exact_bound(task: TraceTask, step: int) -> list[Fraction]:
    """The bound after ``step`` steps in real (rational) arithmetic on the float contributions."""
    order = list(reversed(task.environments))
    n, total = len(order), [Fraction(0)] * 2
    for i, env in enumerate(order):
        simulated = max(0, min(STEPS, step - i * STEPS))
        for k in range(2):
            s = sum((Fraction(h[k]) for h in task.traces[env][:simulated]), Fraction(0))
            total[k] += (s + (STEPS - simulated) * Fraction(HMAX[k])) / STEPS
    return [x / n for x in total]


@pytest.mark.parametrize("rule", RULES)
@given(data=traces, pick=st.integers(0, 10_000), nudge=st.integers(-2, 2))
@settings(max_examples=120, deadline=None)
def test_the_hot_loop_never_stops_where_the_exact_bound_would_not(rule, data, pick, nudge):
    task = TraceTask(data, HMAX)
    bounds = canonical_bounds(task)
    target = bounds[pick % len(bounds)]
    # a bar within a few ulps of the canonical bound at one step: the hardest case for a guard
    bar = target.copy()
    for _ in range(abs(nudge)):
        bar = np.nextafter(bar, np.inf if nudge > 0 else -np.inf)
    res = evaluate(task, job(task, bar[None, :], rule), 0, Stopping.parse("both"))
    if res.first_dominated is None:
        return
    position, step = res.first_dominated
    at = position * STEPS + step
    # no final fitness exceeds the float ceiling, so the test caps the exact bound there
    ceiling = [Fraction(c) for c in fitness_ceiling(HMAX, STEPS)]
    exact = [min(x, c) for x, c in zip(exact_bound(task, at), ceiling, strict=True)]
    if rule == STRICT:
        assert all(Fraction(b) > x for b, x in zip(bar, exact, strict=True))
    else:
        assert all(Fraction(b) >= x for b, x in zip(bar, exact, strict=True))
        assert any(Fraction(b) > x for b, x in zip(bar, exact, strict=True))
    assert dominates(bar, final_fitness(task), rule)  # and the stop was safe


@pytest.mark.parametrize("rule", RULES)
@given(data=traces)
@settings(max_examples=80, deadline=None)
def test_a_bar_equal_to_the_final_fitness_never_stops_the_candidate(rule, data):
    task = TraceTask(data, HMAX)
    f = final_fitness(task)
    res = evaluate(task, job(task, f[None, :], rule), 0, Stopping.parse("both"))
    assert res.first_dominated is None and res.stopped is None


@given(data=traces)
@settings(max_examples=80, deadline=None)
def test_the_hot_loop_stops_where_the_canonical_bound_is_clearly_dominated(data):
    """Step by step the evaluator's bound agrees with the canonical one: a bar 1e-9 of the
    objective's scale (every |h| <= Hmax here) above the canonical bound at step j stops the
    candidate at j or before, one at the canonical bound of step j stops it after j."""
    task = TraceTask(data, HMAX)
    bounds = canonical_bounds(task)
    for j, u in enumerate(bounds, start=1):
        above = u + 1e-9 * np.array(HMAX)
        res = evaluate(task, job(task, above[None, :]), 0, Stopping.parse("none"))
        assert res.first_dominated is not None
        position, step = res.first_dominated
        assert position * STEPS + step <= j
        tie = evaluate(task, job(task, u[None, :]), 0, Stopping.parse("none"))
        if tie.first_dominated is not None:
            position, step = tie.first_dominated
            assert position * STEPS + step > j


def test_under_pareto_an_exact_tie_counts_as_no_better_but_only_once_the_bound_reaches_it():
    # objective 1 earns 0 everywhere (the arm's G before any grasp). Its bound stays above 0
    # until the very last step, so even Pareto dominance can only act at the end
    data = [[[1e9 * 0.2, 0.0]] * STEPS for _ in range(3)]
    task = TraceTask(data, HMAX)
    bar = np.array([[1e9 * 0.9, 0.0]])
    strict = evaluate(task, job(task, bar), 0, Stopping.parse("both"))
    pareto = evaluate(task, job(task, bar, PARETO), 0, Stopping.parse("both"))
    assert strict.first_dominated is None
    assert pareto.first_dominated == (2, STEPS)


def test_under_pareto_a_tie_at_the_maximum_no_longer_blocks_the_stop():
    # objective 1 earns its maximum at every step (the arm's A on a single environment): the
    # bar member ties the candidate there, and beats it in objective 0 from the second step
    data = [[[0.2, 1.0]] * STEPS for _ in range(3)]
    task = TraceTask(data, [1.0, 1.0])
    bar = np.array([[0.9, 1.0]])
    strict = evaluate(task, job(task, bar), 0, Stopping.parse("both"))
    pareto = evaluate(task, job(task, bar, PARETO), 0, Stopping.parse("both"))
    assert strict.first_dominated is None  # 1.0 > 1.0 never holds
    # u_0 = 1 - 0.8 j / 15 falls below 0.9 at the j = 2nd step; the guard would lift u_1 = 1.0
    # above the bar's 1.0 for ever, the ceiling (1.0) does not
    assert pareto.first_dominated == (0, 2) and pareto.stopped is not None
    full = evaluate(task, job(task, np.zeros((0, 2)), PARETO), 0, Stopping.parse("none"))
    assert dominates(bar[0], fitness([full.values[e] for e in task.environments]), PARETO)


saturated = st.lists(
    st.lists(st.floats(0.0, 1.0).map(lambda x: [1e9 - x * 1e4, HMAX[1]]),
             min_size=STEPS, max_size=STEPS),
    min_size=1, max_size=4,
)  # fmt: skip


@given(data=saturated, margin=st.floats(-3.0, 3.0), pick=st.integers(0, 10_000))
@settings(max_examples=120, deadline=None)
def test_a_saturated_objective_at_the_ceiling_stops_only_candidates_the_bar_dominates(
    data, margin, pick
):
    """Objective 1 at its maximum every step (its float ceiling is not 1e-3 exactly): a bar at
    the ceiling there and near the candidate's bound in objective 0 stops it only if it
    Pareto-dominates the final fitness, and does stop it when it beats it clearly."""
    task = TraceTask(data, HMAX)
    ceiling = fitness_ceiling(HMAX, STEPS)
    f = final_fitness(task)
    assert f[1] == ceiling[1]  # a saturated objective ends exactly at its ceiling
    bounds = canonical_bounds(task)
    b0 = bounds[pick % len(bounds)][0] + margin * 1e-6  # within the guard's reach of u_0
    bar = np.array([[b0, ceiling[1]]])
    res = evaluate(task, job(task, bar, PARETO), 0, Stopping.parse("both"))
    if res.first_dominated is not None:
        assert dominates(bar[0], f, PARETO)
    clear = np.array([[f[0] + 1.0, ceiling[1]]])  # 1.0 is far above the guard at 1e9
    assert evaluate(task, job(task, clear, PARETO), 0, Stopping.parse("none")).first_dominated
