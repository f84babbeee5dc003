"""Properties of the optimistic bound: starts at Hmax, never rises, ends at f."""

from __future__ import annotations

import itertools
from fractions import Fraction

import numpy as np
import pytest
from evo_iupg.common.core.bound import bound, bound_from_known, env_value, exact_mean, fitness
from hypothesis import given, settings
from hypothesis import strategies as st

unit = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)


@st.composite
def evaluations(draw):
    """Per-step contributions H[i][j][k] <= hmax[k] for e environments of t steps."""
    n_obj = draw(st.integers(1, 3))
    e = draw(st.integers(1, 4))
    t = draw(st.integers(1, 12))
    hmax = draw(st.lists(st.floats(0.0, 5.0), min_size=n_obj, max_size=n_obj))
    h = [[[draw(unit) * hmax[k] for k in range(n_obj)] for _ in range(t)] for _ in range(e)]
    return hmax, t, h


def trajectory(hmax, t, h):
    """The bound after every step, simulating environments in order."""
    e, n_obj = len(h), len(hmax)
    sums = [[0.0] * n_obj for _ in range(e)]
    done = [0] * e
    out = [bound(sums, done, t, hmax)]
    for i in range(e):
        for j in range(t):
            for k in range(n_obj):
                sums[i][k] += h[i][j][k]
            done[i] += 1
            out.append(bound(sums, done, t, hmax))
    return out, sums


@given(evaluations())
@settings(max_examples=200, deadline=None)
def test_bound_starts_at_hmax_never_rises_and_ends_at_fitness(ev):
    hmax, t, h = ev
    traj, sums = trajectory(hmax, t, h)
    assert np.array_equal(traj[0], np.array(hmax, dtype=float))
    for before, after in itertools.pairwise(traj):
        # the float partial sums may round up by an ulp; the evaluator's guard covers far more
        slack = 1e-12 * (1.0 + np.abs(before))
        assert np.all(after <= before + slack), (before, after)
    final = fitness([[env_value(s, t) for s in row] for row in sums])
    assert np.array_equal(traj[-1], final)  # bit for bit, not approximately


@given(evaluations(), st.randoms(use_true_random=False))
@settings(max_examples=100, deadline=None)
def test_fitness_does_not_depend_on_environment_order(ev, rnd):
    hmax, t, h = ev
    _, sums = trajectory(hmax, t, h)
    rows = [[env_value(s, t) for s in row] for row in sums]
    shuffled = rows[:]
    rnd.shuffle(shuffled)
    assert np.array_equal(fitness(rows), fitness(shuffled))


@given(evaluations())
@settings(max_examples=100, deadline=None)
def test_bound_from_known_matches_bound(ev):
    hmax, t, h = ev
    e = len(h)
    _, sums = trajectory(hmax, t, h)
    known = {i: [env_value(s, t) for s in sums[i]] for i in range(e // 2)}
    partial = {i: (sums[i], t) for i in range(e // 2, e)}
    u = bound_from_known(known, partial, list(range(e)), t, hmax)
    assert np.array_equal(u, bound(sums, [t] * e, t, hmax))
    # an environment not yet started counts at hmax
    untouched = bound_from_known({}, {}, list(range(e)), t, hmax)
    assert np.array_equal(untouched, np.array(hmax, dtype=float))


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=1, max_size=40),
    st.integers(min_value=1, max_value=60),
)
def test_exact_mean_is_the_correctly_rounded_mean(values, count):
    # the reference: the exact rational sum, divided, rounded once (or too large for a float)
    try:
        expected = float(sum(map(Fraction, values), Fraction(0)) / count)
    except OverflowError:
        with pytest.raises(OverflowError):
            exact_mean(values, count)
        return
    assert exact_mean(values, count) == expected
