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

# the contract includes how a genome travels to a worker
from evo_iupg.common.transport.wire import GENOME_ENCODING_ADVICE, genome_as_sent

_NO_STOPPING = Stopping(within=False, between=False)


def run_one(task: Task, genome: Any, env: int, seed: int, genome_id: int) -> tuple[list, Any]:
    """Every step's contributions of one full episode and its extra (what it returned)."""
    steps: list[tuple[float, ...]] = []
    job = Job(0, genome_id, genome, 0, 0, (env,), (env,), stoppable=False)
    result = evaluate(task, job, seed, _NO_STOPPING, on_step=lambda _e, h: steps.append(tuple(h)))
    return steps, result.extras.get(env)


def check_task(task: Task, genomes: int = 2, seed: int = 0) -> list[str]:
    """The problems found (empty: none) with ``genomes`` random genomes drawn from ``seed``:
    each simulated in every environment (the evaluator refuses a value above ``hmax``, NaN
    or a wrong count), its encoding round-tripped, and its episodes in the first and the
    last environment repeated (determinism, no state carried over). Closes the task."""
    problems: list[str] = []
    rng = master_rng(seed)
    envs = list(task.environments)
    if not envs:
        return ["the task declares no environments"]
    if any(o.hmax is None or not math.isfinite(o.hmax) for o in task.objectives):
        problems.append("every objective needs a finite hmax")
    try:
        for g in range(genomes):
            genome = task.random_genome(rng)
            child = task.mutate(genome, rng)
            if child is genome:
                problems.append("mutate must return a new genome, not modify its argument")
            decoded, encoding = _decoded(task, genome)
            problems += encoding
            # as replay reads them from best.json: decoded
            for kind, g_ in (("random", decoded), ("mutated", _decoded(task, child)[0])):
                if g_ is not None and (problem := _genome_problem(task, g_)):
                    problems.append(f"genome_problem refuses a {kind} genome: {problem}")
            firsts = {}
            for env in envs:
                try:
                    firsts[env] = _bounded_episode(task, genome, env, seed, g)
                    if task.algorithm == "crowding" and firsts[env][1] is None:
                        problems.append(
                            f"env {env}: the episode returned nothing: crowding's distance "
                            "compares the per-point outputs a crowding task's episode returns"
                        )
                except BrokenEpisode as exc:
                    problems.append(str(exc).split(": ", 1)[-1])
                except Exception as exc:  # the task's own code: a problem to name, not a crash
                    problems.append(f"env {env}: an episode raised {one_line(exc)}")
            for env in dict.fromkeys((envs[0], envs[-1])):
                if env in firsts:
                    problems += _check_repeat(
                        task, genome, decoded, env, seed, g, rng, envs, firsts[env]
                    )
            if envs[-1] in firsts:
                problems += _check_coupling(task, genome, envs, seed, g, firsts[envs[-1]][0])
        try:
            problems += task.own_checks()
        except Exception as exc:
            problems.append(f"the task's own checks raised {one_line(exc)}")
    finally:
        task.close()
    return list(dict.fromkeys(problems))  # each problem once, in the order found


def _genome_problem(task: Task, genome: Any) -> str:
    try:
        return task.genome_problem(genome)
    except Exception as exc:  # the task's own code
        return f"it raised {one_line(exc)}"


def _decoded(task: Task, genome: Any) -> tuple[Any, list[str]]:
    """The genome as a worker receives it (None if that fails) and the problem found."""
    try:
        return genome_as_sent(task, genome), []
    except Exception as exc:
        return None, [
            f"encode_genome/decode_genome fail on a random genome ({one_line(exc)}): "
            f"{GENOME_ENCODING_ADVICE}"
        ]


def _bounded_episode(task: Task, genome: Any, env: int, seed: int, g: int) -> tuple[list, Any]:
    steps, extra = run_one(task, genome, env, seed, g)
    if any(not math.isfinite(x) for h in steps for x in h):
        raise BrokenEpisode(f"check: env {env}: a step yielded an infinite value")
    return steps, extra


def _check_repeat(
    task: Task,
    genome: Any,
    decoded: Any,
    env: int,
    seed: int,
    g: int,
    rng: np.random.Generator,
    envs: list[int],
    first_run: tuple[list, Any],
) -> list[str]:
    """The same episode again after another one, and of the genome after an encoding round
    trip (``decoded``)."""
    first, extra = first_run
    problems: list[str] = []
    try:
        # another episode in between: the next one must not depend on it
        run_one(task, task.random_genome(rng), envs[len(envs) // 2], seed, 10_000 + g)
        again, extra_again = run_one(task, genome, env, seed, g)
        if again != first:
            # nondeterministic: an encoding check would fail too, and blame the encoding
            return [f"env {env}: the same genome and generator gave other values"]
        if not _same(extra, extra_again):
            problems.append(f"env {env}: the same genome gave other episode extras")
    except Exception as exc:
        return [*problems, f"env {env}: a repeated episode raised {one_line(exc)}"]
    if decoded is None:  # _decoded reported it
        return problems
    if run_one(task, decoded, env, seed, g)[0] != first:
        problems.append("a genome does not survive encode_genome/decode_genome")
    return problems


def _check_coupling(
    task: Task, genome: Any, envs: list[int], seed: int, g: int, alone: list
) -> list[str]:
    """An objective the task does not declare coupled (``Task.coupled_objectives``) must
    yield the same contributions in an environment whatever ran before it: its
    per-environment value is then its own, which the bound and a cap rely on. The last
    environment run after the first, against the last run alone."""
    if task.algorithm != "pareto" or len(envs) < 2:
        return []
    first, last = envs[0], envs[-1]
    after: list[tuple[float, ...]] = []

    def keep(env: int, h: Any) -> None:
        if env == last:
            after.append(tuple(h))

    job = Job(0, g, genome, 0, 0, (first, last), (first, last), stoppable=False)
    try:
        evaluate(task, job, seed, _NO_STOPPING, on_step=keep)
    except Exception as exc:
        return [f"env {last}: an episode after env {first} raised {one_line(exc)}"]
    if run_one(task, genome, last, seed, g)[0] != alone:
        return []  # not deterministic: the repeat check says so, and nothing else can be told
    coupled = set(task.coupled_objectives())
    names = [o.name for o in task.objectives]
    return [
        f"objective {k} ({names[k]}): its contributions in env {last} change when env {first} "
        "ran before it, but the task does not list it in coupled_objectives (its bound and a "
        "cap=threshold would then be wrong)"
        for k in range(len(names))
        if k not in coupled and [h[k] for h in after] != [h[k] for h in alone]
    ]


def _same(a: object, b: object) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[x], b[x]) for x in a)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b
