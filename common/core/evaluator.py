"""Evaluate one genome over its environments with within and/or between stopping (Alg. 1).

The bound is kept incrementally in the hot loop: during environment ``i`` only its own partial
sums change, so with ``C_k`` the summed per-environment bounds of every other environment,

    u_k = (C_k + (S_ik + (t - s_i) * Hmax_k) / t) / e

costs a few float operations per objective and step. A cheap test rejects most steps: a bar
member can dominate ``u`` only if ``u_k`` is below the bar's column maximum in *every* k.
Everything recorded (a stopped candidate's bound, the final values) is recomputed with the
canonical functions of :mod:`common.bound`, and the rounding guard keeps the incremental
arithmetic on the safe side.

Domination is sticky (the bound never rises and, within an epoch, the bar only grows), so once
the bound is dominated no further checks are made.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from evo_iupg.common.core.bound import bound_from_known, env_bound, env_value, rounding_guard
from evo_iupg.common.core.jobs import STOP_BETWEEN, STOP_WITHIN, Job, Result, Stopping, StopRecord
from evo_iupg.common.core.rng import evaluation_rng
from evo_iupg.common.core.task import Task

BarSource = Callable[[], np.ndarray | None]


class _Bar:
    """The bar set with the precomputed column maxima for the quick reject."""

    def __init__(self, rows: np.ndarray, n_objectives: int) -> None:
        rows = np.asarray(rows, dtype=np.float64)
        if rows.size == 0:
            rows = np.zeros((0, n_objectives))
        self.rows = rows
        self.count = rows.shape[0]
        if self.count:
            col_max = rows.max(axis=0)
            self.guard = [rounding_guard(float(x)) for x in col_max]
            # u_k + guard_k >= col_max_k for some k  =>  nobody dominates u
            self.reject = [float(m) - g for m, g in zip(col_max, self.guard, strict=True)]
        else:
            self.guard = [0.0] * n_objectives
            self.reject = [-np.inf] * n_objectives

    def dominates(self, u: list[float]) -> bool:
        if not self.rows.shape[0]:
            return False
        for uk, rk in zip(u, self.reject, strict=True):
            if uk >= rk:
                return False
        guarded = np.array(u) + np.array(self.guard)
        return bool(np.any(np.all(self.rows > guarded, axis=1)))


def evaluate(
    task: Task,
    job: Job,
    seed: int,
    stopping: Stopping,
    bar_source: BarSource | None = None,
    worker: str = "local",
    on_step: Callable[[], None] | None = None,
) -> Result:
    """Run ``job`` and return full per-environment values or a stop record.

    ``bar_source`` (optional) is polled after every step for a fresher bar set (the live front
    of the job's epoch); it returns ``None`` when nothing changed. ``on_step`` (optional) is
    called after every step whatever happens (the worker's heartbeat).
    """
    wall0, cpu0 = time.perf_counter(), time.process_time()
    hmax = [float(h) for h in task.hmax]
    n_obj = len(hmax)
    t = task.steps_per_env
    e = len(job.training_set)
    bar = _Bar(job.bar if job.stoppable else np.zeros((0, n_obj)), n_obj)
    if not job.stoppable:
        bar_source = None  # re-evaluations of front members must never be cut short

    values: dict[int, list[float]] = {}
    partial: dict[int, tuple[list[float], int]] = {}
    steps: dict[int, int] = {}
    extras: dict = {}
    stopped: StopRecord | None = None
    first_dominated: tuple[int, int] | None = None
    in_order = set(job.envs)

    def other_envs_sum(current: int) -> list[float]:
        # C_k: bounds of every training environment but the current one
        total = [0.0] * n_obj
        for env in job.training_set:
            if env == current:
                continue
            if env in job.known:
                row = job.known[env]
            elif env in values:
                row = values[env]
            elif env in partial:
                sums, done = partial[env]
                row = [env_bound(s, done, t, h) for s, h in zip(sums, hmax, strict=True)]
            elif env in in_order:
                row = hmax
            else:
                raise ValueError(f"job {job.job_id}: environment {env} neither known nor queued")
            for k in range(n_obj):
                total[k] += row[k]
        return total

    watched = bar_source is not None  # a live front may still arrive
    for position, env in enumerate(job.envs):
        const = other_envs_sum(env)
        sums = [0.0] * n_obj
        done = 0
        done_extras = {**job.known_extras, **extras}
        rng = evaluation_rng(seed, job.genome_id, env)
        episode = task.episode_in(job.genome, env, rng, job.training_set, done_extras)
        finished = False
        try:
            while True:
                try:
                    h = next(episode)
                except StopIteration as end:
                    finished = True
                    if end.value is not None:
                        extras[env] = end.value
                    break
                for k in range(n_obj):
                    sums[k] += h[k]
                done += 1
                if on_step is not None:
                    on_step()
                if first_dominated is None and (watched or bar.count):
                    if bar_source is not None:
                        fresher = bar_source()
                        if fresher is not None:
                            bar = _Bar(fresher, n_obj)
                    remaining = t - done
                    u = [(const[k] + (sums[k] + remaining * hmax[k]) / t) / e for k in range(n_obj)]
                    if bar.dominates(u):
                        first_dominated = (position, done)
                if first_dominated is not None and stopping.within and done < t:
                    break
        finally:
            episode.close()
        steps[env] = done
        if done > t:
            raise RuntimeError(f"task {task.name}: episode yielded more than {t} steps")
        if finished and done == t:
            values[env] = [env_value(s, t) for s in sums]
        else:
            if finished:
                raise RuntimeError(f"task {task.name}: episode ended after {done} of {t} steps")
            partial[env] = (sums, done)
            if stopped is None:
                stopped = StopRecord(env=env, step=done, reason=STOP_WITHIN, bound=[])
        if first_dominated is not None and stopping.between and position + 1 < len(job.envs):
            if stopped is None:
                stopped = StopRecord(env=env, step=done, reason=STOP_BETWEEN, bound=[])
            break

    if stopped is not None:
        u = bound_from_known({**job.known, **values}, partial, job.training_set, t, hmax)
        stopped = StopRecord(stopped.env, stopped.step, stopped.reason, [float(x) for x in u])
    else:
        # exact per-environment values: coupled objectives are re-attributed, and known
        # environments whose values change with the training set come back corrected
        exact = task.finish_values(
            {**job.known, **values}, {**job.known_extras, **extras}, job.training_set
        )
        values = {e: v for e, v in exact.items() if e in in_order or v != job.known.get(e)}
    return Result(
        job_id=job.job_id,
        attempt=job.attempt,
        genome_id=job.genome_id,
        epoch=job.epoch,
        base=job.base,
        envs=job.envs,
        values=values,
        steps=steps,
        stopped=stopped,
        first_dominated=first_dominated,
        steps_per_env=t,
        extras=extras,
        wall_s=time.perf_counter() - wall0,
        cpu_s=time.process_time() - cpu0,
        worker=worker,
        issuer=job.issuer,
    )
