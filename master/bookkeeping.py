"""Counters and budgets shared by the search algorithms."""

from __future__ import annotations

from dataclasses import dataclass, field

from common.accounting import VARIANTS, envs_by_variant, variant_steps
from common.jobs import Result


@dataclass
class Counters:
    evaluations: int = 0
    stopped_evaluations: int = 0
    steps_simulated: int = 0
    discarded_results: int = 0  # results of an earlier epoch
    duplicate_results: int = 0  # unknown job id or attempt: late or duplicate
    requeued_jobs: int = 0
    steps_by_variant: dict[str, int] = field(default_factory=lambda: dict.fromkeys(VARIANTS, 0))
    envs_by_variant: dict[str, int] = field(default_factory=lambda: dict.fromkeys(VARIANTS, 0))

    def account(self, n_envs: int, result: Result) -> None:
        """Add a result's simulated steps and the exact cost of every stopping variant."""
        self.steps_simulated += result.steps_simulated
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
