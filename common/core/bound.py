"""The optimistic fitness bound: "innocent until proven guilty" (Bongard 2011, eq. 3, Alg. 1).

Objectives are maximised. Each objective k has a known per-step maximum ``Hmax_k``. For a
candidate evaluated on a training set of ``e`` environments of ``t`` steps each:

    final   f_k = (1/e) * sum_i v_ik,          v_ik = (1/t) * sum_{j<t} H(i, j, k)
    bound   u_k = (1/e) * sum_i (1/t) * (S_ik + (t - s_i) * Hmax_k)

with ``S_ik`` the partial sum over the ``s_i`` steps simulated so far in environment ``i``.
Every unknown step is taken at its maximum, so ``f <= u`` at every moment, ``u`` starts at
``Hmax`` and only falls.

A *capped* objective (``--set cap=threshold``: a satisficing objective) takes each
environment's value as ``min(v_ik, cap_k)`` with ``cap_k`` its success threshold; the bound
takes each environment's as ``min(cap_k, its uncapped bound)``, so it starts at
``min(cap_k, Hmax_k)`` (the paper's Alg. 1 starts at "the maximum threshold value"), still only
falls, and still ends at the capped fitness: ``min`` is exact and monotone. An objective
without a cap has ``cap_k = inf``: every ``min`` is then the identity, bit for bit.

Means over environments are computed exactly and rounded once (so the
result does not depend on the order environments were evaluated in), and at completion the
bound performs the very same float operations as the final fitness: ``u(end) == f`` bit for bit.

These are small pure functions; the evaluator's hot loop (:mod:`evo_iupg.common.core.evaluator`)
uses an equivalent incremental form, guarded by :func:`accumulation_guard`, and falls back on
these for anything it records.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@dataclass(frozen=True)
class Objective:
    """One maximised objective with its per-step maximum and its shaping threshold."""

    name: str
    hmax: float = 1.0
    threshold: float | None = None


NO_CAP = math.inf


def env_value(step_sum: float, steps_per_env: int, cap: float = NO_CAP) -> float:
    """Per-environment objective value v = min(S / t, cap) of a fully simulated environment."""
    return min(step_sum / steps_per_env, cap)


def start_bound(hmax: float, cap: float = NO_CAP) -> float:
    """The bound of an environment not yet started: ``min(Hmax, cap)``."""
    return min(float(hmax), cap)


def env_bound(
    step_sum: float, steps_done: int, steps_per_env: int, hmax: float, cap: float = NO_CAP
) -> float:
    """Optimistic per-environment value: the unsimulated steps count at ``hmax``, the whole
    no higher than ``cap``.

    At ``steps_done == steps_per_env`` this is ``min((S + 0.0) / t, cap)`` which equals
    ``env_value`` exactly, because adding ``0.0`` is exact. Before the first step it is
    ``start_bound`` itself (``t * hmax / t`` may round away from ``hmax``).
    """
    if steps_done == 0:
        return start_bound(hmax, cap)
    return min((step_sum + (steps_per_env - steps_done) * hmax) / steps_per_env, cap)


def capped(row: Sequence[float], caps: Sequence[float] | None) -> list[float]:
    """Per-environment values with each objective's cap applied (``None``: no caps)."""
    if caps is None:
        return [float(x) for x in row]
    return [min(float(x), c) for x, c in zip(row, caps, strict=True)]


def fitness(per_env_values: Sequence[Sequence[float]]) -> np.ndarray:
    """Final fitness: mean over environments of the per-environment values, per objective."""
    if len(per_env_values) == 0:
        raise ValueError("fitness of an empty training set is undefined")
    columns = zip(*per_env_values, strict=True)
    e = len(per_env_values)
    return np.array([exact_mean(col, e) for col in columns], dtype=np.float64)


def exact_mean(values: Sequence[float], count: int) -> float:
    """The correctly rounded mean: exact rational sum, one rounding at the end.

    Independent of the order of ``values`` and equal to ``v`` when every value is ``v``,
    which ``fsum(values) / count`` (two roundings) is not always.
    """
    if count == 1 and len(values) == 1:
        return float(values[0])  # its own mean, exactly (a training set of one: per result)
    # Every finite float is n / 2**k: over the largest such denominator the sum is one exact
    # integer, and int / int is correctly rounded. Fraction gives the same value 10 times
    # slower (a gcd per addition), and the master takes a mean per objective per result.
    ratios = [float(v).as_integer_ratio() for v in values]
    denominator = max((d for _, d in ratios), default=1)
    numerator = sum(n * (denominator // d) for n, d in ratios)
    return numerator / (denominator * count)


def bound(
    step_sums: Sequence[Sequence[float]],
    steps_done: Sequence[int],
    steps_per_env: int,
    hmax: Sequence[float],
    caps: Sequence[float] | None = None,
) -> np.ndarray:
    """Optimistic bound u over a training set.

    ``step_sums[i][k]`` is S_ik, ``steps_done[i]`` is s_i (0 for environments not started, whose
    sums must be 0). Equals :func:`fitness` of the per-environment (capped) values once every
    ``steps_done[i] == steps_per_env``.
    """
    caps = _caps(caps, len(hmax))
    rows = [
        [env_bound(s, done, steps_per_env, h, c) for s, h, c in zip(sums, hmax, caps, strict=True)]
        for sums, done in zip(step_sums, steps_done, strict=True)
    ]
    return fitness(rows)


def _caps(caps: Sequence[float] | None, n_objectives: int) -> list[float]:
    return [NO_CAP] * n_objectives if caps is None else [float(c) for c in caps]


def bound_from_known(
    known: Mapping[int, Sequence[float]],
    partial: Mapping[int, tuple[Sequence[float], int]],
    training_set: Sequence[int],
    steps_per_env: int,
    hmax: Sequence[float],
    caps: Sequence[float] | None = None,
) -> np.ndarray:
    """The bound over ``training_set`` given fully known per-environment values and partial sums.

    ``known[i]`` are v_i of finished environments (capped already); ``partial[i] = (S_i, s_i)``
    of started ones; every other environment counts at ``min(hmax, cap)``.
    """
    caps = _caps(caps, len(hmax))
    rows: list[list[float]] = []
    for env in training_set:
        if env in known:
            rows.append([float(v) for v in known[env]])
        elif env in partial:
            sums, done = partial[env]
            rows.append(
                [
                    env_bound(s, done, steps_per_env, h, c)
                    for s, h, c in zip(sums, hmax, caps, strict=True)
                ]
            )
        else:
            rows.append([start_bound(h, c) for h, c in zip(hmax, caps, strict=True)])
    return fitness(rows)


def fitness_ceiling(
    hmax: Sequence[float], steps_per_env: int, caps: Sequence[float] | None = None
) -> list[float]:
    """Per objective, the largest final fitness any candidate can have, as the very float the
    evaluator would compute: every step at ``Hmax_k``, added one at a time as the episode loop
    adds, divided by ``t``, no higher than the objective's cap; the exact mean of equal values
    is that value, and the exact mean of values each at most ``cap_k`` is at most ``cap_k``.

    Float addition, the division by ``t > 0`` and the rounding of the exact mean are monotone
    in each argument, so a final fitness whose contributions are each ``<= Hmax_k`` is at most
    this, bit for bit. The stopping test caps the guarded bound here: an objective that bar and
    candidate both saturate stays a tie instead of being lifted above the bar by the guard.
    """
    top = _ceiling(tuple(float(h) for h in hmax), int(steps_per_env))
    return [min(c, cap) for c, cap in zip(top, _caps(caps, len(top)), strict=True)]


@lru_cache(maxsize=64)
def _ceiling(hmax: tuple[float, ...], steps_per_env: int) -> tuple[float, ...]:
    out = []
    for h in hmax:
        total = 0.0
        for _ in range(steps_per_env):
            total += h
        out.append(env_value(total, steps_per_env))
    return tuple(out)


#: unit roundoff of IEEE binary64 (round to nearest)
UNIT_ROUNDOFF = 2.0**-53
_TINIEST = 5e-324  # per rounding: what an underflow can lose


def accumulation_guard(magnitude: float, operations: int) -> float:
    """Slack that covers the float error of a bound computed in ``operations`` roundings.

    ``magnitude`` is the same expression evaluated on absolute values (for the hot loop:
    ``(sum of |row| over the other environments + (|S| + r |Hmax|) / t) / e``). With
    ``gamma_n = n u / (1 - n u)`` the computed bound is within ``gamma_n * magnitude`` of its
    real value (docs/design.md, "The rounding guard"); two more roundings cover the final
    fitness's own rounding, so ``bar > bound + guard`` implies ``bar > final fitness``. A bound
    whose every term is 0 is computed exactly: its guard is 0, so exact ties stay ties.
    """
    if magnitude == 0.0:
        return 0.0
    n = operations + 2
    return n * UNIT_ROUNDOFF * magnitude / (1.0 - n * UNIT_ROUNDOFF) + n * _TINIEST
