"""What other environment orders would have cost: exact counterfactuals from one full evaluation.

An evaluation simulated to the end (a run with ``--stopping none``) knows every step of every
environment. Recomputing the evaluator's own bound over those recorded steps in another order —
the same float operations, the same guard, the same bar as it arrived step by step — gives the
exact step
at which the bound would first have been dominated in that order, so the cost ws1bs1 would have
had. ``hindsight`` is the best order knowable only afterwards (the candidate's own environments
by ascending value, or any of the measured orders where that one is worse); ``floor`` is a
lower limit no order reaches: the fewest steps whose losses, taken in the most favourable order
of single steps from any environments, could make some bar row dominate the bound.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from evo_iupg.common.core.bound import accumulation_guard, fitness_ceiling
from evo_iupg.common.core.dominance import STRICT, any_dominates, dominates
from evo_iupg.common.core.jobs import Job
from evo_iupg.common.core.task import Task

HINDSIGHT = "hindsight"
FLOOR = "floor"


def first_dominated_in_orders(
    task: Task,
    job: Job,
    orders: Sequence[Sequence[int]],
    recorded: Mapping[int, Sequence[Sequence[float]]],
    extras: Mapping[int, Any],
    arrivals: Sequence[tuple[int, np.ndarray]],
) -> list[tuple[int, int] | None]:
    """Where the evaluator's bound would first have been dominated had ``job`` visited its
    environments in each of ``orders``: the evaluator's own float operations, vectorised over
    the orders, the environments and their steps at once.

    At step ``j`` of the environment at position ``p`` the hot loop's bound is
    ``(C_pk + (S_pjk + (t - j) Hmax_k) / t) / e``: ``S`` a running sum (``cumsum`` adds in the
    same sequence, so every float is the one the loop computes; it does not depend on the
    order) and ``C_p`` the other environments' rows summed in training-set order
    (``add.accumulate`` is sequential too; the current environment adds an exact 0.0). Then the
    quick reject, the unguarded test, and the guard at the candidate steps only, as in
    :mod:`.evaluator`. The bar in force at the ``g``-th step overall is the newest that had
    arrived by then.
    """
    hmax = np.array([float(h) for h in task.hmax])
    abs_hmax = np.abs(hmax)
    caps = task.caps
    cap = np.array(caps if caps is not None else [np.inf] * len(hmax), dtype=np.float64)
    start = np.minimum(hmax, cap)  # an environment not yet started: its start bound
    n_obj, t, e = len(hmax), task.steps_per_env, len(job.training_set)
    n_orders, n = len(orders), len(job.envs)
    if not n_orders:
        return []
    ops = t + e + 6
    # every environment's contributions in each order's context (coupled objectives differ)
    if task.couples_environments:
        h = np.empty((n_orders, n, t, n_obj))
        for o, order in enumerate(orders):
            done_extras = dict(job.known_extras)
            for p, env in enumerate(order):
                steps = task.replay_contributions(
                    env, recorded[env], extras.get(env), job.training_set, done_extras
                )
                h[o, p] = np.asarray(steps, dtype=np.float64).reshape(t, n_obj)
                if env in extras:
                    done_extras[env] = extras[env]
        sums = np.cumsum(h, axis=2)  # (O, n, t, K)
    else:
        index = {env: i for i, env in enumerate(job.envs)}
        own = np.asarray([recorded[env] for env in job.envs], dtype=np.float64)
        own_sums = np.cumsum(own.reshape(n, t, n_obj), axis=1)  # once: a sum has no order
        sums = own_sums[np.array([[index[env] for env in order] for order in orders])]
    finished = sums[:, :, -1, :] / t  # (O, n, K): env_value of each environment, by position
    if caps is not None:
        finished = np.minimum(finished, cap)
    # rows[o, p, i]: what training environment i contributes to C while position p runs in
    # order o: its known value, its value once finished before p, its start bound while still
    # to come (sized at |Hmax|, as the loop sizes it), 0.0 (exact) while it runs itself
    simulated = np.array([env not in job.known for env in job.training_set])
    at_position = [{env: p for p, env in enumerate(order)} for order in orders]
    pos = np.array([[where.get(env, -1) for env in job.training_set] for where in at_position])
    known = np.array(
        [job.known.get(env, hmax) for env in job.training_set], dtype=np.float64
    ).reshape(e, n_obj)
    running = np.arange(n)[None, :, None]  # (1, n, 1)
    placed = pos[:, None, :]  # (O, 1, e)
    before = simulated & (placed < running)  # (O, n, e)
    current = simulated & (placed == running)
    later = simulated & (placed > running)
    done_rows = np.take_along_axis(finished, np.clip(pos, 0, None)[:, :, None], axis=1)
    rows = np.where(before[..., None], done_rows[:, None, :, :], known)  # (O, n, e, K)
    sizes = np.where(later[..., None], abs_hmax, np.abs(rows))
    rows = np.where(later[..., None], start, rows)
    rows = np.where(current[..., None], 0.0, rows)
    sizes = np.where(current[..., None], 0.0, sizes)
    const = np.add.accumulate(rows, axis=2)[:, :, -1, :]  # (O, n, K), sequential as the loop
    const_size = np.add.accumulate(sizes, axis=2)[:, :, -1, :]
    remaining = (t - np.arange(1, t + 1))[None, None, :, None]
    term = (sums + remaining * hmax) / t  # (O, n, t, K): this environment's own bound
    if caps is not None:
        term = np.minimum(term, cap)
    u = (const[:, :, None, :] + term) / e
    ceiling = np.array(fitness_ceiling(hmax, t, caps))  # tested: min(u (+ guard), ceiling)
    flat = np.minimum(u, ceiling).reshape(n_orders, n * t, n_obj)
    # the bar in force at each step overall (1-based global step g = p t + j + 1)
    versions = [(0, np.asarray(job.bar, dtype=np.float64).reshape(-1, n_obj))]
    versions += [(g, np.asarray(r, dtype=np.float64).reshape(-1, n_obj)) for g, r in arrivals]
    g = np.arange(1, n * t + 1)
    starts = np.array([start for start, _ in versions])
    which = np.searchsorted(starts, g, side="right") - 1
    candidates = np.zeros((n_orders, n * t), dtype=bool)
    for v, (_, bar) in enumerate(versions):
        at = which == v
        if not bar.shape[0] or not at.any():
            continue
        col_max = bar.max(axis=0)
        may = (
            np.all(flat < col_max, axis=2)
            if job.rule == STRICT
            else np.all(flat <= col_max, axis=2)
        )
        may &= at
        o_idx, s_idx = np.nonzero(may)  # the unguarded test only where the quick one passed
        if o_idx.size:
            hit = dominates(bar[None, :, :], flat[o_idx, s_idx][:, None, :], job.rule).any(axis=1)
            candidates[o_idx[hit], s_idx[hit]] = True
    out: list[tuple[int, int] | None] = []
    for o in range(n_orders):
        found = None
        for index in np.flatnonzero(candidates[o]):
            p, j = divmod(int(index), t)
            size = (const_size[o, p] + (np.abs(sums[o, p, j]) + (t - j - 1) * abs_hmax) / t) / e
            if caps is not None:  # the larger of the term's own size and its capped value's
                size = (
                    const_size[o, p]
                    + np.maximum(
                        (np.abs(sums[o, p, j]) + (t - j - 1) * abs_hmax) / t,
                        np.abs(term[o, p, j]),
                    )
                ) / e
            guarded = np.minimum(
                [
                    float(x) + accumulation_guard(float(m), ops)
                    for x, m in zip(u[o, p, j], size, strict=True)
                ],
                ceiling,
            )
            if any_dominates(versions[which[index]][1], guarded, job.rule):
                found = (p, j + 1)
                break
        out.append(found)
    return out


def floor_steps(
    steps: Mapping[int, Sequence[Sequence[float]]],
    known: Mapping[int, Sequence[float]],
    bars: Sequence[np.ndarray],
    hmax: Sequence[float],
    t: int,
    n_training: int,
    rule: str = STRICT,
    caps: Sequence[float] | None = None,
) -> int:
    """The fewest single steps, from any environments in any order, after which some row of
    some bar could dominate the bound (rounding guard left out: only a lower limit is wanted).

    The bound is ``u_k = (K_k + n Hmax_k - L_k / t) / e`` with ``K_k`` the known environments'
    values, ``n`` the simulated ones and ``L_k`` the summed losses ``Hmax_k - h`` of the steps
    done; row ``b`` dominates once ``L_k`` exceeds ``need_k = t (K_k + n Hmax_k - e b_k)`` in
    every objective (or reaches it, under ``pareto``). The largest losses first give, per
    objective, the fewest steps; the most demanding objective decides for a row.

    With a cap ``c_k <= Hmax_k`` an environment's bound ``min(c_k, (S + r Hmax_k) / t)`` is at
    least ``c_k - sum max(0, c_k - h) / t`` over its steps done (each ``h >= c_k - max(0,
    c_k - h)`` and each step to come ``Hmax_k >= c_k``): the same count with ``c_k`` in place
    of ``Hmax_k`` is still a lower limit.
    """
    n = len(steps)
    total = n * t
    if total == 0:
        return 0
    h = np.array([s for env in steps for s in steps[env]], dtype=np.float64)  # (n t) x K
    hmax_arr = np.asarray(hmax, dtype=np.float64)
    if caps is not None:
        hmax_arr = np.minimum(hmax_arr, np.asarray(caps, dtype=np.float64))
    # losses are >= 0 by the bound's contract; clipping a rounding excess only lowers the floor
    losses = np.sort(np.maximum(hmax_arr[None, :] - h, 0.0), axis=0)[::-1]  # largest first
    reach = np.cumsum(losses, axis=0)  # reach[m - 1, k]: the m largest losses of objective k
    known_sum = (
        np.sum([np.asarray(v, dtype=np.float64) for v in known.values()], axis=0)
        if known
        else np.zeros_like(hmax_arr)
    )
    rows = [np.asarray(bar, dtype=np.float64).reshape(-1, len(hmax_arr)) for bar in bars]
    rows = [r for r in rows if r.size]
    if not rows:
        return total
    need = t * (known_sum + n * hmax_arr - n_training * np.concatenate(rows))  # R x K
    # reach[:, k] never decreases, so the first m with reach > need (>= under pareto) is a
    # sorted search; m == total means this objective never gets there
    side = "right" if rule == STRICT else "left"
    first = np.stack(
        [np.searchsorted(reach[:, k], need[:, k], side=side) for k in range(len(hmax_arr))],
        axis=1,
    )  # R x K
    fewest = np.where((first >= total).any(axis=1), total, first.max(axis=1) + 1)
    return int(fewest.min())
