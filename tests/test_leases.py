"""The lease book alone: no transport, no clock but the one each call is given."""

from __future__ import annotations

from evo_iupg.common.core.jobs import Job
from evo_iupg.master.leases import LeaseBook

LEASE_S = 10.0


def jobs(*ids: int, attempt: int = 0) -> list[Job]:
    return [Job(i, 100 + i, None, 0, 0, (0,), (0,), attempt=attempt) for i in ids]


def test_a_lease_runs_out_after_lease_s_and_only_then():
    book = LeaseBook(LEASE_S)
    book.send(jobs(1, 2), "w", now=0.0)
    assert book.expire(LEASE_S) == [] and len(book) == 2  # not before its deadline has passed
    expired = book.expire(LEASE_S + 0.001)
    assert [lease.job.job_id for lease in expired] == [1, 2] and not book
    assert all(lease.worker == "w" for lease in expired)


def test_a_heartbeat_renews_every_lease_of_its_worker_and_no_other():
    book = LeaseBook(LEASE_S)
    book.send(jobs(1, 2), "w", now=0.0)  # running and prefetched
    book.send(jobs(3), "v", now=0.0)
    book.beat("w", now=8.0)
    assert [lease.job.job_id for lease in book.expire(12.0)] == [3]
    assert [lease.job.job_id for lease in book.expire(18.001)] == [1, 2]


def test_only_the_attempt_out_is_answered():
    book = LeaseBook(LEASE_S)
    (job,) = jobs(1, attempt=1)
    book.send([job], "b", now=0.0)
    assert book.answered(1, 0) is None and 1 in book  # an earlier attempt's late answer
    assert book.answered(1, None) is None and 1 in book
    lease = book.answered(1, 1)
    assert lease is not None and lease.worker == "b" and 1 not in book
    assert book.answered(1, 1) is None  # once


def test_a_result_requeues_the_jobs_sent_before_it_that_are_still_out():
    book = LeaseBook(LEASE_S)
    book.send(jobs(1, 2), "w", now=0.0)
    book.send(jobs(3, 4), "w", now=1.0)
    book.send(jobs(9), "v", now=1.0)
    assert book.answered(2, 0) is not None  # 2 answered already: not passed over
    assert book.answered(3, 0) is not None
    assert book.passed_over("w", (3, 0)) == [1]  # sent before 3, still out: lost on the way
    assert 1 not in book and 4 in book and 9 in book  # sent after it, or to another worker
    assert book.passed_over("w", (4, 0)) == []  # nothing was sent to w between 3 and 4
    assert book.passed_over("w", (7, 0)) == [] and 4 in book  # never sent to w


def test_what_is_remembered_as_sent_forgets_jobs_no_longer_out():
    book = LeaseBook(LEASE_S)
    book.send(jobs(1, 2, 3), "w", now=0.0)
    assert len(book.expire(LEASE_S + 1)) == 3
    book.send(jobs(1, 2, attempt=1), "w", now=20.0)
    assert list(book.sent_to["w"]) == [(1, 1), (2, 1)]


def test_a_gone_worker_gives_back_its_running_job_and_every_lease():
    book = LeaseBook(LEASE_S)
    book.send(jobs(1, 2, 3), "w", now=0.0)
    book.send(jobs(5), "v", now=0.0)
    assert book.answered(1, 0) is not None  # w finished 1: it was evaluating 2
    running, lost = book.release("w")
    assert running is not None and running.job_id == 2
    assert [lease.job.job_id for lease in lost] == [2, 3]
    assert book.holders() == {5: "v"} and "w" not in book.sent_to
    assert book.release("w") == (None, [])


def test_another_attempt_answering_first_takes_the_job_off_the_book():
    book = LeaseBook(LEASE_S)
    book.send(jobs(1, attempt=2), "w", now=0.0)
    book.forget(1)
    book.forget(1)  # twice is harmless
    assert not book and book.holders() == {}
