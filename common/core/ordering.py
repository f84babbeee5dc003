"""Orders in which a candidate visits its training environments.

Any order is safe (the bound holds whatever is simulated first) and, since fitness is an exact
mean, no order changes a result: orders differ only in how early a hopeless candidate is caught.
The paper's choice (III-D) is recency: the most recently added environment first, since that is
where the population is weakest. The others are chosen by ``--set order=...``:

- ``insertion``: oldest first;
- ``parent``: the environments the parent scored worst on first (its per-environment values
  summed over objectives, ascending), environments the parent never saw first of all;
- ``population``: by the current front's mean per-environment value, ascending.

Ties keep recency order, so every order is a pure, deterministic function of its inputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

EnvironmentOrder = Callable[[Sequence[int]], tuple[int, ...]]
Values = Mapping[int, Sequence[float]]

#: orders a run can use (``--set order=``); counterfactual accounting adds two analysis-only
#: ones, ``hindsight`` and ``floor`` (:mod:`evo_iupg.common.core.counterfactual`)
ORDER_NAMES = ("recency", "insertion", "parent", "population")


def recency_order(training_set: Sequence[int]) -> tuple[int, ...]:
    """Most recently added first. ``training_set`` is in the order environments were added."""
    return tuple(reversed(training_set))


def insertion_order(training_set: Sequence[int]) -> tuple[int, ...]:
    """Oldest first: the order a run without recency would use."""
    return tuple(training_set)


ORDERS: dict[str, EnvironmentOrder] = {"recency": recency_order, "insertion": insertion_order}


def ascending_order(training_set: Sequence[int], values: Values) -> tuple[int, ...]:
    """Environments without a value first (in recency order), then by summed value ascending.

    ``sorted`` is stable, so equal values keep recency order.
    """
    recent = recency_order(training_set)
    unseen = tuple(env for env in recent if env not in values)
    seen = [env for env in recent if env in values]
    seen.sort(key=lambda env: math.fsum(values[env]))
    return unseen + tuple(seen)


def parent_order(training_set: Sequence[int], parent_values: Values | None) -> tuple[int, ...]:
    """The parent's worst environments first; recency for genomes without a parent."""
    if not parent_values:
        return recency_order(training_set)
    return ascending_order(training_set, parent_values)


def population_order(
    training_set: Sequence[int], front_values: Sequence[Values]
) -> tuple[int, ...]:
    """By the front's mean per-environment value (summed over objectives), ascending."""
    means: dict[int, float] = {}
    for env in training_set:
        seen = [math.fsum(v[env]) for v in front_values if env in v]
        if seen:
            means[env] = math.fsum(seen) / len(seen)
    return ascending_order(training_set, {env: [m] for env, m in means.items()})
