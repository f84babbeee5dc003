"""A task that costs nothing to simulate, so that a bench measures the master and the wire.

One environment, one step, two objectives with a trade-off (the front stays a real front).
Used as ``trivial:TrivialTask`` with ``bench/`` on the path.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from evo_iupg.common.core.bound import Objective
from evo_iupg.common.core.genome import BoxSpace, GeneBlock
from evo_iupg.common.core.task import Episode, Task


class TrivialTask(Task):
    name: ClassVar[str] = "trivial"
    presets: ClassVar[dict[str, dict[str, Any]]] = {
        name: {"population": 200, "steps_per_env": 1, "mutation_rate": 0.3}
        for name in ("paper", "small", "tiny")
    }

    def __init__(self, config: dict[str, Any]) -> None:
        super().__init__(config)
        self.space = BoxSpace.of([GeneBlock("x", 2, 0.0, 1.0)])

    @property
    def objectives(self) -> tuple[Objective, ...]:
        # thresholds above reach: the run never shapes, every job is a child job
        return (Objective("a", 1.0, 2.0), Objective("b", 1.0, 2.0))

    @property
    def environments(self) -> tuple[int, ...]:
        return (0,)

    def episode(self, genome: np.ndarray, env_id: int, rng: np.random.Generator) -> Episode:
        for _ in range(self.steps_per_env):
            yield (float(genome[0]), float(genome[1]) * (1.0 - float(genome[0])))


class NarrowTrivialTask(TrivialTask):
    """The trivial task with a front of a few members: both objectives are one value, peaked
    inside the box (no ties at its clipped edges), and every gene mutates (no child is its
    parent's clone, which would tie with it and join the front). So the best genome so far
    makes the front, and every other child is dominated and overwrites a dominated slot.
    Fronts stay small like that in symreg and the robot tasks, where :class:`TrivialTask`'s
    front, nearly the whole population, makes nearly every child overwrite a front member
    (the GA's worst case)."""

    name: ClassVar[str] = "trivial-narrow"
    presets: ClassVar[dict[str, dict[str, Any]]] = {
        name: {**preset, "mutation_rate": 1.0} for name, preset in TrivialTask.presets.items()
    }

    def episode(self, genome: np.ndarray, env_id: int, rng: np.random.Generator) -> Episode:
        value = 1.0 - abs(float(genome[0]) - 0.5) - abs(float(genome[1]) - 0.5)
        for _ in range(self.steps_per_env):
            yield (value, value)
