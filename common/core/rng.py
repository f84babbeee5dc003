"""RNG discipline: every random draw comes from an explicit, seeded ``numpy.random.Generator``.

The master owns one generator for all its choices (parents, slots, mutations, new
environments). Per-evaluation noise (tactile flips) comes from a generator keyed by
(run seed, genome id, environment id), never from a shared stream: an evaluation that is cut
short consumes a prefix of exactly the noise the full evaluation would have seen, which is what
makes runs with and without stopping identical.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# Distinct stream tags so that the master stream and evaluation streams never coincide.
_MASTER_STREAM = 0
_EVALUATION_STREAM = 1
_TASK_DATA_STREAM = 2


def master_rng(seed: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, _MASTER_STREAM])))


def evaluation_rng(seed: int, genome_id: int, env_id: int) -> np.random.Generator:
    entropy = [seed, _EVALUATION_STREAM, genome_id, env_id]
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy)))


class DeferredGenerator:
    """``evaluation_rng(seed, genome_id, env_id)``, built when the episode first draws from it.

    Building a generator costs a SeedSequence and a PCG64, 30-80 us, and most episodes never
    draw: symbolic regression's and Gymnasium's do not, and a symreg job has one episode per
    fitness case (30-50). The draws are those of the generator itself, so the noise streams are
    unchanged. Every attribute is the generator's; ``generator`` is the generator itself, for
    code that needs a real ``numpy.random.Generator``.
    """

    __slots__ = ("_generator", "_key")

    def __init__(self, seed: int, genome_id: int, env_id: int) -> None:
        self._key = (seed, genome_id, env_id)
        self._generator: np.random.Generator | None = None

    @property
    def generator(self) -> np.random.Generator:
        if self._generator is None:
            self._generator = evaluation_rng(*self._key)
        return self._generator

    def __getattr__(self, name: str) -> Any:  # only names the proxy lacks: the generator's
        return getattr(self.generator, name)


def task_data_rng(seed: int, *key: int) -> np.random.Generator:
    """Generator for a task's own fixed data (targets, training points), keyed by ``key``."""
    entropy = [seed, _TASK_DATA_STREAM, *key]
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy)))
