"""Regressions from the protocol review: each test fails on the code before its fix."""

from __future__ import annotations

import pickle
import time

import numpy as np
import zenoh
from evo_iupg.common.core.evaluator import evaluate
from evo_iupg.common.core.jobs import Job, Stopping
from evo_iupg.common.transport.session import Keys, open_session, session_config
from evo_iupg.common.transport.wire import encode, results_to_wire
from evo_iupg.master.embedded import free_loopback_port
from evo_iupg.master.leases import Lease
from evo_iupg.master.run import build, resolve_spec
from evo_iupg.master.service import MasterService
from evo_iupg.worker.service import Worker
from synthetic import SyntheticTask

TASK = "synthetic:SyntheticTask"


def serial_until(ga, task, seed, stopping, predicate, limit=3000):
    for _ in range(limit):
        if predicate() or ga.done:
            return
        job = ga.ask()
        assert job is not None
        ga.tell(evaluate(task, job, seed, stopping))


def test_no_front_is_published_while_shaping_reevaluates_and_the_rebuild_is_a_new_base():
    spec = resolve_spec(TASK, "tiny", "both", None, {"threshold": "0.5"}, seed=13)
    task, ga = build(spec)
    serial_until(ga, task, spec.seed, spec.stopping, lambda: ga.epoch >= 1)
    assert ga.epoch >= 1 and ga._reeval_outstanding
    base_during = ga.base
    assert ga.live_front() is None  # the rows still hold the old training set's fitness
    serial_until(ga, task, spec.seed, spec.stopping, lambda: not ga._reeval_outstanding)
    epoch, base, version, _ = ga.live_front()
    assert base > base_during and epoch == ga.epoch
    job = ga.ask()
    assert job.front_version == version and job.base == base


def test_heartbeats_tick_every_step_for_reevaluations_and_after_domination():
    task = SyntheticTask({"threshold": 0.4, "steps_per_env": 6, "mutation_rate": 0.2})
    genome = np.full(8, 0.1)
    ticks = []

    def tick(_env, _h):
        ticks.append(1)

    reeval = Job(1, 1, genome, 0, 0, (2,), (2,), bar=np.array([[0.99, 0.99]]), stoppable=False)
    res = evaluate(task, reeval, 0, Stopping.parse("both"), None, "w", on_step=tick)
    assert len(ticks) == res.steps_simulated == 6
    ticks.clear()
    dominated = Job(2, 2, genome, 0, 0, (0, 1), (0, 1), bar=np.array([[0.99, 0.99]]))
    res = evaluate(
        task,
        dominated,
        0,
        Stopping.parse("none"),
        None,
        "w",
        on_step=tick,
    )
    assert res.first_dominated is not None and len(ticks) == res.steps_simulated == 12


def test_a_resume_does_not_count_the_workers_cpu_twice():
    spec = resolve_spec(TASK, "tiny", "both", None, {}, seed=1)
    task, ga = build(spec)
    ga.counters.remote_cpu_s = 100.0
    before = ga.cpu_s()
    for _ in range(2):
        ga = pickle.loads(pickle.dumps(ga))
        ga.attach(task)
    assert abs(ga.cpu_s() - before) < 1.0


def make_master(tmp_path, run_id):
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    spec = resolve_spec(TASK, "tiny", "both", None, {"lease_s": "5"}, seed=3)
    master = MasterService(
        spec,
        tmp_path / run_id,
        Keys(run_id),
        session_config("peer", [endpoint], []),
        show_progress=False,
    )
    return master, endpoint


def fake_result(master, job, attempt, issuer):
    res = evaluate(master.task, job, master.spec.seed, Stopping.parse("none"), worker="w")
    res.attempt, res.issuer = attempt, issuer
    return encode("results", master.keys.run_id, results_to_wire([res]))


def test_a_late_earlier_attempt_leaves_the_current_lease_alone(tmp_path):
    master, _ = make_master(tmp_path, "late")
    try:
        job = master.search.ask()
        job.issuer = master.dispatcher.issuer
        master.dispatcher.leases.out[job.job_id] = Lease(job, "B", time.perf_counter() + 5)
        job.attempt = 1  # as if requeued once and now held by worker B
        master.dispatcher.on_results(
            fake_result(master, job, 0, master.dispatcher.issuer)
        )  # A's late result
        assert job.job_id in master.dispatcher.leases  # B's lease still guards the job
    finally:
        master.close()


def test_results_of_a_dead_predecessor_are_dropped(tmp_path):
    master, _ = make_master(tmp_path, "pred")
    try:
        job = master.search.ask()
        job.issuer = master.dispatcher.issuer
        master.dispatcher.leases.out[job.job_id] = Lease(job, "B", time.perf_counter() + 5)
        master.dispatcher.on_results(fake_result(master, job, job.attempt, "someone-else"))
        assert job.job_id in master.dispatcher.leases and master.search.counters.evaluations == 0
        master.dispatcher.on_results(
            fake_result(master, job, job.attempt, master.dispatcher.issuer)
        )
        assert (
            job.job_id not in master.dispatcher.leases and master.search.counters.evaluations == 1
        )
    finally:
        master.close()


def test_a_heartbeat_extends_every_lease_of_its_worker(tmp_path):
    master, _ = make_master(tmp_path, "beat")
    try:
        jobs = [master.search.ask() for _ in range(2)]
        soon = time.perf_counter() + 0.01
        for job in jobs:
            master.dispatcher.leases.out[job.job_id] = Lease(
                job, "W", soon
            )  # running and prefetched
        beat = {"worker": "W", "job_id": jobs[0].job_id, "attempt": 0}
        master.dispatcher.on_heartbeat(encode("heartbeat", master.keys.run_id, beat))
        assert all(e.deadline > soon + 1 for e in master.dispatcher.leases.out.values())
    finally:
        master.close()


def test_the_worker_takes_only_newer_fronts_of_its_jobs_epoch_and_base(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    keys = Keys("fronts")
    pub_session = open_session(session_config("peer", [endpoint], []))
    worker = Worker(keys, session_config("client", [], [endpoint]), "w")
    try:
        pub = pub_session.declare_publisher(
            keys.front, congestion_control=zenoh.CongestionControl.BLOCK
        )
        time.sleep(0.3)
        job = Job(1, 1, np.zeros(8), 2, 3, (0,), (0,), front_version=7)
        poll = worker._bar_source(job)

        def offer(epoch, base, version):
            """Publish one front; what the job's poll makes of it within half a second."""
            body = {"epoch": epoch, "base": base, "version": version, "matrix": np.ones((1, 2))}
            pub.put(encode("front", keys.run_id, body))
            deadline = time.monotonic() + 0.5
            while time.monotonic() < deadline:
                got = poll()
                if got is not None:
                    return got
                time.sleep(0.01)
            return None

        assert offer(2, 3, 7) is None  # the version the job's bar came from
        assert offer(2, 3, 5) is None  # older
        assert offer(3, 3, 9) is None  # another epoch
        assert offer(2, 4, 9) is None  # another base
        assert offer(2, 3, 8) is not None  # newer, same epoch and base
    finally:
        worker.close()
        pub_session.close()


def test_what_a_master_remembers_sending_a_worker_forgets_jobs_no_longer_out(tmp_path):
    """A worker whose leases all run out never sends a result that would clear the list of
    jobs sent to it: the next batch sent clears what is no longer out."""
    master, _ = make_master(tmp_path, "sent")
    try:
        first = [master.search.ask() for _ in range(3)]
        master.dispatcher.leases.send(
            first, "W", time.perf_counter() - 6.0
        )  # leases (5 s) already over
        master.dispatcher.expire_leases(time.perf_counter())
        assert not master.dispatcher.leases and master.dispatcher.counters.lease_expired == 3
        again = [master.search.ask() for _ in range(2)]  # the requeued jobs, new attempts
        master.dispatcher.leases.send(again, "W", time.perf_counter())
        assert list(master.dispatcher.leases.sent_to["W"]) == [(j.job_id, j.attempt) for j in again]
    finally:
        master.close()


def test_a_worker_never_stops_a_job_against_a_front_of_another_master(tmp_path):
    """A worker that outlived a master may still hold that master's last front, of the same
    epoch and base as the resumed master's checkpoint and a higher version: it must wait for
    a front of the master that issued its job."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    keys = Keys("issuer")
    site = open_session(session_config("peer", [endpoint], []))
    worker = Worker(keys, session_config("client", [], [endpoint]), "w", get_timeout_s=1.0)

    def job(issuer: str) -> Job:
        return Job(4000, 12000, None, 2, 7, (0,), (0,), bar=np.array([[0.5, 0.5]]),
                   front_version=900, issuer=issuer)  # fmt: skip

    def first_front(poll, issuer: str, rows: list) -> list | None:
        body = {"epoch": 2, "base": 7, "version": 950, "matrix": np.array(rows), "issuer": issuer}
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            site.put(keys.front, encode("front", "issuer", body))
            time.sleep(0.05)
            got = poll()
            if got is not None:
                return got.tolist()
        return None

    try:
        # the dead master's job takes its own front: fronts reach this worker
        assert first_front(worker._bar_source(job("dead")), "dead", [[0.9, 0.9]]) == [[0.9, 0.9]]
        resumed = worker._bar_source(job("resumed"))
        body = {"epoch": 2, "base": 7, "version": 950, "matrix": np.array([[0.9, 0.9]]),
                "issuer": "dead"}  # fmt: skip
        for _ in range(5):  # the dead master's last fronts, still on their way
            site.put(keys.front, encode("front", "issuer", body))
            time.sleep(0.05)
            assert resumed() is None
        assert first_front(resumed, "resumed", [[0.6, 0.6]]) == [[0.6, 0.6]]
    finally:
        worker.close()
        site.close()
