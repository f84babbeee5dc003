"""A small task with known per-step contributions, for testing the core without physics.

Genome: one gene per (environment, objective) in [0, 1]. In environment i, objective k earns
``g[i, k]`` on even steps and the rest of a two-step budget on odd ones, with a conflict:
objective 1 is damped by objective 0, so the front holds trade-offs. A little Gaussian noise
from the per-evaluation generator checks that stopped evaluations consume a prefix of it.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np
from evo_iupg.common.core.bound import Objective
from evo_iupg.common.core.config import Field
from evo_iupg.common.core.genome import BoxSpace, GeneBlock
from evo_iupg.common.core.task import Episode, Task

N_ENVS = 4
N_OBJ = 2


class SyntheticTask(Task):
    name: ClassVar[str] = "synthetic"
    fields: ClassVar[dict[str, Field]] = {
        "threshold": Field(float, 0.45, 0.0, 1.0, "per-environment success threshold"),
    }
    presets: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {"population": 20, "steps_per_env": 10, "mutation_rate": 0.2},
        "small": {"population": 20, "steps_per_env": 10, "mutation_rate": 0.2},
        "tiny": {"population": 12, "steps_per_env": 6, "mutation_rate": 0.3},
    }

    def __init__(self, config: dict[str, Any]) -> None:
        super().__init__(config)
        self.space = BoxSpace.of([GeneBlock("levels", N_ENVS * N_OBJ, 0.0, 1.0)])
        self.threshold = float(config["threshold"])

    @property
    def objectives(self) -> tuple[Objective, ...]:
        return tuple(Objective(f"f{k}", 1.0, self.threshold) for k in range(N_OBJ))

    @property
    def environments(self) -> tuple[int, ...]:
        return tuple(range(N_ENVS))

    def episode(self, genome: np.ndarray, env_id: int, rng: np.random.Generator) -> Episode:
        g = np.asarray(genome).reshape(N_ENVS, N_OBJ)[env_id]
        levels = (g[0], g[1] * (1.0 - 0.5 * g[0]))
        trace = []
        for step in range(self.steps_per_env):
            noise = rng.normal(0.0, 0.01)
            if step % 2 == 0:
                h = tuple(min(1.0, max(0.0, lv * 0.5 + noise)) for lv in levels)
            else:
                h = tuple(min(1.0, max(0.0, lv * 1.5 - noise)) for lv in levels)
            trace.append(h)
            yield h
        return {"trace": trace}


class TraceTask(Task):
    """Replays given per-step contributions: ``traces[env][step][k]``, with given maxima; with
    ``caps``, the objectives' thresholds, each environment's value capped there."""

    name: ClassVar[str] = "trace"

    def __init__(
        self,
        traces: list[list[list[float]]],
        hmax: list[float],
        caps: list[float] | None = None,
    ) -> None:
        cap = "none" if caps is None else "threshold"
        super().__init__({"steps_per_env": len(traces[0]), "mutation_rate": 0.0, "cap": cap})
        self.traces = traces
        self._hmax = hmax
        self._thresholds = caps or [None] * len(hmax)

    @property
    def objectives(self) -> tuple[Objective, ...]:
        return tuple(
            Objective(f"f{k}", h, th)
            for k, (h, th) in enumerate(zip(self._hmax, self._thresholds, strict=True))
        )

    @property
    def environments(self) -> tuple[int, ...]:
        return tuple(range(len(self.traces)))

    def episode(self, genome: Any, env_id: int, rng: np.random.Generator) -> Episode:
        yield from (tuple(h) for h in self.traces[env_id])


class ArrayEncodedTask(SyntheticTask):
    """Genomes encoded as float32 arrays: the wire and best.json take numpy values."""

    def encode_genome(self, genome: Any) -> Any:
        return np.asarray(genome, dtype=np.float32)

    def decode_genome(self, data: Any) -> Any:
        return np.asarray(data, dtype=np.float64)


class SlowStepTask(SyntheticTask):
    """The synthetic task with every step sleeping ``step_s``: steps that outlast a lease."""

    fields: ClassVar[dict[str, Field]] = {
        **SyntheticTask.fields,
        "step_s": Field(float, 0.1, 0.0, 10.0, "seconds each step sleeps"),
    }

    def episode(self, genome: np.ndarray, env_id: int, rng: np.random.Generator) -> Episode:
        step_s = float(self.config["step_s"])
        for h in super().episode(genome, env_id, rng):
            time.sleep(step_s)
            yield h
