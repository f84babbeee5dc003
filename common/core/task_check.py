"""Checks of the task contract the early-stopping core relies on (cf. gymnasium's env_checker).

The bound is only safe if every per-step contribution is at most its objective's ``hmax``, and
runs with and without stopping are only identical if episodes are deterministic given
(genome, environment, generator) and independent of what ran before. :func:`check_task`
simulates a few random genomes and returns the problems it finds (empty: none found).
"""

from __future__ import annotations

import math

import numpy as np
from evo_iupg.common.core.rng import evaluation_rng, master_rng
from evo_iupg.common.core.task import Task


def _run(task: Task, genome, env: int, seed: int, genome_id: int) -> tuple[list, object]:
    steps: list = []
    episode = task.episode_in(genome, env, evaluation_rng(seed, genome_id, env), (env,), {})
    while True:
        try:
            steps.append(tuple(next(episode)))
        except StopIteration as end:
            return steps, end.value


def check_task(task: Task, genomes: int = 2, seed: int = 0) -> list[str]:
    problems: list[str] = []
    hmax = [float(h) for h in task.hmax]
    k = len(hmax)
    rng = master_rng(seed)
    envs = list(task.environments)
    if not envs:
        return ["the task declares no environments"]
    if any(o.hmax is None or not math.isfinite(o.hmax) for o in task.objectives):
        problems.append("every objective needs a finite hmax")
    picks = [envs[0], envs[-1]]
    for g in range(genomes):
        genome = task.random_genome(rng)
        child = task.mutate(genome, rng)
        if child is genome:
            problems.append("mutate must return a new genome, not modify its argument")
        for env in picks:
            first, extra = _run(task, genome, env, seed, g)
            if len(first) != task.steps_per_env:
                problems.append(
                    f"env {env}: episode yielded {len(first)} steps, steps_per_env is "
                    f"{task.steps_per_env}"
                )
            for j, h in enumerate(first):
                if len(h) != k:
                    problems.append(f"env {env} step {j}: {len(h)} values for {k} objectives")
                    break
                bad = [i for i in range(k) if not (h[i] <= hmax[i] + 1e-12)]
                if bad or any(not math.isfinite(x) for x in h):
                    problems.append(f"env {env} step {j}: {h} exceeds hmax {hmax} or is not finite")
                    break
            # another episode in between: the next one must not depend on it
            _run(task, task.random_genome(rng), envs[len(envs) // 2], seed, 10_000 + g)
            again, extra_again = _run(task, genome, env, seed, g)
            if again != first:
                problems.append(f"env {env}: the same genome and generator gave other values")
            if not _same(extra, extra_again):
                problems.append(f"env {env}: the same genome gave other episode extras")
            back = task.decode_genome(task.encode_genome(genome))
            twice, _ = _run(task, back, env, seed, g)
            if twice != first:
                problems.append("a genome does not survive encode_genome/decode_genome")
    task.close()
    return list(dict.fromkeys(problems))  # each problem once, in the order found


def _same(a: object, b: object) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[x], b[x]) for x in a)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b
