"""Orders in which a candidate visits its training environments.

Any order is safe (the bound holds whatever is simulated first); orders differ only in how
early a hopeless candidate is caught. The paper's choice (III-D) is recency: the most recently
added environment first, since that is where the population is weakest.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

EnvironmentOrder = Callable[[Sequence[int]], tuple[int, ...]]


def recency_order(training_set: Sequence[int]) -> tuple[int, ...]:
    """Most recently added first. ``training_set`` is in the order environments were added."""
    return tuple(reversed(training_set))


def insertion_order(training_set: Sequence[int]) -> tuple[int, ...]:
    """Oldest first: the order a run without recency would use."""
    return tuple(training_set)


ORDERS: dict[str, EnvironmentOrder] = {"recency": recency_order, "insertion": insertion_order}
