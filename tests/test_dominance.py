"""Strict dominance and the incremental front against a brute-force filter."""

from __future__ import annotations

import numpy as np
from evo_iupg.common.core.dominance import Front, dominated_by_any, dominates, non_dominated_mask
from hypothesis import given, settings
from hypothesis import strategies as st

# few distinct levels so that ties (which must never dominate) are common
level = st.sampled_from([0.0, 0.25, 0.5, 0.75, 1.0])


def naive_front(points: list[tuple[float, ...]]) -> set[int]:
    return {
        i
        for i, p in enumerate(points)
        if not any(all(q[k] > p[k] for k in range(len(p))) for q in points)
    }


@st.composite
def point_lists(draw):
    k = draw(st.integers(1, 3))
    return draw(st.lists(st.tuples(*[level] * k), min_size=0, max_size=30))


def test_dominance_is_strict_in_every_objective():
    assert dominates(np.array([1.0, 1.0]), np.array([0.5, 0.5]))
    assert not dominates(np.array([1.0, 0.5]), np.array([0.5, 0.5]))  # a tie is no domination
    assert not dominates(np.array([0.5, 0.5]), np.array([0.5, 0.5]))


@given(point_lists())
@settings(max_examples=300, deadline=None)
def test_incremental_front_equals_brute_force(points):
    front = Front()
    for i, p in enumerate(points):
        front.insert(i, np.array(p))
    assert set(front.sorted_keys()) == naive_front(points)
    if points:
        mask = non_dominated_mask(np.array(points))
        assert set(np.flatnonzero(mask)) == naive_front(points)


@given(point_lists())
@settings(max_examples=100, deadline=None)
def test_rebuild_equals_brute_force(points):
    front = Front()
    front.rebuild((i, np.array(p)) for i, p in enumerate(points))
    assert set(front.sorted_keys()) == naive_front(points)


@given(point_lists(), st.tuples(level, level, level))
@settings(max_examples=200, deadline=None)
def test_dominated_by_any_agrees_with_the_definition(points, u):
    points = [p for p in points if len(p) == 3]
    bar = np.array(points) if points else np.zeros((0, 3))
    expected = any(all(q[k] > u[k] for k in range(3)) for q in points)
    assert dominated_by_any(np.array(u), bar) == expected
