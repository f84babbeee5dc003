"""Counters and budgets shared by the search algorithms."""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from evo_iupg.common.core.accounting import VARIANTS, envs_by_variant, variant_steps
from evo_iupg.common.core.jobs import Result


@dataclass
class Counters:
    evaluations: int = 0
    stopped_evaluations: int = 0
    steps_simulated: int = 0
    discarded_results: int = 0  # results of an earlier epoch
    duplicate_results: int = 0  # unknown job id or attempt: late or duplicate
    requeued_jobs: int = 0  # in-flight jobs handed out again (worker lost, lease expired)
    void_stops: int = 0  # stops decided against a front that has since shrunk: re-evaluated
    remote_cpu_s: float = 0.0  # CPU time reported by workers in other processes
    steps_by_variant: dict[str, int] = field(default_factory=lambda: dict.fromkeys(VARIANTS, 0))
    envs_by_variant: dict[str, int] = field(default_factory=lambda: dict.fromkeys(VARIANTS, 0))

    def account(self, n_envs: int, result: Result) -> None:
        """Add a result's simulated steps and the exact cost of every stopping variant."""
        self.steps_simulated += result.steps_simulated
        if result.worker != "local":
            self.remote_cpu_s += result.cpu_s
        fd = result.first_dominated
        for name, steps in variant_steps(n_envs, result.steps_per_env, fd).items():
            self.steps_by_variant[name] += steps
        for name, n in envs_by_variant(n_envs, fd).items():
            self.envs_by_variant[name] += n


def budget_exhausted(
    budget: dict[str, float], counters: Counters, wall_s: float, cpu_s: float
) -> str:
    """The name of the first exhausted budget, or "" (a budget of 0 means none)."""
    if budget.get("evaluations") and counters.evaluations >= budget["evaluations"]:
        return "budget.evaluations"
    if budget.get("steps") and counters.steps_simulated >= budget["steps"]:
        return "budget.steps"
    if budget.get("wall_s") and wall_s >= budget["wall_s"]:
        return "budget.wall_s"
    if budget.get("cpu_s") and cpu_s >= budget["cpu_s"]:
        return "budget.cpu_s"
    return ""


class SearchClock:
    """What every search algorithm shares: its clocks, event buffer and checkpoint pickling.

    A checkpoint pickles the whole search state (population, front, epoch, RNG, counters, job
    table) without the task, which holds simulator handles and is rebuilt from the config;
    the clocks are stored as elapsed time so budgets carry on across a resume.
    """

    task: Any
    counters: Counters
    events: list[dict[str, Any]]
    _wall0: float
    _cpu0: float

    def _start_clocks(self) -> None:
        self._wall0 = time.perf_counter()
        self._cpu0 = time.process_time()

    def wall_s(self) -> float:
        return time.perf_counter() - self._wall0

    def cpu_s(self) -> float:
        """CPU seconds of this process plus those reported by remote workers."""
        return time.process_time() - self._cpu0 + self.counters.remote_cpu_s

    def drain_events(self) -> list[dict[str, Any]]:
        out, self.events = self.events, []
        return out

    def live_front(self) -> tuple[int, int, int, np.ndarray] | None:
        """(epoch, base, version, F x K matrix) of the bar workers may stop against, if any."""
        return None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("task", None)
        # this process's CPU only: the workers' share lives on in counters.remote_cpu_s
        state["_elapsed"] = (self.wall_s(), time.process_time() - self._cpu0)
        del state["_wall0"], state["_cpu0"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        wall, cpu = state.pop("_elapsed")
        self.__dict__.update(state)
        self._wall0 = time.perf_counter() - wall
        self._cpu0 = time.process_time() - cpu
        self.task = None

    def attach(self, task: Any) -> None:
        """Give a restored search its task back."""
        self.task = task


class HistoryHash:
    """A running SHA-256 over the search history, chained per record so it can be pickled
    into a checkpoint (hashlib objects cannot): digest_n = sha256(digest_{n-1} + record_n)."""

    def __init__(self) -> None:
        self._digest = hashlib.sha256().digest()

    def update(self, record: bytes) -> None:
        self._digest = hashlib.sha256(self._digest + record).digest()

    def hexdigest(self) -> str:
        return self._digest.hex()
