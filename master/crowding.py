"""Deterministic crowding with a growing training set and early stopping (Bongard 2011, V-A).

Mahfoud's deterministic crowding: each generation the population is paired at random, each
pair is copied, both copies are mutated and crossed, and each child competes against the parent
it resembles more. With early stopping a child is evaluated point by point, newest point first,
and stopped once its accumulated error exceeds *both* parents' errors: it could then replace
neither, whichever it aligned with. After every generation one new point joins the training
set and every member is evaluated on it.

**Alignment rule (needed for exactness).** Each child is aligned with its nearer
parent; if both children align with the same parent only the lower-error child competes; a
child replaces its aligned parent iff its error is strictly lower. A stopped child cannot be
aligned (its outputs are incomplete), but it never matters: its error exceeds both parents', so
it loses any contest, and the other child, if it can win at all, has the lower error of the
two and competes against its own nearer parent in either run. Hence the population history is
identical with and without stopping.

The algorithm is an ask/tell state machine like :class:`master.pareto_ga.ParetoShapingGA`; the
children of a generation are independent jobs (each child's bar is its own parents), so they
may be evaluated in any order or in parallel without changing the outcome.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from evo_iupg.common.core.bound import fitness
from evo_iupg.common.core.counterfactual import FLOOR, HINDSIGHT
from evo_iupg.common.core.errors import RunFailed
from evo_iupg.common.core.evaluator import evaluate
from evo_iupg.common.core.jobs import Job, Result, Stopping
from evo_iupg.common.core.ordering import (
    ORDER_NAMES,
    ORDERS,
    parent_order,
    population_order,
)
from evo_iupg.common.core.task import CrowdingTask
from evo_iupg.master.search import Budget, Search


@dataclass
class Individual:
    genome_id: int
    genome: Any
    parent_ids: tuple[int, ...] = ()
    values: dict[int, list[float]] = field(default_factory=dict)
    outputs: dict[int, np.ndarray] = field(default_factory=dict)
    fitness: float = math.nan  # mean per-point value = -error / points
    stopped: bool = False

    def error(self) -> float:
        """Sum over points of the MSE (the paper's e_i)."""
        return -math.fsum(v[0] for v in self.values.values())


class DeterministicCrowding(Search):
    """Deterministic crowding over a :class:`~evo_iupg.common.core.task.CrowdingTask`."""

    milestones_key = "generations"

    def __init__(
        self,
        task: CrowdingTask,
        rng: np.random.Generator,
        population: int,
        budget: Budget,
        order: str = "recency",
        account_orders: bool = False,
    ) -> None:
        if population % 2:
            raise ValueError("deterministic crowding needs an even population")
        super().__init__(task, rng, budget)
        if order not in ORDER_NAMES:
            raise ValueError(f"unknown environment order {order!r}")
        self.order = order
        #: put every order in each child job, for its exact cost (a run without stopping)
        self.account_orders = account_orders
        if account_orders:
            self.counters.steps_by_order = dict.fromkeys((*ORDER_NAMES, HINDSIGHT, FLOOR), 0)
        self.mutation_rate = float(task.config["mutation_rate"])
        self.crossover_rate = float(task.config["crossover_rate"])
        self.generations = task.generations
        self.training_set: list[int] = list(range(task.initial_points))
        self._next_point = task.initial_points
        self.generation = 0
        self.replacements = 0
        self.population = [self._individual(task.random_genome(rng)) for _ in range(population)]
        self._target_of_job: dict[int, tuple[str, int]] = {}
        self._queue: deque[tuple[str, int, Job]] = deque()
        self._children: list[Individual] = []
        self._pairs: list[tuple[int, int]] = []
        self._outstanding = 0
        self.phase = "evaluate"
        for slot, ind in enumerate(self.population):
            self._enqueue("member", slot, ind, ORDERS["recency"](self.training_set), None)

    # ------------------------------------------------------------- checkpoints
    def __getstate__(self) -> dict[str, Any]:
        """The per-point outputs are most of the state (population x points x vector floats:
        1.6 GB at the paper's scale) and a pure function of genome and point, so a checkpoint
        keeps only which points each individual has them for; :meth:`attach` recomputes them."""
        state = super().__getstate__()
        stripped: dict[int, Individual] = {}  # by identity: one object in both lists stays one

        def strip(ind: Individual) -> Individual:
            if id(ind) not in stripped:
                stripped[id(ind)] = replace(ind, outputs=dict.fromkeys(ind.outputs))
            return stripped[id(ind)]

        state["population"] = [strip(ind) for ind in self.population]
        state["_children"] = [strip(ind) for ind in self._children]
        return state

    def attach(self, task: Any) -> None:
        super().attach(task)
        seed = int(task.config["seed"])
        never = Stopping(within=False, between=False)
        for ind in {id(i): i for i in (*self.population, *self._children)}.values():
            points = tuple(env for env, out in ind.outputs.items() if out is None)
            if points:
                job = Job(0, ind.genome_id, ind.genome, 0, 0, points, points, stoppable=False)
                ind.outputs.update(evaluate(task, job, seed, never).extras)

    # ----------------------------------------------------------------- plumbing
    def _individual(self, genome: Any, parents: tuple[int, ...] = ()) -> Individual:
        ind = Individual(self._next_genome_id, genome, parents)
        self._next_genome_id += 1
        return ind

    def _enqueue(
        self,
        role: str,
        index: int,
        ind: Individual,
        envs: tuple[int, ...],
        bar: float | None,
        orders: dict[str, tuple[int, ...]] | None = None,
    ) -> None:
        job = Job(
            job_id=self._next_job_id,
            genome_id=ind.genome_id,
            genome=ind.genome,
            epoch=self.generation,
            base=0,
            envs=envs,
            training_set=tuple(self.training_set),
            known={env: ind.values[env] for env in self.training_set if env not in envs},
            bar=np.array([[bar]]) if bar is not None else np.zeros((0, 1)),
            stoppable=bar is not None,
            kind=role,
            orders=orders if self.account_orders and orders else {},
        )
        self._next_job_id += 1
        self._queue.append((role, index, job))
        self._outstanding += 1

    # ---------------------------------------------------------------------- ask
    def ask(self) -> Job | None:
        if self.done or not self._queue:
            return None
        role, index, job = self._queue.popleft()
        self.jobs[job.job_id] = job
        self._target_of_job[job.job_id] = (role, index)
        return job

    def _requeue(self, job: Job) -> None:
        role, index = self._target_of_job.pop(job.job_id)
        job.attempt += 1
        self._queue.appendleft((role, index, job))

    def _queued_retry(self, job_id: int) -> Job | None:
        return next((job for _, _, job in self._queue if job.job_id == job_id), None)

    def _issue_queued(self, job: Job) -> None:
        entry = next(entry for entry in self._queue if entry[2] is job)
        self._queue.remove(entry)
        self.jobs[job.job_id] = job
        self._target_of_job[job.job_id] = (entry[0], entry[1])

    # --------------------------------------------------------------------- tell
    def tell(self, result: Result) -> None:
        job = self._matching_job(result)
        if job is None:
            return
        missing = [env for env in result.values if result.extras.get(env) is None]
        if result.stopped is None and missing:
            # the distance that pairs children with parents compares these outputs; said
            # before anything changes, so the job stays out and a resume evaluates it again
            raise RunFailed(
                f"task {self.task.name}: its episode on point {missing[0]} returned no outputs, "
                "which deterministic crowding's distance compares (evo check reports it)"
            )
        del self.jobs[result.job_id]
        role, index = self._target_of_job.pop(result.job_id)
        ind = self.population[index] if role == "member" else self._children[index]
        c = self.counters
        c.evaluations += 1
        c.account(len(job.envs), result)
        ind.values.update(result.values)
        ind.outputs.update(result.extras)
        if result.stopped is not None:
            c.stopped_evaluations += 1
            ind.stopped = True
            ind.fitness = float(result.stopped.bound[0])
        else:
            ind.fitness = float(fitness([ind.values[env] for env in self.training_set])[0])
        self.events.append(
            {
                "type": "evaluation",
                "kind": role,
                "genome_id": ind.genome_id,
                "parent_ids": list(ind.parent_ids),
                "generation": self.generation,
                "training_set_size": len(self.training_set),
                "envs": len(job.envs),
                "steps": result.steps_simulated,
                "stopped_env": result.stopped.env if result.stopped else None,
                "stopped_reason": result.stopped.reason if result.stopped else None,
                "fitness": ind.fitness,
                "first_dominated": list(result.first_dominated) if result.first_dominated else None,
                "worker": result.worker,
                "wall_s": result.wall_s,
                "cpu_s": result.cpu_s,
                "master_wall_s": self.wall_s(),
            }
        )
        self._outstanding -= 1
        if self._outstanding == 0:
            self._advance()
        self.check_budget()

    # --------------------------------------------------------------- generations
    def _advance(self) -> None:
        """Every job of the current phase is back: move the run on."""
        if self.phase == "children":
            self._replace()
            self._record_generation()
            if self.generation >= self.generations:
                self.done, self.success, self.stop_reason = True, True, "generations"
                return
            self._add_point()
        else:
            self._start_generation()

    def _start_generation(self) -> None:
        self.generation += 1
        self.phase = "children"
        order = self.rng.permutation(len(self.population))
        self._pairs = [(int(order[i]), int(order[i + 1])) for i in range(0, len(order), 2)]
        self._children = []
        names = ORDER_NAMES if self.account_orders else (self.order,)
        shared = {n: ORDERS[n](self.training_set) for n in names if n in ORDERS}
        if "population" in names:
            values = [ind.values for ind in self.population]
            shared["population"] = population_order(self.training_set, values)
        for a, b in self._pairs:
            pa, pb = self.population[a], self.population[b]
            ga, gb = pa.genome, pb.genome
            if self.rng.random() < self.mutation_rate:
                ga = self.task.mutate(ga, self.rng)
            if self.rng.random() < self.mutation_rate:
                gb = self.task.mutate(gb, self.rng)
            if self.rng.random() < self.crossover_rate:
                ga, gb = self.task.crossover(ga, gb, self.rng)
            weaker = min(pa.fitness, pb.fitness)
            orders = dict(shared)
            if "parent" in names:  # the weaker parent is the bar: its worst points first
                bar_parent = pa if pa.fitness <= pb.fitness else pb
                orders["parent"] = parent_order(self.training_set, bar_parent.values)
            for genome in (ga, gb):
                child = self._individual(genome, (pa.genome_id, pb.genome_id))
                self._children.append(child)
                index = len(self._children) - 1
                self._enqueue("child", index, child, orders[self.order], weaker, orders)

    def _replace(self) -> None:
        for n, (a, b) in enumerate(self._pairs):
            parents = (self.population[a], self.population[b])
            slots = (a, b)
            contenders: dict[int, Individual] = {}
            for child in (self._children[2 * n], self._children[2 * n + 1]):
                if child.stopped:
                    continue  # its error exceeds both parents': it can win no contest
                da = self.task.distance(child.outputs, parents[0].outputs)
                db = self.task.distance(child.outputs, parents[1].outputs)
                aligned = 0 if da <= db else 1
                rival = contenders.get(aligned)
                if rival is None or child.fitness > rival.fitness:
                    contenders[aligned] = child
            for aligned, child in sorted(contenders.items()):
                if child.fitness > parents[aligned].fitness:
                    self.population[slots[aligned]] = child
                    self.replacements += 1

    def _record_generation(self) -> None:
        parts = [f"gen={self.generation}"]
        parts += [f"{ind.genome_id}:{float(ind.fitness).hex()}" for ind in self.population]
        self._history.update(("|".join(parts) + "\n").encode())
        errors = [ind.error() for ind in self.population]
        entry = {
            "k": len(self.training_set),
            "generation": self.generation,
            "steps": self.counters.steps_simulated,
            "cpu_s": self.cpu_s(),
            "wall_s": self.wall_s(),
            "evaluations": self.counters.evaluations,
            "best_error": min(errors),
            "mean_error": float(np.mean(errors)),
            "steps_by_variant": dict(self.counters.steps_by_variant),
            "steps_by_order": dict(self.counters.steps_by_order),
        }
        self.milestones.append(entry)
        self.events.append({"type": "generation", **entry})

    def _add_point(self) -> None:
        point = self._next_point
        self._next_point += 1
        self.training_set.append(point)
        self.phase = "new_point"
        for slot, ind in enumerate(self.population):
            self._enqueue("member", slot, ind, (point,), None)

    def progress(self) -> float:
        """Generations done, the one under way counted by the share of its jobs told: first
        the members on its new point (the first generation: on the initial points), then its
        children; each is one job per member."""
        told = 1.0 - self._outstanding / len(self.population)
        half = 0.5 + 0.5 * told if self.phase == "children" else 0.5 * told
        return min(len(self.milestones) + half, float(self.generations))

    def best_individual(self) -> Individual:
        return max(self.population, key=lambda ind: ind.fitness)

    def best(self) -> list[dict[str, Any]]:
        ranked = sorted(self.population, key=lambda ind: -ind.fitness)[:10]
        return [
            {
                "genome_id": ind.genome_id,
                "fitness": [ind.fitness],
                "error": ind.error(),
                "expression": str(ind.genome),
                "genome": self.task.encode_genome(ind.genome),
                # per point, for evo replay to check against (a stopped child's are bounds)
                "values": {} if ind.stopped else {str(e): list(v) for e, v in ind.values.items()},
            }
            for ind in ranked
        ]
