"""Tasks that fail on purpose, for the failure tests (loaded as ``failing_tasks:Class``)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from evo_iupg.common.core.bound import Objective
from evo_iupg.common.core.genome import BoxSpace, GeneBlock
from evo_iupg.common.core.task import Episode, Task


class RaisingTask(Task):
    """Every episode raises after a few steps, as a task with a bug does on every genome."""

    name: ClassVar[str] = "raising"
    presets: ClassVar[dict] = {
        "paper": {},
        "small": {},
        "tiny": {"population": 4, "steps_per_env": 5, "budget.evaluations": 20},
    }
    space = BoxSpace.of([GeneBlock("x", 2, 0.0, 1.0)])

    @property
    def objectives(self) -> tuple[Objective, ...]:
        return (Objective("f", 1.0, 0.5),)

    @property
    def environments(self) -> tuple[int, ...]:
        return (0, 1)

    def episode(self, genome: np.ndarray, env_id: int, rng: np.random.Generator) -> Episode:
        for _ in range(3):
            yield (0.5,)
        raise ZeroDivisionError("a bug in the task")
