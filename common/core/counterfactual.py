"""What other environment orders would have cost: exact counterfactuals from one full evaluation.

An evaluation simulated to the end (a run with ``--stopping none``) knows every step of every
environment. Re-running the evaluator's own loop over those recorded steps in another order —
the same bound, the same guard, the same bar as it arrived step by step — gives the exact step
at which the bound would first have been dominated in that order, so the cost ws1bs1 would have
had. ``hindsight`` is the best order knowable only afterwards (the candidate's own environments
by ascending value, or any of the measured orders where that one is worse); ``floor`` is a
lower limit no order reaches: the fewest steps whose losses, taken in the most favourable order
of single steps from any environments, could make some bar row dominate the bound.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from evo_iupg.common.core.bound import Objective
from evo_iupg.common.core.dominance import STRICT
from evo_iupg.common.core.task import Episode, Task

HINDSIGHT = "hindsight"
FLOOR = "floor"


class RecordedTask(Task):
    """The task's recorded episodes, replayed step by step in any order (no simulation)."""

    name = "recorded"

    def __init__(
        self,
        task: Task,
        steps: Mapping[int, Sequence[Sequence[float]]],
        extras: Mapping[int, Any],
    ) -> None:
        super().__init__(task.config)
        self.task = task
        self.steps = steps
        self.extras = extras

    @property
    def objectives(self) -> tuple[Objective, ...]:
        return self.task.objectives

    @property
    def environments(self) -> tuple[int, ...]:
        return self.task.environments

    def episode(self, genome: Any, env_id: int, rng: np.random.Generator) -> Episode:
        raise NotImplementedError  # only episode_in is ever used

    def episode_in(
        self,
        genome: Any,
        env_id: int,
        rng: np.random.Generator,
        training_set: Sequence[int],
        done: Mapping[int, Any],
    ) -> Episode:
        steps = self.task.replay_contributions(
            env_id, self.steps[env_id], self.extras.get(env_id), training_set, done
        )
        yield from steps
        return self.extras.get(env_id)

    def finish_values(
        self,
        values: dict[int, list[float]],
        extras: Mapping[int, Any],
        training_set: Sequence[int],
    ) -> dict[int, list[float]]:
        return values  # only where the bound is first dominated matters here


def ws1bs1_steps(first_dominated: tuple[int, int] | None, n_envs: int, t: int) -> int:
    if first_dominated is None:
        return n_envs * t
    position, step = first_dominated
    return position * t + step


def floor_steps(
    steps: Mapping[int, Sequence[Sequence[float]]],
    known: Mapping[int, Sequence[float]],
    bars: Sequence[np.ndarray],
    hmax: Sequence[float],
    t: int,
    n_training: int,
    rule: str = STRICT,
) -> int:
    """The fewest single steps, from any environments in any order, after which some row of
    some bar could dominate the bound (rounding guard left out: only a lower limit is wanted).

    The bound is ``u_k = (K_k + n Hmax_k - L_k / t) / e`` with ``K_k`` the known environments'
    values, ``n`` the simulated ones and ``L_k`` the summed losses ``Hmax_k - h`` of the steps
    done; row ``b`` dominates once ``L_k`` exceeds ``need_k = t (K_k + n Hmax_k - e b_k)`` in
    every objective (or reaches it, under ``pareto``). The largest losses first give, per
    objective, the fewest steps; the most demanding objective decides for a row.
    """
    n = len(steps)
    total = n * t
    if total == 0:
        return 0
    h = np.array([s for env in steps for s in steps[env]], dtype=np.float64)  # (n t) x K
    hmax_arr = np.asarray(hmax, dtype=np.float64)
    losses = np.sort(hmax_arr[None, :] - h, axis=0)[::-1]  # each objective's largest first
    reach = np.cumsum(losses, axis=0)  # reach[m - 1, k]: the m largest losses of objective k
    known_sum = (
        np.sum([np.asarray(v, dtype=np.float64) for v in known.values()], axis=0)
        if known
        else np.zeros_like(hmax_arr)
    )
    best = total
    for bar in bars:
        for row in np.asarray(bar, dtype=np.float64).reshape(-1, len(hmax_arr)):
            need = t * (known_sum + n * hmax_arr - n_training * row)
            fewest = 1
            for k in range(len(hmax_arr)):
                ok = reach[:, k] > need[k] if rule == STRICT else reach[:, k] >= need[k]
                if not ok.any():
                    fewest = total
                    break
                fewest = max(fewest, int(np.argmax(ok)) + 1)
            best = min(best, fewest)
    return best
