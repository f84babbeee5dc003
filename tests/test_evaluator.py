"""The evaluator on a task with known per-step contributions (no physics)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from evo_iupg.common.core.accounting import variant_steps
from evo_iupg.common.core.bound import bound_from_known, fitness
from evo_iupg.common.core.evaluator import BrokenEpisode, _NoOtherEnvs, _OtherEnvs, evaluate
from evo_iupg.common.core.jobs import STOP_BETWEEN, STOP_WITHIN, Job, Stopping
from evo_iupg.common.core.rng import DeferredGenerator, evaluation_rng, master_rng
from hypothesis import given, settings
from hypothesis import strategies as st
from synthetic import SyntheticTask, TraceTask

SEED = 5
MODES = ("none", "within", "between", "both")


@pytest.fixture
def task() -> SyntheticTask:
    return SyntheticTask({"threshold": 0.45, "steps_per_env": 8, "mutation_rate": 0.2})


def job_for(genome, bar, envs=(3, 1, 0, 2)) -> Job:
    return Job(
        job_id=1,
        genome_id=42,
        genome=genome,
        epoch=0,
        base=0,
        envs=envs,
        training_set=tuple(sorted(envs)),
        bar=np.asarray(bar, dtype=float),
    )


def full_values(task, genome, envs):
    res = evaluate(task, job_for(genome, np.zeros((0, 2)), envs), SEED, Stopping.parse("none"))
    assert res.stopped is None
    return res


def test_without_a_bar_every_mode_simulates_everything(task):
    genome = task.random_genome(master_rng(1))
    for mode in MODES:
        res = evaluate(task, job_for(genome, np.zeros((0, 2))), SEED, Stopping.parse(mode))
        assert res.stopped is None and res.first_dominated is None
        assert res.steps_simulated == 4 * task.steps_per_env
        assert set(res.values) == {0, 1, 2, 3}


@pytest.mark.parametrize("mode", MODES)
def test_steps_match_the_counterfactual_of_the_full_run(task, mode):
    rng = master_rng(2)
    stopping = Stopping.parse(mode)
    checked = 0
    for _ in range(40):
        genome = task.random_genome(rng)
        bar = rng.uniform(0.2, 0.9, size=(3, 2))
        full = evaluate(task, job_for(genome, bar), SEED, Stopping.parse("none"))
        res = evaluate(task, job_for(genome, bar), SEED, stopping)
        # where the bound first became dominated does not depend on the mode
        assert res.first_dominated == full.first_dominated
        expected = variant_steps(4, task.steps_per_env, full.first_dominated)[stopping.variant]
        assert res.steps_simulated == expected
        # environments run to the end give the very same values (same noise prefix)
        for env, v in res.values.items():
            assert v == full.values[env]
        checked += res.first_dominated is not None
    assert checked >= 5, "the bars were too weak to exercise stopping"


def test_a_stop_is_safe_bound_above_final_and_dominated(task):
    rng = master_rng(3)
    stops = 0
    for _ in range(60):
        genome = task.random_genome(rng)
        bar = rng.uniform(0.2, 0.9, size=(3, 2))
        res = evaluate(task, job_for(genome, bar), SEED, Stopping.parse("both"))
        if res.stopped is None:
            continue
        stops += 1
        full = full_values(task, genome, (3, 1, 0, 2))
        f = fitness([full.values[e] for e in (0, 1, 2, 3)])
        u = np.array(res.stopped.bound)
        assert np.all(f <= u)  # the final fitness never exceeds the recorded bound
        assert np.any(np.all(bar > u, axis=1))  # and that bound really is dominated
        # a stopped candidate could not have been on the front: the bar dominates f too
        assert np.any(np.all(bar > f, axis=1))
        assert res.stopped.reason in (STOP_WITHIN, STOP_BETWEEN)
    assert stops >= 5


def test_within_stops_mid_environment_and_between_at_its_end(task):
    genome = np.full(8, 0.1)  # weak everywhere: the first check after step 1 is dominated?
    bar = np.array([[0.95, 0.95]])
    w = evaluate(task, job_for(genome, bar), SEED, Stopping.parse("within"))
    b = evaluate(task, job_for(genome, bar), SEED, Stopping.parse("between"))
    assert w.first_dominated is not None
    pos, step = w.first_dominated
    assert step < task.steps_per_env
    assert w.stopped.reason == STOP_WITHIN and w.stopped.step == step
    # within only: later environments still start and stop after one step each
    assert [w.steps[e] for e in (3, 1, 0, 2)][pos + 1 :] == [1] * (3 - pos)
    assert b.stopped.reason == STOP_BETWEEN
    assert b.steps[(3, 1, 0, 2)[pos]] == task.steps_per_env
    assert len(b.steps) == pos + 1


def test_a_live_bar_source_is_picked_up_between_steps(task):
    genome = np.full(8, 0.1)
    polls = []

    def source():
        polls.append(1)
        return np.array([[0.95, 0.95]]) if len(polls) == 3 else None

    res = evaluate(task, job_for(genome, np.zeros((0, 2))), SEED, Stopping.parse("both"), source)
    assert res.first_dominated == (0, 3)
    assert res.steps_simulated == 3


def test_known_environments_enter_the_bound(task):
    genome = np.full(8, 0.1)  # about 0.1 per step in environment 2
    job = job_for(genome, np.array([[0.5, 0.5]]), envs=(2,))
    job.training_set = (0, 2)
    job.known = {0: [1.0, 1.0]}  # a perfect known environment: the bound stays above 0.5
    high = evaluate(task, job, SEED, Stopping.parse("both"))
    assert high.first_dominated is None and high.stopped is None
    job.known = {0: [0.0, 0.0]}  # a hopeless one: (0 + 0.88) / 2 < 0.5 after one step
    low = evaluate(task, job, SEED, Stopping.parse("both"))
    assert low.first_dominated == (0, 1)
    assert low.stopped.bound == list(
        bound_from_known(
            job.known, {2: (low_sums(task, genome), 1)}, (0, 2), task.steps_per_env, task.hmax
        )
    )


def low_sums(task, genome):
    """Environment 2's objective sums after its first step."""
    first = []
    full = evaluate(
        task,
        job_for(genome, np.zeros((0, 2)), envs=(2,)),
        SEED,
        Stopping.parse("none"),
        on_step=lambda env, h: first.append(list(h)),
    )
    assert full.stopped is None
    return first[0]


def test_unstoppable_jobs_ignore_the_bar(task):
    genome = np.full(8, 0.1)
    job = job_for(genome, np.array([[0.95, 0.95]]))
    job.stoppable = False
    res = evaluate(task, job, SEED, Stopping.parse("both"))
    assert res.stopped is None and res.steps_simulated == 4 * task.steps_per_env


def test_unstoppable_jobs_ignore_a_live_bar_too(task):
    genome = np.full(8, 0.1)
    job = job_for(genome, np.zeros((0, 2)))
    job.stoppable = False
    res = evaluate(task, job, SEED, Stopping.parse("both"), lambda: np.array([[0.95, 0.95]]))
    assert res.stopped is None and res.first_dominated is None
    assert res.steps_simulated == 4 * task.steps_per_env


def test_a_stale_front_of_the_same_epoch_never_stops_what_the_current_would_not(task):
    """Within an epoch the front only gains members that dominate or join it, so the region
    it dominates only grows: an older front is more lenient, never unsafe."""
    from evo_iupg.common.core.dominance import Front

    rng = master_rng(9)
    checked = 0
    for _ in range(25):
        front = Front()
        history = []
        for i in range(12):
            front.insert(i, rng.uniform(0.1, 0.9, size=2))
            history.append(front.matrix().copy())
        genome = task.random_genome(rng)
        current = evaluate(task, job_for(genome, history[-1]), SEED, Stopping.parse("both"))
        for stale in history[:-1]:
            old = evaluate(task, job_for(genome, stale), SEED, Stopping.parse("both"))
            if old.first_dominated is not None:
                checked += 1
                assert current.first_dominated is not None
                assert current.first_dominated <= old.first_dominated
            # and a live source that moves from the stale to the current front stops no later
            feed = iter([None, None, history[-1], *[None] * (4 * task.steps_per_env)])
            live = evaluate(
                task, job_for(genome, stale), SEED, Stopping.parse("both"), feed.__next__
            )
            if live.first_dominated is not None:
                assert current.first_dominated is not None
                assert current.first_dominated <= live.first_dominated
    assert checked >= 10


def test_an_episodes_generator_draws_exactly_the_evaluation_rngs_stream():
    deferred = DeferredGenerator(SEED, 42, 3)
    reference = evaluation_rng(SEED, 42, 3)
    assert deferred._generator is None  # nothing built before the first draw
    assert deferred.random(5).tolist() == reference.random(5).tolist()
    assert deferred.normal(0.0, 1.0, 3).tolist() == reference.normal(0.0, 1.0, 3).tolist()
    assert int(deferred.integers(1000)) == int(reference.integers(1000))
    assert deferred.generator.bit_generator.state == reference.bit_generator.state
    assert isinstance(deferred.generator, np.random.Generator)


class _Sleeper(SyntheticTask):
    """Draws nothing, and spends its steps asleep: its own thread uses almost no CPU."""

    def episode(self, genome, env_id, rng):
        assert isinstance(rng, DeferredGenerator) and rng._generator is None
        for _ in range(self.steps_per_env):
            time.sleep(0.02)
            yield (0.5, 0.5)


def test_an_evaluations_cpu_is_its_own_threads_not_the_whole_process():
    """A worker's transport threads run beside the evaluation; their CPU is not the
    evaluation's (and reading the process clock costs 50-100 us while they run)."""
    task = _Sleeper({"threshold": 0.45, "steps_per_env": 8, "mutation_rate": 0.2})
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            sum(range(1000))

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        cpu0 = time.process_time()
        res = evaluate(
            task, job_for(np.full(8, 0.5), np.zeros((0, 2)), (0, 1)), SEED, Stopping.parse("none")
        )
        process_cpu = time.process_time() - cpu0
    finally:
        stop.set()
        spinner.join(timeout=5.0)
    assert res.wall_s >= 0.3 and process_cpu >= 0.1  # the spinner did burn CPU meanwhile
    assert res.cpu_s < 0.05


def _loop_sums(training_set, current, rows, sizes):
    """The definition: add every other environment's row in training-set order from 0.0."""
    total = [0.0] * len(rows[training_set[0]])
    magnitude = [0.0] * len(total)
    for env in training_set:
        if env == current:
            continue
        for k in range(len(total)):
            total[k] += rows[env][k]
            magnitude[k] += sizes[env][k]
    return total, magnitude


def _hexes(sums: tuple[list[float], list[float]]) -> list[list[str]]:
    return [[x.hex() for x in part] for part in sums]


_SPECIAL = np.array([0.0, -0.0, 1.0, -1.0, 1e-300, 1e300, 0.1])


def _rows(rng: np.random.Generator, n: int, n_obj: int) -> list[list[float]]:
    """Rows of floats of mixed magnitudes (so that sums round), a third of them special."""
    values = rng.uniform(-1, 1, (n, n_obj)) * 10.0 ** rng.integers(-8, 8, (n, n_obj))
    special = rng.random((n, n_obj)) < 1 / 3
    values[special] = rng.choice(_SPECIAL, int(special.sum()))
    return values.tolist()


@settings(max_examples=200, deadline=None)
@given(n_envs=st.integers(1, 40), n_obj=st.integers(1, 3), seed=st.integers(0, 2**32 - 1))
def test_the_other_environments_sums_are_the_loops_bit_for_bit(n_envs, n_obj, seed):
    """Known, finished, cut-short and queued environments, settled in any order: each sum
    equals the per-environment Python loop's, signed zeros included (a known environment that
    is also queued keeps counting with its known values, as the loop had it)."""
    rng = np.random.default_rng(seed)
    training_set = tuple(range(n_envs))
    kinds = rng.integers(0, 3, n_envs)  # per environment: 0 known, 1 queued, 2 both
    kinds[rng.integers(n_envs)] = 1  # at least one is queued
    order = [int(env) for env in rng.permutation(np.flatnonzero(kinds > 0))]
    hmax = _rows(rng, 1, n_obj)[0]
    known_rows = _rows(rng, n_envs, n_obj)
    known = {env: known_rows[env] for env in training_set if kinds[env] != 1}
    job = Job(
        job_id=1,
        genome_id=1,
        genome=None,
        epoch=0,
        base=0,
        envs=tuple(order),
        training_set=training_set,
        known=known,
        bar=np.zeros((0, n_obj)),
    )
    abs_hmax = [abs(h) for h in hmax]
    others = _OtherEnvs(job, hmax, abs_hmax)
    rows = {env: known.get(env, hmax) for env in training_set}
    sizes = {env: [abs(x) for x in known[env]] if env in known else abs_hmax for env in rows}
    settled_rows, settled_sizes = _rows(rng, n_envs, n_obj), np.abs(_rows(rng, n_envs, n_obj))
    for env in order:
        want = _loop_sums(training_set, env, rows, sizes)
        assert _hexes(others.excluding(env)) == _hexes(want)
        if n_envs == 1:  # the evaluator's shortcut for one environment
            assert _hexes(_NoOtherEnvs(n_obj).excluding(env)) == _hexes(want)
        # it finished or was cut short: its value or its partial bound, and their sizes
        settled = settled_rows[env], settled_sizes[env].tolist()
        if env not in known:
            rows[env], sizes[env] = settled
        others.settle(env, *settled)


@pytest.mark.parametrize(
    ("value", "stopping"), [(1.25, "none"), (float("nan"), "both")], ids=["above", "nan"]
)
def test_a_step_above_hmax_or_nan_fails_the_evaluation_in_any_run(value, stopping):
    # the bound counts every step still to come at hmax: a step above it would make the bound
    # no bound, and a stop decided on it unsafe, so the evaluator refuses it in runs too
    traces = [[[0.5, 0.5]] * 4, [[0.5, 0.5], [0.5, 0.5], [0.5, value], [0.5, 0.5]]]
    task = TraceTask(traces, [1.0, 1.0])
    job = Job(1, 1, None, 0, 0, (0, 1), (0, 1), bar=np.array([[0.1, 0.1]]))
    with pytest.raises(BrokenEpisode, match=r"step 3 in environment 1 yielded .* objective 1"):
        evaluate(task, job, 0, Stopping.parse(stopping))
    traces[1][2] = [0.5, 1.0]  # hmax itself is allowed
    assert evaluate(task, job, 0, Stopping.parse(stopping)).values[1] == [0.5, 0.625]
