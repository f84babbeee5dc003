"""Checks of the task contract the early-stopping core relies on (cf. gymnasium's env_checker).

The bound is only safe if every per-step contribution is at most its objective's ``hmax``, and
runs with and without stopping are only identical if episodes are deterministic given
(genome, environment, generator) and independent of what ran before. :func:`check_task`
simulates a few random genomes through the evaluator itself (stopping off, a per-step hook
recording the contributions) and returns the problems it finds (empty: none found).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from evo_iupg.common.core.errors import one_line
from evo_iupg.common.core.evaluator import BrokenEpisode, evaluate
from evo_iupg.common.core.jobs import Job, Stopping
from evo_iupg.common.core.rng import master_rng
from evo_iupg.common.core.task import Task

_NO_STOPPING = Stopping(within=False, between=False)


def run_one(task: Task, genome: Any, env: int, seed: int, genome_id: int) -> tuple[list, Any]:
    """Every step's contributions of one full episode and its extra (what it returned)."""
    steps: list[tuple[float, ...]] = []
    job = Job(0, genome_id, genome, 0, 0, (env,), (env,), stoppable=False)
    result = evaluate(task, job, seed, _NO_STOPPING, on_step=lambda _e, h: steps.append(tuple(h)))
    return steps, result.extras.get(env)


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
    try:
        for g in range(genomes):
            genome = task.random_genome(rng)
            child = task.mutate(genome, rng)
            if child is genome:
                problems.append("mutate must return a new genome, not modify its argument")
            for env in picks:
                try:
                    problems += _check_episode(task, genome, env, seed, g, rng, envs, hmax, k)
                except Exception as exc:  # the task's own code: a problem to name, not a crash
                    problems.append(f"env {env}: an episode raised {one_line(exc)}")
        problems += task.own_checks()
    finally:
        task.close()
    return list(dict.fromkeys(problems))  # each problem once, in the order found


def _check_episode(
    task: Task,
    genome: Any,
    env: int,
    seed: int,
    g: int,
    rng: np.random.Generator,
    envs: list[int],
    hmax: list[float],
    k: int,
) -> list[str]:
    problems: list[str] = []
    try:
        first, extra = run_one(task, genome, env, seed, g)
    except BrokenEpisode as exc:
        return [str(exc).split(": ", 1)[-1]]
    for j, h in enumerate(first):
        if len(h) != k:
            problems.append(f"env {env} step {j}: {len(h)} values for {k} objectives")
            break
        bad = [i for i in range(k) if not (h[i] <= hmax[i] + 1e-12)]
        if bad or any(not math.isfinite(x) for x in h):
            problems.append(f"env {env} step {j}: {h} exceeds hmax {hmax} or is not finite")
            break
    # another episode in between: the next one must not depend on it
    run_one(task, task.random_genome(rng), envs[len(envs) // 2], seed, 10_000 + g)
    again, extra_again = run_one(task, genome, env, seed, g)
    if again != first:
        problems.append(f"env {env}: the same genome and generator gave other values")
    if not _same(extra, extra_again):
        problems.append(f"env {env}: the same genome gave other episode extras")
    if problems:  # a nondeterministic episode would fail the encoding check too, wrongly
        return problems
    twice, _ = run_one(task, task.decode_genome(task.encode_genome(genome)), env, seed, g)
    if twice != first:
        problems.append("a genome does not survive encode_genome/decode_genome")
    return problems


def _same(a: object, b: object) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[x], b[x]) for x in a)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b
