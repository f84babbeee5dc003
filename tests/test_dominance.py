"""The one dominance function (strict and Pareto) and the incremental front against brute force."""

from __future__ import annotations

import numpy as np
import pytest
from evo_iupg.common.core.dominance import (
    PARETO,
    RULES,
    STRICT,
    Front,
    any_dominates,
    check_rule,
    dominates,
    non_dominated_mask,
)
from hypothesis import given, settings
from hypothesis import strategies as st

# few distinct levels so that ties (which matter to both rules) are common
level = st.sampled_from([0.0, 0.25, 0.5, 0.75, 1.0])


def by_definition(b, a, rule: str) -> bool:
    pairs = list(zip(b, a, strict=True))
    if rule == STRICT:
        return all(x > y for x, y in pairs)
    return all(x >= y for x, y in pairs) and any(x > y for x, y in pairs)


def naive_front(points: list[tuple[float, ...]], rule: str) -> set[int]:
    return {i for i, p in enumerate(points) if not any(by_definition(q, p, rule) for q in points)}


@st.composite
def point_lists(draw):
    k = draw(st.integers(1, 3))
    return draw(st.lists(st.tuples(*[level] * k), min_size=0, max_size=30))


def test_strict_dominance_needs_better_in_every_objective():
    assert dominates(np.array([1.0, 1.0]), np.array([0.5, 0.5]))
    assert not dominates(np.array([1.0, 0.5]), np.array([0.5, 0.5]))  # a tie is no domination
    assert not dominates(np.array([0.5, 0.5]), np.array([0.5, 0.5]))


def test_pareto_dominance_accepts_ties_but_not_equality():
    assert dominates(np.array([1.0, 0.5]), np.array([0.5, 0.5]), PARETO)
    assert not dominates(np.array([0.5, 0.5]), np.array([0.5, 0.5]), PARETO)
    assert not dominates(np.array([1.0, 0.4]), np.array([0.5, 0.5]), PARETO)


def test_an_unknown_rule_is_refused_by_name():
    with pytest.raises(ValueError, match="weak"):
        check_rule("weak")


@pytest.mark.parametrize("rule", RULES)
@given(points=point_lists(), u=st.tuples(level, level, level))
@settings(max_examples=150, deadline=None)
def test_vectorised_dominance_agrees_with_the_definition(rule, points, u):
    points = [p for p in points if len(p) == 3]
    rows = np.array(points) if points else np.zeros((0, 3))
    expected = [by_definition(q, u, rule) for q in points]
    assert list(dominates(rows, np.array(u), rule)) == expected
    assert any_dominates(rows, np.array(u), rule) == any(expected)
    # and the other way round: which rows does u dominate
    assert list(dominates(np.array(u), rows, rule)) == [by_definition(u, q, rule) for q in points]


@pytest.mark.parametrize("rule", RULES)
@given(points=point_lists())
@settings(max_examples=200, deadline=None)
def test_incremental_front_equals_brute_force(rule, points):
    front = Front(rule)
    for i, p in enumerate(points):
        front.insert(i, np.array(p))
    assert set(front.sorted_keys()) == naive_front(points, rule)
    if points:
        mask = non_dominated_mask(np.array(points), rule)
        assert set(np.flatnonzero(mask)) == naive_front(points, rule)


@pytest.mark.parametrize("rule", RULES)
@given(
    ops=st.lists(st.tuples(st.integers(0, 12), st.tuples(level, level), st.booleans()), max_size=40)
)
@settings(max_examples=200, deadline=None)
def test_the_matrix_a_join_updates_is_the_matrix_of_the_members_in_key_order(rule, ops):
    """Joins update the cached keys and matrix in place of a rebuild: after every offer (keys
    in any order, a member offered again) and removal, they must be the members' in key
    order."""
    front = Front(rule)
    for key, point, remove in ops:
        if remove:
            front.remove(key)
        else:
            front.insert(key, np.array(point))
        keys = sorted(front._members)
        assert front.sorted_keys() == keys
        expected = [front.fitness_of(k).tolist() for k in keys]
        assert front.matrix().tolist() == (expected or [])


@pytest.mark.parametrize("rule", RULES)
@given(points=point_lists())
@settings(max_examples=100, deadline=None)
def test_rebuild_equals_brute_force(rule, points):
    front = Front(rule)
    front.rebuild((i, np.array(p)) for i, p in enumerate(points))
    assert set(front.sorted_keys()) == naive_front(points, rule)


def test_the_pareto_front_drops_a_member_tied_in_one_objective_and_worse_in_another():
    for rule, kept in ((STRICT, {0, 1}), (PARETO, {1})):
        front = Front(rule)
        front.insert(0, np.array([0.0, 0.5]))
        front.insert(1, np.array([0.0, 0.7]))
        assert set(front.sorted_keys()) == kept
