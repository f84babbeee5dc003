"""What a master sends a worker and what comes back (the wire messages' payloads).

A job is self-contained: the worker needs no state beyond the task, so any worker can take any
job, and a requeued job evaluates identically elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

STOP_WITHIN = "within"  # stopped during an environment (after a step)
STOP_BETWEEN = "between"  # stopped at an environment boundary


#: each stopping variant's name and its (within, between) checks
_VARIANTS = {
    "both": (True, True),
    "within": (True, False),
    "between": (False, True),
    "none": (False, False),
}
STOPPING_NAMES = tuple(_VARIANTS)  # the variants a run can be given


@dataclass(frozen=True)
class Stopping:
    """Which early-stopping checks act (the paper's WS x BS variants)."""

    within: bool
    between: bool

    @classmethod
    def parse(cls, name: str) -> Stopping:
        if name not in _VARIANTS:
            raise ValueError(f"unknown stopping mode {name!r}")
        return cls(*_VARIANTS[name])

    @property
    def name(self) -> str:
        return next(n for n, checks in _VARIANTS.items() if checks == (self.within, self.between))

    @property
    def variant(self) -> str:
        return f"ws{int(self.within)}bs{int(self.between)}"


@dataclass
class Job:
    job_id: int
    genome_id: int
    genome: Any
    epoch: int
    base: int
    #: environments to simulate, in evaluation order (most recently added first)
    envs: tuple[int, ...]
    #: the whole training set the fitness is averaged over (envs plus known ones)
    training_set: tuple[int, ...]
    #: per-environment values already known for this genome (front re-evaluation)
    known: dict[int, list[float]] = field(default_factory=dict)
    #: extras (e.g. traces) of the known environments, for objectives that couple them
    known_extras: dict[int, Any] = field(default_factory=dict)
    #: bar set: F x K fitness rows that stop the candidate when one dominates its bound
    bar: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    stoppable: bool = True
    attempt: int = 0
    kind: str = "child"  # "init", "child", "reeval"
    #: version of the front the bar was taken from: only newer fronts may replace it
    front_version: int = -1
    #: which master incarnation issued the job (a resumed master ignores its predecessor's)
    issuer: str = ""
    #: the run's dominance rule ("strict" or "pareto", see :mod:`~.dominance`)
    rule: str = "strict"
    #: orders whose exact cost to account for (a run without stopping): name -> order of envs
    orders: dict[str, tuple[int, ...]] = field(default_factory=dict)
    #: earlier attempts given up for lost (requeued): should one's result still come before
    #: another attempt's, it answers the job (the master's own, never sent)
    lost: tuple[int, ...] = ()


@dataclass(frozen=True)
class StopRecord:
    env: int
    step: int  # steps simulated in ``env`` when stopped
    reason: str  # STOP_WITHIN or STOP_BETWEEN
    bound: list[float]


@dataclass
class Result:
    job_id: int
    attempt: int
    genome_id: int
    epoch: int
    base: int
    envs: tuple[int, ...]
    #: per-environment values v_i of every environment simulated to the end
    values: dict[int, list[float]]
    #: steps simulated per environment (every env in ``envs`` that was started)
    steps: dict[int, int]
    stopped: StopRecord | None
    #: (position in ``envs``, steps into that env) where the bound first became dominated;
    #: recorded whatever the stopping mode, it gives the exact cost of all four variants
    first_dominated: tuple[int, int] | None
    steps_per_env: int
    extras: dict[int, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    cpu_s: float = 0.0
    worker: str = "local"
    issuer: str = ""
    #: what ws1bs1 would have simulated under each of the job's orders, plus hindsight and floor
    steps_by_order: dict[str, int] = field(default_factory=dict)
    #: per environment started, the steps the simulator took (``Task.simulated_steps``): fewer
    #: than ``steps`` where an episode ended early and its horizon was filled without stepping
    sim_steps: dict[int, int] = field(default_factory=dict)

    @property
    def steps_simulated(self) -> int:
        return sum(self.steps.values())
