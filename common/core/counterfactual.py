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
from evo_iupg.common.core.bound import accumulation_guard
from evo_iupg.common.core.dominance import STRICT, any_dominates, dominates
from evo_iupg.common.core.jobs import Job
from evo_iupg.common.core.task import Task

HINDSIGHT = "hindsight"
FLOOR = "floor"


def first_dominated_in_order(
    task: Task,
    job: Job,
    order: Sequence[int],
    recorded: Mapping[int, Sequence[Sequence[float]]],
    extras: Mapping[int, Any],
    arrivals: Sequence[tuple[int, np.ndarray]],
) -> tuple[int, int] | None:
    """Where the evaluator's bound would first have been dominated had ``job`` visited its
    environments in ``order``: the evaluator's own float operations, vectorised.

    At step ``j`` of the environment at position ``p`` the hot loop's bound is
    ``(C_pk + (S_pjk + (t - j) Hmax_k) / t) / e``: ``S`` a running sum (``cumsum`` adds in the
    same sequence, so every float is the one the loop computes) and ``C_p`` the other
    environments' rows summed in training-set order (``add.accumulate`` is sequential too; the
    current environment adds an exact 0.0). Then the quick reject, the unguarded test, and the
    guard at the candidate steps only, as in :mod:`.evaluator`. The bar in force at the ``g``-th
    step overall is the newest that had arrived by then.
    """
    hmax = np.array([float(h) for h in task.hmax])
    abs_hmax = np.abs(hmax)
    n_obj, t, e = len(hmax), task.steps_per_env, len(job.training_set)
    n = len(order)
    ops = t + e + 6
    # every environment's contributions in this order's context (coupled objectives differ)
    if task.couples_environments:
        done_extras = dict(job.known_extras)
        h = np.empty((n, t, n_obj))
        for p, env in enumerate(order):
            steps = task.replay_contributions(
                env, recorded[env], extras.get(env), job.training_set, done_extras
            )
            h[p] = np.asarray(steps, dtype=np.float64).reshape(t, n_obj)
            if env in extras:
                done_extras[env] = extras[env]
    else:
        h = np.asarray([recorded[env] for env in order], dtype=np.float64).reshape(n, t, n_obj)
    sums = np.cumsum(h, axis=1)  # (n, t, K)
    finished = sums[:, -1, :] / t  # env_value of each environment, by position
    # rows[p, i]: what training environment i contributes to C while position p runs: its
    # known value, its value once finished before p, Hmax while still to come, 0.0 (exact)
    # while it runs itself
    position = {env: p for p, env in enumerate(order)}
    simulated = np.array([env not in job.known for env in job.training_set])
    pos = np.array([position.get(env, -1) for env in job.training_set])
    known = np.array(
        [job.known.get(env, hmax) for env in job.training_set], dtype=np.float64
    ).reshape(e, n_obj)
    running = np.arange(n)[:, None]
    before = simulated[None, :] & (pos[None, :] < running)  # (n, e)
    current = simulated[None, :] & (pos[None, :] == running)
    later = simulated[None, :] & (pos[None, :] > running)
    done_rows = finished[np.clip(pos, 0, None)][None, :, :]  # (1, e, K) by training env
    rows = np.where(before[:, :, None], done_rows, known[None, :, :])
    rows = np.where(later[:, :, None], hmax, rows)
    rows = np.where(current[:, :, None], 0.0, rows)
    sizes = np.abs(rows)
    const = np.add.accumulate(rows, axis=1)[:, -1, :]  # (n, K), sequential as the loop adds
    const_size = np.add.accumulate(sizes, axis=1)[:, -1, :]
    remaining = (t - np.arange(1, t + 1))[None, :, None]
    u = (const[:, None, :] + (sums + remaining * hmax) / t) / e  # (n, t, K)
    flat = u.reshape(n * t, n_obj)
    # the bar in force at each step overall (1-based global step g = p t + j + 1)
    versions = [(0, np.asarray(job.bar, dtype=np.float64).reshape(-1, n_obj))]
    versions += [(g, np.asarray(r, dtype=np.float64).reshape(-1, n_obj)) for g, r in arrivals]
    g = np.arange(1, n * t + 1)
    starts = np.array([start for start, _ in versions])
    which = np.searchsorted(starts, g, side="right") - 1
    candidates = np.zeros(n * t, dtype=bool)
    for v, (_, bar) in enumerate(versions):
        at = which == v
        if not bar.shape[0] or not at.any():
            continue
        col_max = bar.max(axis=0)
        may = (
            np.all(flat < col_max, axis=1)
            if job.rule == STRICT
            else np.all(flat <= col_max, axis=1)
        )
        unguarded = dominates(bar[None, :, :], flat[:, None, :], job.rule).any(axis=1)
        candidates |= at & may & unguarded
    for index in np.flatnonzero(candidates):
        p, j = divmod(int(index), t)
        size = (const_size[p] + (np.abs(sums[p, j]) + (t - j - 1) * abs_hmax) / t) / e
        guarded = np.array(
            [
                float(x) + accumulation_guard(float(m), ops)
                for x, m in zip(u[p, j], size, strict=True)
            ]
        )
        if any_dominates(versions[which[index]][1], guarded, job.rule):
            return p, j + 1
    return None


def floor_steps(
    steps: Mapping[int, Sequence[Sequence[float]]],
    known: Mapping[int, Sequence[float]],
    bars: Sequence[np.ndarray],
    hmax: Sequence[float],
    t: int,
    n_training: int,
    rule: str = STRICT,
) -> int:
    """The fewest single steps, from any environments in any order, after which some row of
    some bar could dominate the bound (rounding guard left out: only a lower limit is wanted).

    The bound is ``u_k = (K_k + n Hmax_k - L_k / t) / e`` with ``K_k`` the known environments'
    values, ``n`` the simulated ones and ``L_k`` the summed losses ``Hmax_k - h`` of the steps
    done; row ``b`` dominates once ``L_k`` exceeds ``need_k = t (K_k + n Hmax_k - e b_k)`` in
    every objective (or reaches it, under ``pareto``). The largest losses first give, per
    objective, the fewest steps; the most demanding objective decides for a row.
    """
    n = len(steps)
    total = n * t
    if total == 0:
        return 0
    h = np.array([s for env in steps for s in steps[env]], dtype=np.float64)  # (n t) x K
    hmax_arr = np.asarray(hmax, dtype=np.float64)
    losses = np.sort(hmax_arr[None, :] - h, axis=0)[::-1]  # each objective's largest first
    reach = np.cumsum(losses, axis=0)  # reach[m - 1, k]: the m largest losses of objective k
    known_sum = (
        np.sum([np.asarray(v, dtype=np.float64) for v in known.values()], axis=0)
        if known
        else np.zeros_like(hmax_arr)
    )
    best = total
    for bar in bars:
        for row in np.asarray(bar, dtype=np.float64).reshape(-1, len(hmax_arr)):
            need = t * (known_sum + n * hmax_arr - n_training * row)
            fewest = 1
            for k in range(len(hmax_arr)):
                ok = reach[:, k] > need[k] if rule == STRICT else reach[:, k] >= need[k]
                if not ok.any():
                    fewest = total
                    break
                fewest = max(fewest, int(np.argmax(ok)) + 1)
            best = min(best, fewest)
    return best
