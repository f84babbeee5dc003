"""The steady-state Pareto GA with shaping, on the synthetic task (serial and out of order)."""

from __future__ import annotations

import numpy as np
import pytest
from evo_iupg.common.core.accounting import VARIANTS
from evo_iupg.common.core.evaluator import evaluate
from evo_iupg.master.run import build, resolve_spec

TASK = "synthetic:SyntheticTask"


def spec(stopping="both", **overrides):
    sets = {"budget.evaluations": "600", **{k: str(v) for k, v in overrides.items()}}
    return resolve_spec(TASK, "tiny", stopping, None, sets, seed=3)


def run(s, max_jobs=5000):
    task, ga = build(s)
    for _ in range(max_jobs):
        if ga.done:
            break
        job = ga.ask()
        assert job is not None
        ga.tell(evaluate(task, job, s.seed, s.stopping))
    assert ga.done
    return ga


def test_shaping_adds_environments_and_advances_epochs():
    ga = run(spec())
    assert len(ga.milestones) >= 2
    assert ga.epoch == len(ga.training_set) - 1 == len(ga.milestones) - (1 if ga.success else 0)
    assert [c["k"] for c in ga.milestones] == list(range(1, len(ga.milestones) + 1))
    assert len(set(ga.training_set)) == len(ga.training_set)
    # every front member is evaluated on the whole training set
    for m in ga.front_members():
        assert set(m.values) >= set(ga.training_set)


def test_a_budget_ends_the_run():
    ga = run(spec(**{"budget.evaluations": 25, "threshold": 0.99}))
    assert ga.stop_reason == "budget.evaluations"
    assert ga.counters.evaluations == 25
    ga = run(spec(**{"budget.evaluations": 0, "budget.steps": 400, "threshold": 0.99}))
    assert ga.stop_reason == "budget.steps"
    assert ga.counters.steps_simulated >= 400


@pytest.mark.parametrize("mode", ["within", "between", "both"])
def test_stopping_takes_the_decisions_of_the_full_run(mode):
    full = run(spec("none", threshold=0.6))
    stopped = run(spec(mode, threshold=0.6))
    assert stopped.front_history_sha256 == full.front_history_sha256
    assert stopped.milestones and [c["k"] for c in stopped.milestones] == [
        c["k"] for c in full.milestones
    ]
    variant = stopped.counters.steps_by_variant
    assert full.counters.steps_by_variant == variant
    assert stopped.counters.steps_simulated == variant[spec(mode).stopping.variant]
    assert full.counters.steps_simulated == variant["ws0bs0"]
    assert stopped.counters.steps_simulated < full.counters.steps_simulated
    assert set(variant) == set(VARIANTS)
    # between stopping really cut environments short of the last one in the order
    assert variant["ws0bs1"] < variant["ws0bs0"]
    assert stopped.counters.envs_by_variant["ws0bs1"] < stopped.counters.envs_by_variant["ws0bs0"]


def test_results_of_an_earlier_epoch_are_discarded():
    s = spec("none", threshold=0.5)
    task, ga = build(s)
    in_flight = []
    discarded_seen = False
    for _ in range(3000):
        if ga.done:
            break
        job = ga.ask()
        if job is not None and len(in_flight) < 6:
            in_flight.append(job)
            continue
        if job is not None:
            in_flight.append(job)
        # answer the oldest job last: it is the likeliest to belong to an old epoch
        pick = in_flight.pop(1 if len(in_flight) > 1 else 0)
        epoch_before = ga.epoch
        ga.tell(evaluate(task, pick, s.seed, s.stopping))
        if pick.epoch < epoch_before:
            discarded_seen = True
    assert ga.epoch >= 1
    assert discarded_seen and ga.counters.discarded_results >= 1
    # their steps were simulated and are counted: the log says so, so it sums to the counter
    events = ga.drain_events()
    logged = sum(sum(e["steps"].values()) for e in events if e["type"] == "evaluation")
    dropped = [e for e in events if e["type"] == "dropped_result"]
    assert len(dropped) == ga.counters.discarded_results
    logged += sum(e["steps_simulated"] for e in dropped)
    assert logged == ga.counters.steps_simulated
    # a discarded result never enters the front
    for m in ga.front_members():
        assert m.epoch == ga.epoch


def test_a_lost_attempt_that_answers_first_is_taken_and_the_retry_dropped():
    """A job requeued (its lease ran out) keeps its id; if the lost attempt's result comes
    before the retry's, it answers the job, and the retry's result is a duplicate."""
    s = spec("both")
    task, ga = build(s)
    job = ga.ask()
    res = evaluate(task, job, s.seed, s.stopping)
    assert ga.requeue(job.job_id, "lease expired")
    retry = ga.ask()
    assert (retry.job_id, retry.genome_id) == (job.job_id, job.genome_id)
    assert retry.attempt == job.attempt + 1 and retry.lost == (0,)
    ga.tell(res)  # the first attempt comes back late, before the retry: taken
    assert ga.counters.evaluations == 1 and ga.counters.late_results_taken == 1
    assert job.job_id not in ga.jobs
    events = ga.drain_events()
    late = [e for e in events if e["type"] == "late_result"]
    assert [(e["job_id"], e["attempt"]) for e in late] == [(job.job_id, 0)]
    (evaluation,) = [e for e in events if e["type"] == "evaluation"]
    assert evaluation["attempt"] == 1  # the job's retries: requeues + void stops
    res2 = evaluate(task, retry, s.seed, s.stopping)
    ga.tell(res2)  # the retry's result: a duplicate
    ga.tell(res)  # and the first again
    assert ga.counters.evaluations == 1 and ga.counters.unknown_results == 2
    assert ga.counters.requeued_jobs == 1
    # the duplicates were simulated: their steps count, and their events carry them
    dropped = [e for e in ga.drain_events() if e["type"] == "dropped_result"]
    assert [e["steps_simulated"] for e in dropped] == [res2.steps_simulated, res.steps_simulated]
    assert ga.counters.steps_simulated == 2 * res.steps_simulated + res2.steps_simulated


def test_a_lost_attempt_that_answers_before_its_retry_went_out_takes_the_retry_out_of_line():
    s = spec("both")
    task, ga = build(s)
    first, other = ga.ask(), ga.ask()
    res = evaluate(task, first, s.seed, s.stopping)
    assert ga.requeue(first.job_id, "worker gone")
    ga.tell(res)  # its retry is still in line
    assert ga.counters.evaluations == 1 and ga.counters.late_results_taken == 1
    assert not ga._retry_queue and first.job_id not in ga.jobs
    nxt = ga.ask()  # a new job, not the retry
    assert nxt.job_id not in (first.job_id, other.job_id)


def test_only_a_lost_attempt_is_taken_late():
    """An attempt that was never given up for lost (a forged or garbled one) answers nothing."""
    s = spec("both")
    task, ga = build(s)
    job = ga.ask()
    res = evaluate(task, job, s.seed, s.stopping)
    ga.requeue(job.job_id, "lease expired")
    res.attempt = 5
    ga.tell(res)
    assert ga.counters.evaluations == 0 and ga.counters.unknown_results == 1
    assert ga.ask().job_id == job.job_id  # the retry is still in line


def test_the_hashed_front_changes_rebuild_every_front_of_the_run():
    """The history hash takes each front change, not each whole front: replaying the hashed
    changes from the empty front must give the GA's front at every record."""
    s = spec("both", threshold=0.6)
    task, ga = build(s)
    records, fronts = [], []
    update = ga._history.update

    def capture(record: bytes) -> None:
        text = record.decode()
        if text.startswith("epoch="):  # a front record (shaping writes its own kind)
            records.append(text)
            fronts.append(
                {
                    slot: f"{ga.population[slot].genome_id}:"
                    + ",".join(float(x).hex() for x in ga.front.fitness_of(slot))
                    for slot in ga.front.sorted_keys()
                }
            )
        update(record)

    ga._history.update = capture
    for _ in range(5000):
        if ga.done:
            break
        ga.tell(evaluate(task, ga.ask(), s.seed, s.stopping))
    assert len(records) > 50 and len(ga.training_set) >= 2  # fronts came and went, reshaped
    replayed: dict[int, str] = {}
    for text, front in zip(records, fronts, strict=True):
        for change in text.strip().split("|")[1:]:
            if change.startswith("-"):
                del replayed[int(change[1:])]
            else:
                slot, rest = change[1:].split(":", 1)
                replayed[int(slot)] = rest
        assert replayed == front


def test_the_cached_population_order_is_the_order_of_the_front_at_every_job():
    """The master reuses the population order until the front or the training set changes:
    at every job it must equal the order recomputed from the front members' values now."""
    from evo_iupg.common.core.ordering import population_order

    s = spec("none", order="population")  # none: every order is accounted
    task, ga = build(s)
    asked = 0
    for _ in range(5000):
        if ga.done:
            break
        job = ga.ask()
        if job.kind != "reeval":
            asked += 1
            fresh = population_order(ga.training_set, [m.values for m in ga.front_members()])
            assert job.orders["population"] == fresh == job.envs
        ga.tell(evaluate(task, job, s.seed, s.stopping))
    assert asked > 50 and len(ga.training_set) >= 3  # many jobs across several set sizes


def test_the_kept_overwrite_pool_is_the_pool_by_definition_at_every_job():
    """The master keeps the overwritable slots current instead of scanning the population per
    job. With jobs in flight out of order, stops, requeues, shaping and front shrinks, at every
    step it must equal the definition: dominated full, stopped and stale members."""
    from evo_iupg.master.pareto_ga import FULL, STALE, STOPPED

    s = spec("both", threshold=0.6)
    task, ga = build(s)
    rng = np.random.default_rng(7)
    in_flight, kinds = [], []
    for _ in range(6000):
        if ga.done:
            break
        expected = [
            m.slot
            for m in ga.population
            if m.state in (STOPPED, STALE) or (m.state == FULL and m.slot not in ga.front)
        ]
        assert np.flatnonzero(ga._overwritable()).tolist() == expected
        job = ga.ask() if len(in_flight) < 4 else None
        if job is not None:
            in_flight.append(job)
            continue
        if not in_flight:
            break
        late = in_flight.pop(int(rng.integers(len(in_flight))))
        if rng.random() < 0.05:
            ga.requeue(late.job_id, "lease expired")
        else:
            ga.tell(evaluate(task, late, s.seed, s.stopping))
        kinds.extend(e["type"] for e in ga.drain_events())
    seen = set(kinds)
    assert {"front_shrink", "requeue", "new_environment", "dropped_result"} <= seen, seen
    assert ga.counters.stopped_evaluations > 20
    # a search checkpointed before the mask was kept has none: it is built from the state
    kept = ga._overwritable().copy()
    del ga.__dict__["_pool_mask"]
    assert np.array_equal(ga._overwritable(), kept) and kept.any()


def test_a_result_that_does_not_fit_its_job_changes_nothing_and_the_job_goes_out_again():
    """A worker running other task code (another objective count) must not reach the front:
    the result is dropped and counted, and the job is handed out again."""
    s = spec()
    task, ga = build(s)
    job = ga.ask()
    result = evaluate(task, job, s.seed, s.stopping)
    env = next(iter(result.values))
    result.values[env] = [*result.values[env], 0.5]  # one objective too many
    evaluations, front = ga.counters.evaluations, ga.front_matrix().copy()
    ga.tell(result)
    assert ga.counters.evaluations == evaluations and ga.counters.unknown_results == 1
    assert np.array_equal(ga.front_matrix(), front)
    drop = [e for e in ga.drain_events() if e["type"] == "dropped_result"]
    assert len(drop) == 1 and "values that are not of 2 objectives" in drop[0]["reason"]
    again = ga.ask()
    assert (again.genome_id, again.attempt) == (job.genome_id, job.attempt + 1)
    ga.tell(evaluate(task, again, s.seed, s.stopping))  # the right answer is taken
    assert ga.counters.evaluations == evaluations + 1


def test_a_void_stop_costs_its_steps_but_no_variant_counts_it_twice():
    """A stop decided against a front that has since shrunk is void and the child is
    evaluated again: a run without stopping would have evaluated it once, so only the retry
    goes into the variants' counterfactual costs."""
    from evo_iupg.common.core.jobs import StopRecord

    s = spec()
    task, ga = build(s)
    job = ga.ask()
    result = evaluate(task, job, s.seed, s.stopping)
    result.stopped = StopRecord(job.envs[0], 1, "within", [0.0, 0.0])
    ga.base += 1  # as a front shrink does while the job is out
    before = dict(ga.counters.steps_by_variant), ga.counters.steps_simulated
    ga.tell(result)
    assert ga.counters.void_stops == 1
    assert ga.counters.steps_by_variant == before[0]
    assert ga.counters.steps_simulated == before[1] + result.steps_simulated
    (void,) = [e for e in ga.drain_events() if e["type"] == "void_stop"]
    assert void["steps_simulated"] == result.steps_simulated
    again = ga.ask()
    assert again.genome_id == job.genome_id and again.attempt == job.attempt + 1


def test_a_discarded_front_member_leaves_the_front_and_shaping_goes_on():
    """A front member whose re-evaluation on the new environment keeps failing cannot be
    scored on the new training set: it leaves the front, and the shaping step finishes with
    the others."""
    s = spec("both", threshold=0.6)
    task, ga = build(s)
    for _ in range(5000):  # to the first shaping step
        job = ga.ask()
        if job is not None and job.kind == "reeval":
            break
        ga.tell(evaluate(task, job, s.seed, s.stopping))
    else:
        pytest.fail("no shaping step")
    reevals = [job]
    while (nxt := ga.ask()) is not None:
        reevals.append(nxt)
    assert all(j.kind == "reeval" for j in reevals) and len(reevals) == len(ga.front)
    epoch, version = ga.epoch, ga.front_version
    slot = ga._slot_of_job[reevals[0].job_id]
    assert ga.discard(reevals[0].job_id, "the simulation blew up")
    assert slot not in ga.front and ga.counters.discarded_genomes == 1
    for j in reevals[1:]:
        ga.tell(evaluate(task, j, s.seed, s.stopping))
    # the step finished without it: the front is rebuilt (and may already have conquered)
    assert ga.front_version > version and ga.live_front() is not None
    assert slot not in ga.front and ga.epoch >= epoch
    assert not ga.discard(reevals[0].job_id, "again")  # gone
    events = [e for e in ga.drain_events() if e["type"] == "discarded_genome"]
    assert [(e["job_id"], e["kind"]) for e in events] == [(reevals[0].job_id, "reeval")]
    assert ga.ask() is not None and ga.stuck() == ""


def test_a_search_whose_every_genome_is_discarded_says_it_is_stuck():
    s = spec("both")
    _, ga = build(s)
    jobs = []
    while (job := ga.ask()) is not None:
        jobs.append(job)
    assert len(jobs) == len(ga.population)  # the initial genomes, none evaluated
    for job in jobs[:-1]:
        ga.discard(job.job_id, "raised")
        assert ga.stuck() == ""  # one is still out
    ga.discard(jobs[-1].job_id, "raised")
    assert "no genome is left" in ga.stuck()
