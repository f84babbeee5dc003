"""``evo bench TASK``: the evaluator's per-step cost against raw physics stepping.

Raw: the task's world rebuilt for each episode (as every evaluation does, and timed on both
sides), fixed motor targets, then ``steps_per_env`` control steps of bare ``stepSimulation``
(the same substeps and solver settings). Evaluator:
:func:`worker.evaluator.evaluate` on the same number of steps with everything a real job does
per step — sensors, CTRNN, motors, bound update and the dominance check against a front of
realistic size whose members never dominate (so no evaluation is cut short).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from evo_iupg.common.core.jobs import Job, Stopping
from evo_iupg.common.core.rng import master_rng
from evo_iupg.common.core.task import Task
from evo_iupg.common.tasks.bullet import p


def raw_steps_per_s(task: Any, episodes: int, env_id: int = 0) -> float:
    """Bare stepping of the task's robot (a random body where it evolves) with fixed motor
    targets, the same physics settings and the same rebuild per episode."""
    rng = master_rng(1)
    total, elapsed = 0, 0.0
    for _ in range(episodes):
        genome = task.random_genome(rng)
        t0 = time.perf_counter()  # the rebuild counts on both sides: evaluations include it
        robot = task.build(env_id, genome=genome)[0]
        cid = task.sim.cid
        joints = list(range(p.getNumJoints(robot, physicsClientId=cid)))
        p.setJointMotorControlArray(
            robot,
            joints,
            p.POSITION_CONTROL,
            targetPositions=[0.1] * len(joints),
            forces=task.motor_forces(),
            physicsClientId=cid,
        )
        for _ in range(task.steps_per_env):
            p.stepSimulation(physicsClientId=cid)
        elapsed += time.perf_counter() - t0
        total += task.steps_per_env
    return total / elapsed


def evaluator_steps_per_s(task: Task, episodes: int, front_size: int = 20) -> tuple[float, float]:
    """The evaluator's full per-step loop, one environment per job.

    Returns (steps/s of the whole loop, steps/s of the stepSimulation calls inside it): the
    second is raw physics of the very same motion, measured by timing each physics call.
    """
    from evo_iupg.common.core.evaluator import evaluate

    rng = master_rng(0)
    n_obj = len(task.objectives)
    # a realistic front: members spread below the reachable maximum, never dominating u
    bar = rng.uniform(0.0, 0.3, size=(front_size, n_obj))
    total, elapsed = 0, 0.0
    task.sim.physics_s = 0.0  # the task's own stepping call times itself from now on
    try:
        for i in range(episodes):
            job = Job(i, i, task.random_genome(rng), 0, 0, (0,), (0,), bar=bar)
            result = evaluate(task, job, 0, Stopping.parse("both"))
            total += result.steps_simulated
            elapsed += result.wall_s
        in_physics = task.sim.physics_s
    finally:
        task.sim.physics_s = None
    return total / elapsed, total / in_physics


def order_accounting_overhead(task: Task, episodes: int, front_size: int = 20) -> float:
    """Extra evaluator time of a run without stopping for the exact cost of every order
    (four orders replayed, hindsight, floor), as a fraction of the evaluation itself."""
    from evo_iupg.common.core.evaluator import evaluate
    from evo_iupg.common.core.ordering import ORDER_NAMES

    rng = master_rng(2)
    n_obj = len(task.objectives)
    bar = rng.uniform(0.0, 0.3, size=(front_size, n_obj))
    envs = (2, 1, 0)
    orders = {name: envs[i:] + envs[:i] for i, name in enumerate((*ORDER_NAMES, "x")[:4])}
    plain = accounted = 0.0
    none = Stopping.parse("none")
    evaluate(task, Job(0, 10**6, task.random_genome(rng), 0, 0, envs, (0, 1, 2)), 0, none)  # warm
    for i in range(episodes):
        genome = task.random_genome(rng)
        for with_orders in (i % 2 == 0, i % 2 == 1):  # alternate which goes first
            job = Job(i, i, genome, 0, 0, envs, (0, 1, 2), bar=bar)
            if with_orders:
                job.orders = orders
            wall = evaluate(task, job, 0, none).wall_s
            if with_orders:
                accounted += wall
            else:
                plain += wall
    return accounted / plain - 1.0


def bench(task: Task, episodes: int = 10) -> dict[str, float]:
    """``cost_ratio``: evaluator against bare stepping with fixed targets (the issue's
    definition); ``overhead_ratio``: against the physics of the same motion inside it."""
    raw, full, same_motion = [], [], []
    for _ in range(3):  # interleaved to share the machine's noise
        raw.append(raw_steps_per_s(task, max(1, episodes // 3)))
        f, phys = evaluator_steps_per_s(task, max(1, episodes // 3))
        full.append(f)
        same_motion.append(phys)
    r, f, m = (float(np.median(x)) for x in (raw, full, same_motion))
    return {
        "raw_steps_per_s": r,
        "evaluator_steps_per_s": f,
        "cost_ratio": r / f,
        "same_motion_physics_steps_per_s": m,
        "overhead_ratio": m / f,
        "order_accounting_overhead": order_accounting_overhead(task, max(4, episodes // 2)),
    }
