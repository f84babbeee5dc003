"""RNG discipline: every random draw comes from an explicit, seeded ``numpy.random.Generator``.

The master owns one generator for all its choices (parents, slots, mutations, new
environments). Per-evaluation noise (tactile flips) comes from a generator keyed by
(run seed, genome id, environment id), never from a shared stream: an evaluation that is cut
short consumes a prefix of exactly the noise the full evaluation would have seen, which is what
makes runs with and without stopping identical.
"""

from __future__ import annotations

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


def task_data_rng(seed: int, *key: int) -> np.random.Generator:
    """Generator for a task's own fixed data (targets, training points), keyed by ``key``."""
    entropy = [seed, _TASK_DATA_STREAM, *key]
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy)))
