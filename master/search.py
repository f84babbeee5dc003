"""What every search algorithm shares: the ask/tell interface, counters, the budget, the
history hash, events and checkpoints.

A search is an ask/tell state machine (like pymoo's ``Algorithm``): :meth:`Search.ask` hands out
the next job or ``None`` when it must first hear back, :meth:`Search.tell` takes a result and
:meth:`Search.requeue` hands an in-flight job out again. Drivers (the serial loop, the Zenoh
master) know nothing else about it. The two searches: the Pareto GA with shaping
(:mod:`.pareto_ga`) and deterministic crowding (:mod:`.crowding`).
"""

from __future__ import annotations

import hashlib
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from evo_iupg.common.core.accounting import (
    VARIANTS,
    envs_by_variant,
    variant_sim_steps,
    variant_steps,
)
from evo_iupg.common.core.jobs import Job, Result

CPU_CLOCK_S = 0.01  # the run's CPU clock is read at most this often (cpu_s)


@dataclass
class Counters:
    evaluations: int = 0
    stopped_evaluations: int = 0
    steps_simulated: int = 0
    discarded_results: int = 0  # results of an earlier epoch
    unknown_results: int = 0  # no such job or attempt: late, duplicate, or another master's
    requeued_jobs: int = 0  # in-flight jobs handed out again (worker lost, lease expired)
    #: results of an attempt given up for lost that came before any other attempt's: taken
    late_results_taken: int = 0
    discarded_genomes: int = 0  # given up on: their evaluation kept failing (on_failure)
    void_stops: int = 0  # stops decided against a front that has since shrunk: re-evaluated
    void_steps: int = 0  # the steps those void attempts simulated (this run pays them twice)
    remote_cpu_s: float = 0.0  # CPU time reported by workers in other processes
    steps_by_variant: dict[str, int] = field(default_factory=lambda: dict.fromkeys(VARIANTS, 0))
    envs_by_variant: dict[str, int] = field(default_factory=lambda: dict.fromkeys(VARIANTS, 0))
    #: ws1bs1's cost under each environment order (runs without stopping only: the keys are
    #: set up by the search that accounts for them)
    steps_by_order: dict[str, int] = field(default_factory=dict)
    #: the steps the simulator took (fewer than ``steps_simulated`` where episodes ended early
    #: and filled their horizon), and what each variant would have had it take: exact while
    #: every evaluation ran all its environments (a run without stopping), else None
    sim_steps_simulated: int = 0
    sim_steps_by_variant: dict[str, int] | None = field(
        default_factory=lambda: dict.fromkeys(VARIANTS, 0)
    )

    def add_cpu(self, result: Result) -> None:
        """A result's worker's CPU counts toward the budget, whether the result is used or not."""
        if result.worker != "local":
            self.remote_cpu_s += result.cpu_s

    def account_cost(self, result: Result) -> None:
        """Add what a result cost: its simulated steps and its worker's CPU."""
        self.steps_simulated += result.steps_simulated
        # a checkpoint of a search from before the count: its horizon steps stand in
        self.__dict__.setdefault(
            "sim_steps_simulated", self.steps_simulated - result.steps_simulated
        )
        self.sim_steps_simulated += (
            sum(result.sim_steps.values()) if result.sim_steps else result.steps_simulated
        )
        self.add_cpu(result)

    def account(self, n_envs: int, result: Result) -> None:
        """Add a result's cost and the exact cost of every stopping variant."""
        self.account_cost(result)
        fd = result.first_dominated
        by_variant = variant_steps(n_envs, result.steps_per_env, fd)
        for name, steps in by_variant.items():
            self.steps_by_variant[name] += steps
        for name, n in envs_by_variant(n_envs, fd).items():
            self.envs_by_variant[name] += n
        sims = self.__dict__.get("sim_steps_by_variant")
        if sims is not None:
            if result.stopped is None and len(result.sim_steps) == n_envs == len(result.envs):
                for name, n in variant_sim_steps(result.envs, result.sim_steps, fd).items():
                    sims[name] += n
            else:  # an evaluation was cut short: what the rest would have cost is unknown
                self.sim_steps_by_variant = None
        # a job not accounted per order (a re-evaluation: never stoppable) costs every order
        # what it costs ws1bs1
        ws1bs1 = by_variant["ws1bs1"]
        for name in self.steps_by_order:
            self.steps_by_order[name] += result.steps_by_order.get(name, ws1bs1)


@dataclass(frozen=True)
class Budget:
    """The termination criterion: the first exhausted limit ends the run (0: no limit)."""

    evaluations: int = 0
    steps: int = 0
    wall_s: float = 0.0
    cpu_s: float = 0.0

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> Budget:
        return cls(
            int(config["budget.evaluations"]),
            int(config["budget.steps"]),
            float(config["budget.wall_s"]),
            float(config["budget.cpu_s"]),
        )

    def exhausted(self, counters: Counters, wall_s: float, cpu_s: float) -> str:
        """The config key of the first exhausted limit, or ""."""
        if self.evaluations and counters.evaluations >= self.evaluations:
            return "budget.evaluations"
        if self.steps and counters.steps_simulated >= self.steps:
            return "budget.steps"
        if self.wall_s and wall_s >= self.wall_s:
            return "budget.wall_s"
        if self.cpu_s and cpu_s >= self.cpu_s:
            return "budget.cpu_s"
        return ""


class HistoryHash:
    """A running SHA-256 over the search history, chained per record so it can be pickled
    into a checkpoint (hashlib objects cannot): digest_n = sha256(digest_{n-1} + record_n)."""

    def __init__(self) -> None:
        self._digest = hashlib.sha256().digest()

    def update(self, record: bytes) -> None:
        self._digest = hashlib.sha256(self._digest + record).digest()

    def hexdigest(self) -> str:
        return self._digest.hex()


def misfit(job: Job, result: Result, objectives: int) -> str | None:
    """Why ``result`` cannot answer ``job`` (None: it can). Checked before a result changes
    anything: one from a worker running other task code must not reach the front."""
    envs, trained = set(result.values), set(job.training_set)
    if not envs <= trained:
        return f"values for environments {sorted(envs - trained)} not trained on"
    if result.stopped is None and not set(job.envs) <= envs:
        return f"no values for environments {sorted(set(job.envs) - envs)} of the job"
    if any(len(v) != objectives for v in result.values.values()):
        return f"values that are not of {objectives} objectives"
    if result.stopped is not None and len(result.stopped.bound) != objectives:
        return f"a stop's bound that is not of {objectives} objectives"
    fd = result.first_dominated
    if fd is not None and not 0 <= fd[0] < len(job.envs):
        return f"first dominated at environment position {fd[0]} of {len(job.envs)}"
    return None


class Search(ABC):
    """The base of every search: ask, tell, requeue, done, best.

    A checkpoint pickles the whole search state (population, front, epoch, RNG, counters, job
    table) without the task, which holds simulator handles and is rebuilt from the config;
    the clocks are stored as elapsed time so budgets carry on across a resume.
    """

    #: the summary.json key under which :attr:`milestones` are written
    milestones_key: ClassVar[str] = "milestones"

    def __init__(self, task: Any, rng: np.random.Generator, budget: Budget) -> None:
        self.task = task
        self.rng = rng
        self.budget = budget
        self.counters = Counters()
        self.events: list[dict[str, Any]] = []
        #: one record per environment conquered (GA) or per generation completed (crowding)
        self.milestones: list[dict[str, Any]] = []
        self.training_set: list[int] = []
        self.jobs: dict[int, Job] = {}
        self.done = False
        self.success = False
        self.stop_reason = ""
        self._history = HistoryHash()
        #: the history hash after 16, 32, 64, ... evaluations: runs that stopped at different
        #: points (time budgets) still compare like with like on their common prefix
        self.history_at: dict[int, str] = {}
        self._next_genome_id = 0
        self._next_job_id = 0
        self._start_clocks()

    # ------------------------------------------------------------------ the interface
    @abstractmethod
    def ask(self) -> Job | None:
        """The next job to evaluate, or ``None`` if the search must first hear back."""

    @abstractmethod
    def tell(self, result: Result) -> None:
        """Take one result; late, duplicate and stale results are dropped and counted."""

    def requeue(self, job_id: int, why: str, worker: str | None = None) -> bool:
        """Hand an in-flight job out again (its worker vanished, its lease ran out, it failed,
        or a resumed master found it in flight) and log a ``requeue`` event saying why: every
        retry of the run is in its log. False if the job is not out."""
        job = self.jobs.pop(job_id, None)
        if job is None:
            return False
        attempt = job.attempt  # the lost attempt (a search may renumber the job it requeues)
        self.counters.requeued_jobs += 1
        job.lost = (*job.lost, attempt)
        self._requeue(job)
        self._event(
            "requeue",
            job_id=job_id,
            attempt=attempt,
            genome_id=job.genome_id,
            worker=worker,
            why=why,
        )
        return True

    @abstractmethod
    def _requeue(self, job: Job) -> None:
        """Put a job taken back from ``jobs`` in line to be issued again."""

    @abstractmethod
    def _queued_retry(self, job_id: int) -> Job | None:
        """The job ``job_id`` if it is in line to be issued again, else None."""

    @abstractmethod
    def _issue_queued(self, job: Job) -> None:
        """Take ``job`` out of the line into ``jobs``, as :meth:`ask` would have issued it."""

    def discard(self, job_id: int, error: str) -> bool:
        """Give up on the job's genome, whose evaluation keeps failing (``on_failure`` =
        ``discard``): it leaves the search as a dominated genome would. False if the job is
        neither out nor in line."""
        raise NotImplementedError(f"{type(self).__name__} cannot discard a genome")

    def stuck(self) -> str:
        """Why the search cannot go on now that genomes were discarded, or ""."""
        return ""

    @abstractmethod
    def best(self) -> list[dict[str, Any]]:
        """The best genomes for best.json (encoded, with their fitness)."""

    def live_front(self) -> tuple[int, int, int, np.ndarray] | None:
        """(epoch, base, version, F x K matrix) of the bar workers may stop against, if any."""
        return None

    # ------------------------------------------------------------------ shared parts
    @property
    def front_history_sha256(self) -> str:
        return self._history.hexdigest()

    def _event(self, event_type: str, /, **data: Any) -> None:
        self.events.append({"type": event_type, **data})

    def drain_events(self) -> list[dict[str, Any]]:
        out, self.events = self.events, []
        return out

    def _matching_job(self, result: Result) -> Job | None:
        """The job a result answers, or None (counted and logged as a drop): the attempt out,
        or an earlier one given up for lost (its lease ran out, its worker seemed gone) whose
        result comes first. The first answer wins: a step longer than the lease, or a worker
        cut off for a while, still gets its job done; the other attempt's result is dropped."""
        job = self.jobs.get(result.job_id)
        queued = job is None
        if queued:
            job = self._queued_retry(result.job_id)
        late = job is not None and result.attempt in job.lost
        if (
            job is None
            or job.genome_id != result.genome_id
            or not (late or (not queued and job.attempt == result.attempt))
        ):
            self.drop_unknown(result, "unknown or duplicate")
            return None
        why = misfit(job, result, len(self.task.objectives))
        if why is not None:  # another task's code, or a corrupted message
            self.drop_unknown(result, f"does not fit its job: {why}", fits=False)
            if not late:  # evaluated again (a late attempt's job is out or in line already)
                self.requeue(job.job_id, "its result did not fit", result.worker)
            return None
        if late:
            if queued:
                self._issue_queued(job)
            self.counters.late_results_taken += 1
            self._event(
                "late_result", job_id=job.job_id, attempt=result.attempt, worker=result.worker
            )
        return job

    def drop_unknown(self, result: Result, reason: str, fits: bool = True) -> None:
        """Count and log a result that answers no job (a duplicate, another master's): what it
        cost still counts, its steps in ``steps_simulated`` and in its event (the log's steps
        sum to the summary's). A result that does not fit its job (``fits`` False: another
        task's code, a garbled message) counts its CPU only: its steps are not to be trusted."""
        self.counters.unknown_results += 1
        if fits:
            self.counters.account_cost(result)
            self._log_drop(result, reason, steps_simulated=result.steps_simulated)
        else:
            self.counters.add_cpu(result)
            self._log_drop(result, reason)

    def _log_drop(self, result: Result, reason: str, /, **data: Any) -> None:
        self._event(
            "dropped_result",
            job_id=result.job_id,
            attempt=result.attempt,
            worker=result.worker,
            reason=reason,
            **data,
        )

    def check_budget(self) -> None:
        """End the search if a budget ran out. Called on every result, and by a distributed
        master between its steps: a wall or CPU budget also runs out while no result comes."""
        n = self.counters.evaluations
        if n >= 16 and n & (n - 1) == 0 and n not in self.history_at:
            self.history_at[n] = self._history.hexdigest()
        if self.done:
            return
        reason = self.budget.exhausted(self.counters, self.wall_s(), self.cpu_s())
        if reason:
            self.done, self.stop_reason = True, reason
            self._event("budget", reason=reason)

    # ------------------------------------------------------------------ clocks, pickling
    def _start_clocks(self) -> None:
        self._wall0 = time.perf_counter()
        self._cpu0 = time.process_time()
        self._cpu_read = (self._wall0, self._cpu0)  # (when, what) the CPU clock last said

    def wall_s(self) -> float:
        return time.perf_counter() - self._wall0

    def cpu_s(self) -> float:
        """CPU seconds of this process plus those reported by remote workers. This process's
        clock is read at most every CPU_CLOCK_S: with the transport's threads running a read
        costs 50-100 us, more than the rest of a cheap job's master work."""
        now = time.perf_counter()
        at, cpu = self._cpu_read
        if now - at >= CPU_CLOCK_S:
            cpu = time.process_time()
            self._cpu_read = (now, cpu)
        return cpu - self._cpu0 + self.counters.remote_cpu_s

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("task", None)
        # this process's CPU only: the workers' share lives on in counters.remote_cpu_s
        state["_elapsed"] = (self.wall_s(), time.process_time() - self._cpu0)
        del state["_wall0"], state["_cpu0"]
        state.pop("_cpu_read", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        wall, cpu = state.pop("_elapsed")
        self.__dict__.update(state)
        self._wall0 = time.perf_counter() - wall
        self._cpu0 = time.process_time() - cpu
        self._cpu_read = (time.perf_counter(), self._cpu0 + cpu)
        self.task = None

    def attach(self, task: Any) -> None:
        """Give a restored search its task back."""
        self.task = task
