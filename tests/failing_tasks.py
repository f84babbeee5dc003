"""Tasks that fail on purpose, for the failure tests (loaded as ``failing_tasks:Class``)."""

from __future__ import annotations

import os
import sys
import time
from typing import ClassVar

import numpy as np
from evo_iupg.common.core.bound import Objective
from evo_iupg.common.core.genome import BoxSpace, GeneBlock
from evo_iupg.common.core.task import Episode, Task
from evo_iupg.common.tasks.symreg import SymbolicRegressionTask
from synthetic import SyntheticTask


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


class _SymregVariant(SymbolicRegressionTask):
    """Deterministic crowding's own example, with one of its assumptions broken."""

    presets: ClassVar[dict] = {
        name: {**values, "points": 4, "generations": 3}
        for name, values in SymbolicRegressionTask.presets.items()
    }


class TwoObjectiveCrowding(_SymregVariant):
    @property
    def objectives(self) -> tuple[Objective, ...]:
        return (*super().objectives, Objective("size", 0.0))


class TooFewPointsCrowding(_SymregVariant):
    @property
    def environments(self) -> tuple[int, ...]:
        return (0, 1, 2)  # crowding adds points up to 4 + 3 - 2 = 5


class NoOutputsCrowding(_SymregVariant):
    def episode(self, genome, env_id, rng):
        yield from super().episode(genome, env_id, rng)  # its outputs dropped


class DictGenomeTask(SyntheticTask):
    """Genomes as dicts, without the encode_genome/decode_genome they then need."""

    def random_genome(self, rng):
        return {"levels": super().random_genome(rng)}

    def mutate(self, genome, rng):
        return {"levels": super().mutate(genome["levels"], rng)}

    def episode(self, genome, env_id, rng):
        return super().episode(genome["levels"], env_id, rng)


class EdgeKeyedTask(SyntheticTask):
    """Encodes a genome as connection weights keyed by (source, target), as a network's
    genome often is: decoded straight back it is whole, but a message turns the tuple keys
    into lists, which no map can hold, so no worker could ever receive it."""

    def encode_genome(self, genome):
        return {(0, i): float(x) for i, x in enumerate(genome)}

    def decode_genome(self, data):
        return np.array([data[key] for key in sorted(data)])


class KillsItsWorker(SyntheticTask):
    """Every evaluation ends the process that runs it, as a simulator that crashes on a
    genome would: each worker in turn takes the job again, until none is left."""

    def episode(self, genome, env_id, rng):
        os._exit(3)
        yield  # a generator, as an episode is


class CannotStartHere(SyntheticTask):
    """Builds in the master, not in a worker (an environment that needs what only the master's
    machine has): the worker must say why, not just die."""

    def __init__(self, config):
        super().__init__(config)
        if "worker" in sys.argv:  # the command line of an evo worker
            raise RuntimeError("no display to open the environment on")


class HangsInAnEpisode(SyntheticTask):
    """An episode that never returns (a simulation stuck in a loop): only a second Ctrl-C
    stops the run."""

    def episode(self, genome, env_id, rng):
        while True:  # ended by the test's signals, or its kill
            time.sleep(0.05)
        yield


class BlowsUpOnSome(SyntheticTask):
    """The synthetic task whose simulation blows up on about a third of the genomes (first
    gene above 0.66), as a physics engine does on a genome that drives it unstable."""

    def episode(self, genome, env_id, rng):
        if float(np.asarray(genome)[0]) > 0.66:
            raise FloatingPointError("the simulation blew up")
        return (yield from super().episode(genome, env_id, rng))
