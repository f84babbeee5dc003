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
