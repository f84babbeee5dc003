"""Evaluate one genome over its environments with within and/or between stopping (Alg. 1).

This is the one episode loop of the system: the serial driver, the worker, ``evo replay`` and
the task contract check all run it (the last two with stopping off and a per-step hook).

The bound is kept incrementally in the hot loop: during environment ``i`` only its own partial
sums change, so with ``C_k`` the summed per-environment bounds of every other environment,

    u_k = (C_k + (S_ik + (t - s_i) * Hmax_k) / t) / e

costs a few float operations per objective and step. A cheap test rejects most steps: no bar
row can dominate ``u`` if ``u_k`` reaches the bar's column maximum in some k. Only past that
test is the rounding guard (:func:`~evo_iupg.common.core.bound.accumulation_guard`, sized from
the magnitudes this very bound accumulates) added and the bar tested with the one dominance
function. Everything recorded (a stopped candidate's bound, the final values) is recomputed
with the canonical functions of :mod:`evo_iupg.common.core.bound`.

Domination is sticky (the bound never rises and, within an epoch, the bar only grows), so once
the bound is dominated no further checks are made.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from functools import reduce
from operator import add

import numpy as np
from evo_iupg.common.core.accounting import variant_steps
from evo_iupg.common.core.bound import (
    accumulation_guard,
    bound_from_known,
    capped,
    env_bound,
    env_value,
    fitness_ceiling,
    start_bound,
)
from evo_iupg.common.core.counterfactual import (
    FLOOR,
    HINDSIGHT,
    first_dominated_in_orders,
    floor_steps,
)
from evo_iupg.common.core.dominance import STRICT, any_dominates
from evo_iupg.common.core.jobs import (
    STOP_BETWEEN,
    STOP_WITHIN,
    Job,
    Result,
    Stopping,
    StopRecord,
)
from evo_iupg.common.core.ordering import ascending_order
from evo_iupg.common.core.rng import DeferredGenerator
from evo_iupg.common.core.task import Task

BarSource = Callable[[], np.ndarray | None]
#: called after every step with (environment, that step's objective contributions)
StepHook = Callable[[int, Sequence[float]], None]


class BrokenEpisode(RuntimeError):
    """A task's episode broke the contract: it yielded more or fewer than ``steps_per_env``
    steps, another number of values than the task has objectives (checked at its first step),
    or a value above its objective's ``hmax`` or NaN (checked at every step: the bound is
    only an upper bound if none is); or (the gym task) its environment returned what its
    declared spaces do not allow."""


class _Bar:
    """The bar set with, per objective, the value from which the quick reject may say no."""

    def __init__(
        self, rows: np.ndarray, n_objectives: int, rule: str, ceiling: Sequence[float]
    ) -> None:
        rows = np.asarray(rows, dtype=np.float64)
        if rows.size == 0:
            rows = np.zeros((0, n_objectives))
        self.rows = rows
        self.rule = rule
        self.strict = rule == STRICT
        self.count = rows.shape[0]
        col_max = [float(x) for x in rows.max(axis=0)] if self.count else [math.inf] * n_objectives
        # the tested point is min(u, ceiling): it reaches a column's maximum m only if u does
        # and the ceiling does too, so a column whose maximum lies above the ceiling never
        # rejects (that is no extra work per step)
        self.reject_at = [
            m if (c >= m if self.strict else c > m) else math.inf
            for m, c in zip(col_max, ceiling, strict=True)
        ]

    def may_dominate(self, u: list[float]) -> bool:
        """The quick reject: False proves no row dominates ``min(u + guard, ceiling)`` for any
        guard >= 0."""
        if not self.count:
            return False
        if self.strict:  # a row must exceed min(u_k + guard_k, c_k) >= min(u_k, c_k) in every k
            for uk, mk in zip(u, self.reject_at, strict=True):
                if uk >= mk:
                    return False
        else:
            for uk, mk in zip(u, self.reject_at, strict=True):
                if uk > mk:
                    return False
        return True

    def dominates(self, u: np.ndarray) -> bool:
        return any_dominates(self.rows, u, self.rule)


class _OtherEnvs:
    """``C_k`` and its magnitude: per objective, the summed bounds of every training
    environment but the one being simulated (known values, finished values, the partial bounds
    of environments cut short, ``Hmax`` for those still queued).

    The terms are kept per objective in training-set order, and one changes only when its
    environment settles, so each sum is a C-level ``reduce`` over a column instead of a
    Python loop over the training set that works every term out afresh per environment (O(E^2)
    Python per job: a third of a stopped symreg job at 30 points). The sums are the loop's, bit
    for bit: from 0.0, in training-set order, the excluded term skipped.
    """

    def __init__(self, job: Job, start: list[float], abs_hmax: list[float]) -> None:
        queued = set(job.envs)
        self.position = {env: i for i, env in enumerate(job.training_set)}
        rows: list[list[float]] = []
        sizes: list[list[float]] = []
        for env in job.training_set:
            if env in job.known:
                rows.append([float(x) for x in job.known[env]])
                sizes.append([abs(x) for x in rows[-1]])
            elif env in queued:  # at its start bound; sized at |Hmax|: its future rounds
                rows.append(start)
                sizes.append(abs_hmax)
            else:
                raise ValueError(f"job {job.job_id}: environment {env} neither known nor queued")
        self.terms = [list(column) for column in zip(*rows, strict=True)]
        self.sizes = [list(column) for column in zip(*sizes, strict=True)]
        self.known = job.known

    def excluding(self, current: int) -> tuple[list[float], list[float]]:
        i = self.position[current]
        return (
            [reduce(add, column[i + 1 :], reduce(add, column[:i], 0.0)) for column in self.terms],
            [reduce(add, column[i + 1 :], reduce(add, column[:i], 0.0)) for column in self.sizes],
        )

    def settle(self, env: int, row: list[float], size: list[float]) -> None:
        """``env`` is finished or cut short: from now on it counts with ``row``."""
        if env in self.known:  # a known environment always counts with its known values
            return
        i = self.position[env]
        for column, x in zip(self.terms, row, strict=True):
            column[i] = x
        for column, x in zip(self.sizes, size, strict=True):
            column[i] = x


class _NoOtherEnvs:
    """A training set of one environment: every sum is over nothing (0.0), at no cost per
    job (the single-environment tasks' jobs are the cheapest, and a bench's probe)."""

    def __init__(self, n_obj: int) -> None:
        self.zeros = [0.0] * n_obj

    def excluding(self, current: int) -> tuple[list[float], list[float]]:
        return self.zeros, self.zeros

    def settle(self, env: int, row: list[float], size: list[float]) -> None:
        pass


def evaluate(
    task: Task,
    job: Job,
    seed: int,
    stopping: Stopping,
    bar_source: BarSource | None = None,
    worker: str = "local",
    on_step: StepHook | None = None,
) -> Result:
    """Run ``job`` and return full per-environment values or a stop record.

    ``bar_source`` (optional) is polled after every step for a fresher bar set (the live front
    of the job's epoch); it returns ``None`` when nothing changed. ``on_step`` (optional) is
    called after every step whatever happens (the worker's heartbeat, replay's frames).
    """
    # the evaluating thread's CPU: the process clock sums every thread, the transport's too,
    # and a read of it costs 50-100 us while they run (twice per job)
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    hmax = [float(h) for h in task.hmax]
    abs_hmax = [abs(h) for h in hmax]
    n_obj = len(hmax)
    t = task.steps_per_env
    e = len(job.training_set)
    ops = t + e + 6  # roundings any term of the bound passes through (docs/design.md)
    caps = task.caps  # None: no objective capped (the hot loop then takes no min at all)
    cap = list(caps) if caps is not None else [math.inf] * n_obj
    ceiling = fitness_ceiling(hmax, t, caps)  # no final fitness exceeds it: the guard stops there
    bar = _Bar(job.bar if job.stoppable else np.zeros((0, n_obj)), n_obj, job.rule, ceiling)
    if not job.stoppable:
        bar_source = None  # re-evaluations of front members must never be cut short

    values: dict[int, list[float]] = {}
    partial: dict[int, tuple[list[float], int]] = {}
    steps: dict[int, int] = {}
    sim_steps: dict[int, int] = {}
    extras: dict = {}
    stopped: StopRecord | None = None
    first_dominated: tuple[int, int] | None = None
    queued = set(job.envs)
    # counterfactual orders: every step kept (this evaluation's environments only), every
    # fresher bar with the step it arrived at, and the live front polled to the end
    record = bool(job.orders) and job.stoppable and not (stopping.within or stopping.between)
    recorded: dict[int, list[tuple[float, ...]]] = {}
    arrivals: list[tuple[int, np.ndarray]] = []
    polls = 0

    watched = bar_source is not None  # a live front may still arrive
    start = [start_bound(h, c) for h, c in zip(hmax, cap, strict=True)]
    others = _OtherEnvs(job, start, abs_hmax) if e > 1 else _NoOtherEnvs(n_obj)
    for position, env in enumerate(job.envs):
        const, const_size = others.excluding(env)
        sums = [0.0] * n_obj
        done = 0

        done_extras = {**job.known_extras, **extras}
        trace = recorded.setdefault(env, []) if record else None
        rng = DeferredGenerator(seed, job.genome_id, env)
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
                done += 1
                if done > t:
                    raise BrokenEpisode(
                        f"task {task.name}: episode in environment {env} yielded more than "
                        f"steps_per_env = {t} steps"
                    )
                if done == 1 and len(h) != n_obj:  # more would be dropped, fewer miscounted
                    raise BrokenEpisode(
                        f"task {task.name}: a step in environment {env} yielded {len(h)} "
                        f"values for {n_obj} objectives"
                    )
                for k in range(n_obj):
                    x = h[k]
                    if not x <= hmax[k]:  # above hmax (or NaN) the bound would not be one
                        raise BrokenEpisode(
                            f"task {task.name}: step {done} in environment {env} yielded "
                            f"{float(x)!r} for objective {k}: it exceeds hmax {hmax[k]!r} "
                            "or is not a number"
                        )
                    sums[k] += x
                if on_step is not None:
                    on_step(env, h)
                if trace is not None:
                    trace.append(tuple(h))
                if bar_source is not None and (first_dominated is None or record):
                    polls += 1
                    fresher = bar_source()
                    if fresher is not None:
                        bar = _Bar(fresher, n_obj, job.rule, ceiling)
                        if record:
                            arrivals.append((polls, bar.rows))
                if first_dominated is None and (watched or bar.count):
                    remaining = t - done
                    if caps is None:
                        u = [
                            (const[k] + (sums[k] + remaining * hmax[k]) / t) / e
                            for k in range(n_obj)
                        ]
                    else:  # this environment's bound no higher than its cap
                        u = [
                            (const[k] + min((sums[k] + remaining * hmax[k]) / t, cap[k])) / e
                            for k in range(n_obj)
                        ]
                    # without the guard first: a guarded domination implies an unguarded one,
                    # so the guard is only worked out at the (one) step that may stop
                    if bar.may_dominate(u) and bar.dominates(np.minimum(u, ceiling)):
                        magnitude = current_magnitude(sums, remaining, t, hmax, abs_hmax, caps)
                        guarded = np.minimum(
                            [
                                uk + accumulation_guard((const_size[k] + magnitude[k]) / e, ops)
                                for k, uk in enumerate(u)
                            ],
                            ceiling,
                        )
                        if bar.dominates(guarded):
                            first_dominated = (position, done)
                if first_dominated is not None and stopping.within and done < t:
                    break
        finally:
            episode.close()
        steps[env] = done
        sim_steps[env] = task.simulated_steps(env, done)
        if finished and done == t:
            values[env] = [env_value(s, t, c) for s, c in zip(sums, cap, strict=True)]
            others.settle(env, values[env], [abs(x) for x in values[env]])
        else:
            if finished:
                raise BrokenEpisode(
                    f"task {task.name}: episode in environment {env} yielded {done} steps, "
                    f"steps_per_env is {t}"
                )
            partial[env] = (sums, done)
            others.settle(
                env,
                [env_bound(s, done, t, h, c) for s, h, c in zip(sums, hmax, cap, strict=True)],
                current_magnitude(sums, t - done, t, hmax, abs_hmax, caps),
            )
            if stopped is None:
                stopped = StopRecord(env=env, step=done, reason=STOP_WITHIN, bound=[])
        if first_dominated is not None and stopping.between and position + 1 < len(job.envs):
            if stopped is None:
                stopped = StopRecord(env=env, step=done, reason=STOP_BETWEEN, bound=[])
            break

    if stopped is not None:
        u = bound_from_known({**job.known, **values}, partial, job.training_set, t, hmax, caps)
        stopped = StopRecord(stopped.env, stopped.step, stopped.reason, [float(x) for x in u])
    else:
        # exact per-environment values: coupled objectives are re-attributed, and known
        # environments whose values change with the training set come back corrected
        exact = task.finish_values(
            {**job.known, **values}, {**job.known_extras, **extras}, job.training_set
        )
        if caps is not None:  # a re-attributed value is capped as every other (idempotent)
            exact = {i: capped(v, caps) for i, v in exact.items()}
        values = {i: v for i, v in exact.items() if i in queued or v != job.known.get(i)}
    by_order = (
        costs_by_order(task, job, recorded, {**job.known_extras, **extras}, arrivals, values)
        if record and stopped is None
        else {}
    )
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
        cpu_s=time.thread_time() - cpu0,
        worker=worker,
        issuer=job.issuer,
        steps_by_order=by_order,
        sim_steps=sim_steps,
    )


def costs_by_order(
    task: Task,
    job: Job,
    recorded: dict[int, list[tuple[float, ...]]],
    extras: dict,
    arrivals: list[tuple[int, np.ndarray]],
    values: dict[int, list[float]],
) -> dict[str, int]:
    """What ws1bs1 would have simulated under each of ``job.orders``, under ``hindsight`` and
    at the ``floor`` (:mod:`evo_iupg.common.core.counterfactual`)."""
    t, n = task.steps_per_env, len(job.envs)
    # hindsight's order: the candidate's own environments, weakest first
    own = tuple(ascending_order(job.envs[::-1], {env: values[env] for env in job.envs}))
    orders = list(dict.fromkeys([*(tuple(o) for o in job.orders.values()), own]))  # each once
    where = first_dominated_in_orders(task, job, orders, recorded, extras, arrivals)
    cost = {order: variant_steps(n, t, w)["ws1bs1"] for order, w in zip(orders, where, strict=True)}
    costs = {name: cost[tuple(order)] for name, order in job.orders.items()}
    costs[HINDSIGHT] = min(cost.values())
    bars = [job.bar, *(rows for _, rows in arrivals)]
    costs[FLOOR] = floor_steps(
        recorded, job.known, bars, task.hmax, t, len(job.training_set), job.rule, task.caps
    )
    return costs


def current_magnitude(
    sums: Sequence[float],
    remaining: int,
    t: int,
    hmax: Sequence[float],
    abs_hmax: Sequence[float],
    caps: Sequence[float] | None,
) -> list[float]:
    """Per objective, the magnitude the rounding guard sizes the current environment's term
    by: ``(|S| + r |Hmax|) / t``, the same expression on absolute values. A capped term
    ``min(x, cap)`` errs no more than ``x`` does (``min`` is exact and 1-Lipschitz), but the
    sum it enters rounds relative to its own size, so the larger of the two is taken
    (docs/design.md, "The rounding guard")."""
    size = [(abs(s) + remaining * a) / t for s, a in zip(sums, abs_hmax, strict=True)]
    if caps is None:
        return size
    return [
        max(m, abs(min((s + remaining * h) / t, c)))
        for m, s, h, c in zip(size, sums, hmax, caps, strict=True)
    ]
