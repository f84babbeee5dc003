"""Steady-state asynchronous Pareto GA with shaping (Bongard 2011, III-C and III-E).

An ask/tell state machine: :meth:`ParetoShapingGA.ask` hands out the next job (or ``None`` when
the GA must wait for results), :meth:`ParetoShapingGA.tell` takes a result. The serial driver
alternates the two; the distributed master keeps several asks in flight. All random choices
come from the one master generator, in an order that does not depend on stopping, so a run with
stopping takes exactly the decisions of the run without it (the exactness invariant).

Population slots hold members in one of these states:

- ``pending``: a genome sent out for evaluation;
- ``full``: evaluated on the whole current training set (front membership is decided by
  :class:`~evo_iupg.common.core.dominance.Front`);
- ``stopped``: its bound was dominated during evaluation; it keeps the bound as fitness;
- ``stale``: evaluated in an earlier epoch (before the training set grew).

Dominated ``full``, ``stopped`` and ``stale`` members form the overwrite pool.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from evo_iupg.common.core.bound import fitness
from evo_iupg.common.core.counterfactual import FLOOR, HINDSIGHT
from evo_iupg.common.core.dominance import STRICT, Front
from evo_iupg.common.core.jobs import Job, Result
from evo_iupg.common.core.ordering import (
    ORDER_NAMES,
    ORDERS,
    parent_order,
    population_order,
)
from evo_iupg.common.core.task import Task
from evo_iupg.master.search import Budget, Search

PENDING, FULL, STOPPED, STALE = "pending", "full", "stopped", "stale"


@dataclass
class Member:
    slot: int
    genome_id: int
    genome: Any
    parent_id: int | None
    state: str = PENDING
    epoch: int = 0
    values: dict[int, list[float]] = field(default_factory=dict)
    fitness: np.ndarray | None = None
    extras: dict[int, Any] = field(default_factory=dict)
    #: the parent's per-environment values when this child was made (the ``parent`` order)
    parent_values: dict[int, list[float]] | None = None


class ParetoShapingGA(Search):
    """The master's search state. Pure apart from the clocks it reads for budgets."""

    milestones_key = "conquered"

    def __init__(
        self,
        task: Task,
        rng: np.random.Generator,
        population: int,
        budget: Budget,
        order: str = "recency",
        rule: str = STRICT,
        account_orders: bool = False,
    ) -> None:
        super().__init__(task, rng, budget)
        if order not in ORDER_NAMES:
            raise ValueError(f"unknown environment order {order!r}")
        self.order = order
        self.rule = rule
        #: put every order in each job, for its exact cost (a run without stopping)
        self.account_orders = account_orders
        if account_orders:
            self.counters.steps_by_order = dict.fromkeys((*ORDER_NAMES, HINDSIGHT, FLOOR), 0)
        self.thresholds = task.thresholds()
        self.all_envs = tuple(task.environments)
        self.training_set: list[int] = [int(rng.choice(self.all_envs))]
        self.epoch = 0
        self.base = 0
        self.front = Front(rule)
        self.front_version = 0
        self.population: list[Member] = []
        for slot in range(population):
            self.population.append(self._new_member(slot, task.random_genome(rng), None))
        self._unissued_init: deque[int] = deque(range(population))
        self._reeval_queue: deque[int] = deque()
        self._reeval_outstanding: set[int] = set()
        self._retry_queue: deque[Job] = deque()
        self._slot_of_job: dict[int, int] = {}
        self._recorded: dict[int, str] = {}  # the front as last hashed (_record_front)
        self._event("start", training_set=list(self.training_set))

    # ------------------------------------------------------------------ helpers
    def _new_member(self, slot: int, genome: Any, parent_id: int | None) -> Member:
        member = Member(slot, self._next_genome_id, genome, parent_id, epoch=self.epoch)
        self._next_genome_id += 1
        return member

    def _overwritable(self) -> np.ndarray:
        """Per slot: may a child overwrite it? Dominated ``full``, ``stopped`` and ``stale``
        members may. Kept current by :meth:`_mark` rather than recomputed per job (O(population)
        of Python per job is most of the master's work when jobs are cheap)."""
        mask = self.__dict__.get("_pool_mask")
        if mask is None:  # a new search, or one checkpointed before the mask was kept
            mask = self._pool_mask = np.zeros(len(self.population), dtype=bool)
            self._mark(*range(len(self.population)))
        return mask

    def _mark(self, *slots: int) -> None:
        """Bring the overwrite pool up to date for ``slots``: their state or their front
        membership has just changed."""
        mask = self._overwritable()
        for slot in slots:
            state = self.population[slot].state
            mask[slot] = state in (STOPPED, STALE) or (state == FULL and slot not in self.front)

    def live_front(self) -> tuple[int, int, int, np.ndarray] | None:
        """The bar workers may stop against; none while shaping re-evaluates the front (its
        rows still hold the previous training set's fitness then)."""
        if self._reeval_queue or self._reeval_outstanding:
            return None
        return self.epoch, self.base, self.front_version, self.front_matrix()

    def _record_front(self) -> None:
        """Hash the front's change: (epoch, base, and for every slot whose member or fitness
        changed, its genome id and fitness or its leaving). From the empty front the changes
        determine every front in turn, so equal hashes still mean equal front histories, and
        the cost per change no longer grows with the front."""
        self.front_version += 1
        recorded = self.__dict__.setdefault("_recorded", {})  # slot -> text last hashed
        parts = [f"epoch={self.epoch};base={self.base}"]
        for slot in sorted(self.front.drain_touched()):
            if slot in self.front:
                fitness = self.front.fitness_of(slot)
                genome_id = self.population[slot].genome_id
                text = f"{slot}:{genome_id}:{','.join(map(float.hex, fitness.tolist()))}"
                if recorded.get(slot) != text:
                    recorded[slot] = text
                    parts.append("+" + text)
            elif recorded.pop(slot, None) is not None:
                parts.append(f"-{slot}")
        self._history.update(("|".join(parts) + "\n").encode())

    def front_members(self) -> list[Member]:
        return [self.population[s] for s in self.front.sorted_keys()]

    def front_matrix(self) -> np.ndarray:
        m = self.front.matrix()
        return m if m.size else np.zeros((0, len(self.task.objectives)))

    def _orders(self, member: Member) -> dict[str, tuple[int, ...]]:
        """The environment order of each kind for ``member`` now: the run's own, and, when
        accounting for orders, all of them."""
        names = ORDER_NAMES if self.account_orders else (self.order,)
        out: dict[str, tuple[int, ...]] = {}
        for name in names:
            if name == "parent":
                out[name] = parent_order(self.training_set, member.parent_values)
            elif name == "population":
                out[name] = self._population_order()
            else:
                out[name] = ORDERS[name](self.training_set)
        return out

    def _population_order(self) -> tuple[int, ...]:
        # a function of the front members' values on the training set, which change only with
        # the front (its version) or the set; the master needs it once per job
        key = (self.front_version, len(self.training_set))
        cached = self.__dict__.get("_population_cache")
        if cached is None or cached[0] != key:
            fronts = [m.values for m in self.front_members()]
            cached = (key, population_order(self.training_set, fronts))
            self._population_cache = cached
        return cached[1]

    def _job(
        self,
        member: Member,
        kind: str,
        envs: tuple[int, ...],
        stoppable: bool,
        orders: dict[str, tuple[int, ...]] | None = None,
        job_id: int | None = None,
    ) -> Job:
        """A job of ``member`` against the current front; ``job_id``: a retry's (its own)."""
        job = Job(
            job_id=self._next_job_id if job_id is None else job_id,
            genome_id=member.genome_id,
            genome=member.genome,
            epoch=self.epoch,
            base=self.base,
            envs=envs,
            training_set=tuple(self.training_set),
            known={env: member.values[env] for env in self.training_set if env not in envs},
            known_extras={
                env: member.extras[env]
                for env in self.training_set
                if env not in envs and env in member.extras
            }
            if self.task.couples_environments
            else {},
            bar=self.front_matrix() if stoppable else np.zeros((0, len(self.task.objectives))),
            stoppable=stoppable,
            kind=kind,
            front_version=self.front_version,
            rule=self.rule,
            orders=orders if self.account_orders and orders else {},
        )
        if job_id is None:
            self._next_job_id += 1
        self.jobs[job.job_id] = job
        self._slot_of_job[job.job_id] = member.slot
        return job

    # ---------------------------------------------------------------------- ask
    def ask(self) -> Job | None:
        """The next job to evaluate, or ``None`` if the GA must first hear back."""
        if self.done:
            return None
        if self._retry_queue:
            return self._retry(self._retry_queue.popleft())
        if self._reeval_queue:
            member = self.population[self._reeval_queue.popleft()]
            new_env = self.training_set[-1]
            return self._job(member, "reeval", (new_env,), stoppable=False)
        if self._reeval_outstanding:
            return None
        if self._unissued_init:
            member = self.population[self._unissued_init.popleft()]
            orders = self._orders(member)
            return self._job(member, "init", orders[self.order], True, orders)
        front = self.front.sorted_keys()
        if not front:
            return None
        pool = self._overwritable().nonzero()[0]  # in slot order
        at = int(self.rng.integers(len(front)))
        parent = self.population[front[at]]
        if pool.size:
            slot = int(pool[int(self.rng.integers(pool.size))])
        else:
            # No dominated slot left: overwrite a non-dominated member other than the parent.
            # That shrinks the dominated region, so stops decided against older fronts are void.
            if len(front) < 2:
                return None
            pick = int(self.rng.integers(len(front) - 1))  # of the front without the parent
            slot = front[pick + (pick >= at)]
            self.front.remove(slot)
            self.base += 1
            self._record_front()
            self._event("front_shrink", base=self.base, slot=slot)
        child = self._new_member(slot, self.task.mutate(parent.genome, self.rng), parent.genome_id)
        child.parent_values = dict(parent.values)
        self.population[slot] = child
        self._mark(slot)
        orders = self._orders(child)
        return self._job(child, "child", orders[self.order], True, orders)

    def _retry(self, old: Job) -> Job:
        """The job again, against the current front: same id, the next attempt."""
        member = self.population[self._slot_of_job[old.job_id]]
        job = self._job(member, old.kind, old.envs, old.stoppable, old.orders, old.job_id)
        job.attempt, job.lost = old.attempt + 1, old.lost
        return job

    def _queued_retry(self, job_id: int) -> Job | None:
        return next((job for job in self._retry_queue if job.job_id == job_id), None)

    def _issue_queued(self, job: Job) -> None:
        self._retry_queue.remove(job)
        job.attempt += 1  # as its retry would have been
        self.jobs[job.job_id] = job

    def _requeue(self, job: Job) -> None:
        # a job of an earlier epoch is not retried: its slot is evaluated afresh
        if job.epoch != self.epoch:
            slot = self._slot_of_job.pop(job.job_id)
            if self.population[slot].genome_id == job.genome_id:
                self._make_stale(slot)
            return
        self._retry_queue.append(job)

    def discard(self, job_id: int, error: str) -> bool:
        job = self.jobs.pop(job_id, None)
        if job is None:
            job = self._queued_retry(job_id)
            if job is None:
                return False
            self._retry_queue.remove(job)
        slot = self._slot_of_job.pop(job_id)
        member = self.population[slot]
        self.counters.discarded_genomes += 1
        self._event(
            "discarded_genome",
            job_id=job_id,
            genome_id=job.genome_id,
            kind=job.kind,
            slot=slot,
            error=error,
        )
        if job.epoch != self.epoch or member.genome_id != job.genome_id:
            return True  # its slot was given up at a shaping step already
        if job.kind == "reeval":  # a front member that cannot be scored on the new set
            self._reeval_outstanding.discard(slot)
            self.front.remove(slot)
        self._make_stale(slot)
        if job.kind == "reeval" and not self._reeval_outstanding and not self._reeval_queue:
            self._finish_shaping()
        return True

    def stuck(self) -> str:
        if self.done or len(self.front) or self.jobs or self._retry_queue:
            return ""
        if self._unissued_init or self._reeval_queue:
            return ""
        return (
            f"no genome is left to carry the search on: the front is empty and nothing is out "
            f"({self.counters.discarded_genomes} genomes discarded, on_failure = discard)"
        )

    # --------------------------------------------------------------------- tell
    def tell(self, result: Result) -> None:
        """Take one result. Late, duplicate and stale-epoch results are dropped and counted."""
        job = self._matching_job(result)
        if job is None:
            return
        del self.jobs[result.job_id]
        slot = self._slot_of_job.pop(result.job_id)
        member = self.population[slot]
        if result.stopped is not None and result.base != self.base and result.epoch == self.epoch:
            # the bar that stopped it may have held a member that is gone: void, evaluate again.
            # Its steps were paid for; no variant's counterfactual holds it (a run without
            # stopping evaluates this child once, and the retry is accounted in full)
            self.counters.account_cost(result)
            self.counters.void_stops += 1
            # a counter a checkpoint from before it lacks starts at 0
            void_steps = self.counters.__dict__.get("void_steps", 0)
            self.counters.void_steps = void_steps + result.steps_simulated
            self._retry_queue.append(job)
            self._slot_of_job[job.job_id] = slot
            self._event(
                "void_stop",
                job_id=job.job_id,
                base=result.base,
                steps_simulated=result.steps_simulated,  # counted: the log sums to the summary
            )
            self.check_budget()
            return
        self.counters.account(len(job.envs), result)
        if result.epoch != self.epoch:
            self.counters.discarded_results += 1
            # its steps are counted: the log sums to the summary; every variant counts it
            # too, so its event says what it ran and where its bound was first dominated
            self._log_drop(
                result,
                "stale epoch",
                steps_simulated=result.steps_simulated,
                envs=list(job.envs),
                first_dominated=list(result.first_dominated) if result.first_dominated else None,
            )
            if member.genome_id == result.genome_id:
                self._make_stale(slot)
            self.check_budget()
            return
        self.counters.evaluations += 1
        joined = False
        if job.kind == "reeval":
            member.values.update(result.values)
            member.extras.update(result.extras)
            member.epoch = self.epoch
            self._reeval_outstanding.discard(slot)
        elif result.stopped is not None:
            self.counters.stopped_evaluations += 1
            member.state = STOPPED
            member.values = dict(result.values)
            member.fitness = np.array(result.stopped.bound)
            member.epoch = self.epoch
            self._mark(slot)
        else:
            member.values = dict(result.values)
            member.extras = dict(result.extras)
            member.fitness = fitness([member.values[env] for env in self.training_set])
            member.state = FULL
            member.epoch = self.epoch
            joined, evicted = self.front.insert(slot, member.fitness)
            self._mark(slot, *evicted)
            if joined:
                self._record_front()
        self._log_evaluation(job, result, member, joined)
        if job.kind == "reeval":
            if not self._reeval_outstanding and not self._reeval_queue:
                self._finish_shaping()
        elif joined and self._succeeds(member):
            self._conquer(member)
        self.check_budget()

    def _log_evaluation(self, job: Job, result: Result, member: Member, joined: bool) -> None:
        stop = result.stopped
        self._event(
            "evaluation",
            job_id=job.job_id,
            attempt=job.attempt,
            kind=job.kind,
            genome_id=member.genome_id,
            parent_id=member.parent_id,
            slot=member.slot,
            epoch=self.epoch,
            training_set_size=len(self.training_set),
            envs=list(job.envs),
            steps={str(k): v for k, v in result.steps.items()},
            values={str(k): v for k, v in result.values.items()},
            stopped_env=stop.env if stop else None,
            stopped_step=stop.step if stop else None,
            stopped_reason=stop.reason if stop else None,
            fitness=None if member.fitness is None else member.fitness.tolist(),
            first_dominated=list(result.first_dominated) if result.first_dominated else None,
            joined_front=joined,
            front_size=len(self.front),
            worker=result.worker,
            wall_s=result.wall_s,
            cpu_s=result.cpu_s,
            steps_simulated=self.counters.steps_simulated,
            evaluations=self.counters.evaluations,
            master_cpu_s=self.cpu_s(),
            master_wall_s=self.wall_s(),
        )

    # ------------------------------------------------------------------ shaping
    def _succeeds(self, member: Member) -> bool:
        """Every training environment meets every objective's threshold (per environment)."""
        thresholds = self.thresholds.tolist()  # a few floats: Python compares them faster
        for env in self.training_set:
            if any(v < th for v, th in zip(member.values[env], thresholds, strict=True)):
                return False
        return True

    def _conquer(self, member: Member) -> None:
        k = len(self.training_set)
        entry = {
            "k": k,
            "genome_id": member.genome_id,
            "steps": self.counters.steps_simulated,
            "cpu_s": self.cpu_s(),
            "wall_s": self.wall_s(),
            "evaluations": self.counters.evaluations,
            "steps_by_variant": dict(self.counters.steps_by_variant),
            "steps_by_order": dict(self.counters.steps_by_order),
        }
        self.milestones.append(entry)
        self._event("shaping", **entry)
        remaining = sorted(set(self.all_envs) - set(self.training_set))
        if not remaining:
            self.done, self.success, self.stop_reason = True, True, "success"
            return
        new_env = int(remaining[int(self.rng.integers(len(remaining)))])
        self.training_set.append(new_env)
        self.epoch += 1
        for job in self._retry_queue:
            self._slot_of_job.pop(job.job_id, None)
        self._retry_queue.clear()
        unissued = set(self._unissued_init)
        for m in self.population:
            # never-evaluated initial genomes stay queued; everyone else off the front is stale
            if m.slot not in self.front and m.slot not in unissued:
                self._make_stale(m.slot)
        # outstanding jobs of the old epoch will be discarded when (if) they come back
        for slot in self.front.sorted_keys():
            self._reeval_queue.append(slot)
            self._reeval_outstanding.add(slot)
        self._history.update(f"shape epoch={self.epoch} env={new_env}\n".encode())
        self._event("new_environment", epoch=self.epoch, env=new_env, k=len(self.training_set))

    def _make_stale(self, slot: int) -> None:
        self.population[slot].state = STALE
        self._mark(slot)

    def _finish_shaping(self) -> None:
        members = self.front_members()
        for m in members:
            m.fitness = fitness([m.values[env] for env in self.training_set])
            m.state = FULL
        # the rebuilt front may dominate less than any front before it: a new base, so that
        # no bar of before can be mixed with it
        self.base += 1
        self.front.rebuild((m.slot, m.fitness) for m in members)
        self._mark(*(m.slot for m in members))  # a member the rebuild drops is dominated
        self._record_front()
        self._event(
            "front_rebuilt",
            epoch=self.epoch,
            members=[
                {"genome_id": m.genome_id, "fitness": [float(x) for x in m.fitness]}
                for m in self.front_members()
            ],
        )
        for m in self.front_members():
            if self._succeeds(m):
                self._conquer(m)
                return

    # ------------------------------------------------------------------ reporting
    def best(self) -> list[dict[str, Any]]:
        return [
            {
                "genome_id": m.genome_id,
                "fitness": [float(x) for x in m.fitness] if m.fitness is not None else None,
                "values": {str(env): v for env, v in m.values.items()},
                "genome": self.task.encode_genome(m.genome),
            }
            for m in self.front_members()
        ]
