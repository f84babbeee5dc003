"""Every built-in task keeps the contract the bound needs; the checker catches breaches."""

from __future__ import annotations

import pytest
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.task_check import check_task
from evo_iupg.master.run import build, resolve_spec
from failing_tasks import DictGenomeTask, EdgeKeyedTask
from synthetic import SyntheticTask


@pytest.mark.parametrize("name", ["quadruped", "arm", "symreg", "synthetic:SyntheticTask"])
def test_builtin_tasks_pass_the_contract_check(name):
    task, _ = build(resolve_spec(name, "tiny", "none", None, {}, seed=2))
    assert check_task(task) == []


class TooHigh(SyntheticTask):
    def episode(self, genome, env_id, rng):
        for _ in range(self.steps_per_env):
            yield (1.5, 0.0)


class Nondeterministic(SyntheticTask):
    calls = 0

    def episode(self, genome, env_id, rng):
        Nondeterministic.calls += 1
        for _ in range(self.steps_per_env):
            yield (0.5, 0.1 * (Nondeterministic.calls % 3))


class TooShort(SyntheticTask):
    def episode(self, genome, env_id, rng):
        yield (0.5, 0.5)


class TooFewValues(SyntheticTask):
    def episode(self, genome, env_id, rng):
        for _ in range(self.steps_per_env):
            yield (0.5,)


class TooManyValues(SyntheticTask):
    def episode(self, genome, env_id, rng):
        for _ in range(self.steps_per_env):
            yield (0.5, 0.5, 0.5)  # the third would be dropped without a word


class NondeterministicEveryTime(SyntheticTask):
    calls = 0

    def episode(self, genome, env_id, rng):
        NondeterministicEveryTime.calls += 1
        for _ in range(self.steps_per_env):
            yield (0.5, 0.01 * NondeterministicEveryTime.calls)


class Raises(SyntheticTask):
    def episode(self, genome, env_id, rng):
        yield (0.5, 0.5)
        raise FloatingPointError("the simulation diverged")


class TooHighInAMiddleEnvironment(SyntheticTask):
    def episode(self, genome, env_id, rng):
        for _ in range(self.steps_per_env):
            yield (1.5 if env_id == 2 else 0.5, 0.0)  # of 4 environments, neither end


class NotANumber(SyntheticTask):
    def episode(self, genome, env_id, rng):
        for _ in range(self.steps_per_env):
            yield (float("nan"), 0.0)


class RefusesItsOwnGenomes(SyntheticTask):
    def genome_problem(self, genome):
        return "3 genes" if len(genome) != 3 else ""  # it has 2: replay would refuse them


class TooLong(SyntheticTask):
    def episode(self, genome, env_id, rng):
        while True:  # a broken task that never ends: the evaluator must refuse step t + 1
            yield (0.5, 0.5)


@pytest.mark.parametrize(
    ("cls", "needle"),
    [
        (TooHigh, "exceeds hmax"),
        (Nondeterministic, "other values"),
        (TooShort, "yielded 1 steps"),
        (TooLong, "more than steps_per_env = 4 steps"),
        (TooFewValues, "yielded 1 values for 2 objectives"),
        (TooManyValues, "yielded 3 values for 2 objectives"),
        (Raises, "an episode raised FloatingPointError: the simulation diverged"),
        (TooHighInAMiddleEnvironment, "in environment 2 yielded 1.5 for objective 0: it exceeds"),
        (NotANumber, "yielded nan for objective 0: it exceeds hmax 1.0 or is not a number"),
        (DictGenomeTask, "encode_genome/decode_genome fail on a random genome (TypeError"),
        # survives a plain round trip, but not the message that takes it to a worker
        (EdgeKeyedTask, "encode_genome/decode_genome fail on a random genome (WireError"),
        # not blamed on the genome encoding as well
        (NondeterministicEveryTime, "other values"),
        (RefusesItsOwnGenomes, "genome: 3 genes"),
    ],
)
def test_the_checker_finds_broken_tasks_and_only_their_breach(cls, needle):
    task = cls({"threshold": 0.4, "steps_per_env": 4, "mutation_rate": 0.2})
    problems = check_task(task)
    assert problems and all(needle in p for p in problems), problems


def test_a_tasks_hmax_is_worked_out_once_and_cannot_be_changed():
    task, _ = build(resolve_spec("quadruped", "tiny", "both", None, {}, seed=1))
    hmax = task.hmax
    assert task.hmax is hmax  # the evaluator reads it per job
    assert list(hmax) == [o.hmax for o in task.objectives]
    with pytest.raises(ValueError):
        hmax[0] = 2.0


def test_a_crowding_task_whose_episodes_return_no_outputs_is_reported():
    task, _ = build(resolve_spec("failing_tasks:NoOutputsCrowding", "tiny", "none", None, {}, 1))
    problems = check_task(task)
    assert problems and all("crowding's distance compares the per-point outputs" in p
                            for p in problems), problems  # fmt: skip


def test_a_task_whose_genomes_cannot_be_encoded_is_refused_before_the_run():
    # else it fails where a genome is first encoded: a worker's job, or best.json at the end
    with pytest.raises(BadInput, match=r"a random genome cannot be encoded .*encode_genome"):
        build(resolve_spec("failing_tasks:DictGenomeTask", "tiny", "both", None, {}, 1))
    # numpy values are what the wire and the run directory take: accepted
    task, _ = build(resolve_spec("synthetic:ArrayEncodedTask", "tiny", "both", None, {}, 1))
    task.close()
