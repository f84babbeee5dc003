"""The lease book of a distributed run: which jobs are out, with which worker, until when.

Pure bookkeeping, no clock of its own (every call that needs the time is given it) and no
transport: :class:`~evo_iupg.master.service.MasterService` feeds it what the wire says and
requeues with the search what the book gives back.

A worker evaluates its jobs in the order they were sent to it, so the book remembers that
order per worker: when a worker's result for a job arrives, the jobs sent to it before that one
and still out with it were lost on the way (:meth:`LeaseBook.passed_over`), where the leases its
heartbeats keep alive would hold them for ever.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from evo_iupg.common.core.jobs import Job

#: what identifies one sending of a job: its id and attempt
Sent = tuple[int, int]


@dataclass
class Lease:
    job: Job
    worker: str
    deadline: float


class LeaseBook:
    def __init__(self, lease_s: float) -> None:
        self.lease_s = lease_s
        self.out: dict[int, Lease] = {}  # job id -> the lease of its attempt that is out
        #: per worker, the (job id, attempt) it was sent, in the order sent
        self.sent_to: dict[str, deque[Sent]] = {}

    def __len__(self) -> int:
        return len(self.out)

    def __contains__(self, job_id: int) -> bool:
        return job_id in self.out

    def holds(self, worker: str, job_id: int, attempt: int) -> bool:
        """Is this attempt of the job out with ``worker``?"""
        lease = self.out.get(job_id)
        return lease is not None and lease.worker == worker and lease.job.attempt == attempt

    def holders(self) -> dict[int, str]:
        """job id -> the worker holding it."""
        return {job_id: lease.worker for job_id, lease in self.out.items()}

    def send(self, batch: list[Job], worker: str, now: float) -> None:
        """Hold ``batch`` as out with ``worker`` for a lease from ``now``. What is remembered of
        what was sent to it first forgets the jobs no longer out with it (requeued when their
        lease ran out, failed): a worker whose every lease runs out never sends a result
        that would, and for days the list would only grow."""
        sent = self.sent_to.setdefault(worker, deque())
        while sent and not self.holds(worker, *sent[0]):
            sent.popleft()
        for job in batch:
            self.out[job.job_id] = Lease(job, worker, now + self.lease_s)
            sent.append((job.job_id, job.attempt))

    def answered(self, job_id: int, attempt: int | None) -> Lease | None:
        """Take the lease of this attempt off the book (its result or failure came), or None
        when that attempt is not the one out."""
        lease = self.out.get(job_id)
        if lease is None or lease.job.attempt != attempt:
            return None
        del self.out[job_id]
        return lease

    def forget(self, job_id: int) -> None:
        """Take the job off the book whatever attempt is out (another attempt answered)."""
        self.out.pop(job_id, None)

    def passed_over(self, worker: str, answered: Sent) -> list[int]:
        """Take off the book, and give the ids of, the jobs sent to ``worker`` before
        ``answered`` and still out with it: their reply never reached it (it came after the
        worker's wait for it ended), or their result was lost."""
        sent = self.sent_to.get(worker)
        if not sent or answered not in sent:
            return []
        lost = []
        while sent:
            job_id, attempt = sent.popleft()
            if (job_id, attempt) == answered:
                break
            if self.holds(worker, job_id, attempt):
                del self.out[job_id]
                lost.append(job_id)
        return lost

    def beat(self, worker: str, now: float) -> None:
        """``worker`` is alive and busy: all its leases run a full lease from ``now`` (the
        prefetched jobs' too)."""
        for lease in self.out.values():
            if lease.worker == worker:
                lease.deadline = now + self.lease_s

    def expire(self, now: float) -> list[Lease]:
        """Take off the book, and give, the leases that ran out before ``now``."""
        expired = [lease for lease in self.out.values() if lease.deadline < now]
        for lease in expired:
            del self.out[lease.job.job_id]
        return expired

    def release(self, worker: str) -> tuple[Job | None, list[Lease]]:
        """``worker`` is gone: the job it was evaluating (or about to: the first still out with
        it of those sent to it in order), and every lease it held, taken off the book."""
        running = next(
            (
                self.out[key[0]].job
                for key in self.sent_to.pop(worker, ())
                if self.holds(worker, *key)
            ),
            None,
        )
        lost = [lease for lease in self.out.values() if lease.worker == worker]
        for lease in lost:
            del self.out[lease.job.job_id]
        return running, lost
