"""What a distributed master does with each message, between the wire and the search.

:class:`Dispatcher` holds the state of the protocol: the jobs out (a
:class:`~evo_iupg.master.leases.LeaseBook`), the workers (a
:class:`~evo_iupg.master.roster.Roster`), the parked job requests, the failure policy and the
front last published. :class:`~evo_iupg.master.service.MasterService` owns the Zenoh session,
the loop, the run directory and the checkpoint, and hands each message it takes from its inbox
to the dispatcher; nothing here blocks or waits.

Exactly once: a job goes to the one worker whose ``get`` it answers; every job has an id and
an attempt; the search accepts one result per job and drops duplicate and stale-epoch ones
(counted). A requeued job goes out again as its next attempt; the first attempt to answer
wins, the lost one included (a step longer than the lease, a worker cut off for a while).
"""

from __future__ import annotations

import logging
import time
import uuid
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import zenoh
from evo_iupg.common.core.jobs import Result
from evo_iupg.common.core.spec import RunSpec
from evo_iupg.common.core.task import Task
from evo_iupg.common.transport.session import Keys
from evo_iupg.common.transport.wire import (
    Failure,
    Front,
    Heartbeat,
    Hello,
    Idle,
    Jobs,
    Leaving,
    Results,
    WireError,
    pack,
    unpack,
)
from evo_iupg.master.leases import LeaseBook
from evo_iupg.master.roster import UNABLE_GRACE_S, Roster
from evo_iupg.master.search import Search

log = logging.getLogger("evo.master")

PARK_S = 2.0  # a parked job request is answered "idle" after this long (workers ask again)
MAX_BATCH = 64  # jobs in one reply, whatever a worker asks for
CAPACITY_S = 5.0  # workers kept waiting by the population this long on end: say so
MAX_JOB_FAILURES = 3  # a genome whose evaluation raised this often ends the run


@dataclass
class ServiceCounters:
    dropped_messages: int = 0
    drop_reasons: dict[str, int] = field(default_factory=dict)
    lease_expired: int = 0
    #: jobs requeued because their worker sent the result of a job sent to it after them
    passed_over: int = 0
    workers_lost: int = 0  # gone without a word while holding jobs
    workers_left: int = 0  # stopped (Ctrl-C, SIGTERM) while holding jobs, and said so
    jobs_sent: int = 0
    failures: int = 0  # failure reports: workers that cannot build the task, jobs that raised
    #: job requests answered "idle" while jobs were out: the search had nothing to hand out
    #: until results came back (more workers than it can keep busy, or a shaping step)
    idle_replies: int = 0
    peak_jobs_out: int = 0  # the most jobs out at once


class Dispatcher:
    def __init__(
        self,
        spec: RunSpec,
        keys: Keys,
        task: Task,
        search: Search,
        discards: bool,
        counters: ServiceCounters | None = None,
    ) -> None:
        """``discards``: a genome whose evaluation failed MAX_JOB_FAILURES times is dropped
        (``on_failure`` = ``discard``) rather than failing the run."""
        self.spec, self.keys, self.task, self.search = spec, keys, task, search
        self.lease_s = float(spec.config["lease_s"])
        self.counters = ServiceCounters() if counters is None else counters
        self.leases = LeaseBook(self.lease_s)
        self.roster = Roster()
        self.parked: deque[tuple[float, Any, str, int]] = deque()  # (since, query, worker, want)
        # this master incarnation: a resumed master ignores results of jobs its dead
        # predecessor issued, whose ids it reuses
        self.issuer = uuid.uuid4().hex[:12]
        self.job_failures: dict[int, int] = {}  # genome -> failed evaluations
        self.failure: str | None = None  # set when the run cannot go on
        self._discards = discards
        self._said_capacity = False  # see _check_capacity
        self._said_late = False  # see _on_result
        self._starved_since: float | None = None
        self._published_version = -1
        self._idle = pack(Idle(), keys.run_id)

    def _drop(self, reason: str, err: Exception | str) -> None:
        self.counters.dropped_messages += 1
        self.counters.drop_reasons[reason] = self.counters.drop_reasons.get(reason, 0) + 1
        log.warning("dropped %s message: %s", reason, err)
        self.search.events.append({"type": "dropped_message", "what": reason, "why": str(err)})

    # ---------------------------------------------------------------- messages
    def on_job_request(self, query: zenoh.Query) -> None:
        payload = query.payload
        try:
            if payload is None:
                raise WireError("empty job request")
            hello = unpack(payload.to_bytes(), self.keys.run_id, Hello)
        except WireError as err:
            self._drop("hello", err)
            query.drop()
            return
        worker = hello.worker
        if self.roster.refuses(worker):
            query.drop()
            return
        want = max(1, min(MAX_BATCH, 1 if hello.want is None else hello.want))
        self.parked.append((time.perf_counter(), query, worker, want))

    def on_results(self, data: bytes) -> None:
        try:
            message = unpack(data, self.keys.run_id, Results)
        except WireError as err:
            self._drop("result", err)
            return
        results, errors = message.read()
        for err in errors:
            self._drop("result", err)
        for result in results:
            if self.search.done:
                break  # as _step leaves the rest of its inbox once the search is done
            self._on_result(result)

    def _on_result(self, result: Result) -> None:
        if result.issuer != self.issuer:
            # a job of a dead predecessor: its id may now name another job
            self.search.drop_unknown(result, "other master")
            return
        lease = self.leases.answered(result.job_id, result.attempt)
        if lease is not None:
            # the jobs sent to its worker before it are lost: heartbeats would keep their
            # leases alive for as long as it works
            for job_id in self.leases.passed_over(lease.worker, (result.job_id, result.attempt)):
                self.counters.passed_over += 1
                self.search.requeue(job_id, "passed over", lease.worker)
        late = self.search.counters.late_results_taken
        self.search.tell(result)
        if self.search.counters.late_results_taken > late:
            # an attempt given up for lost answered first: the one still out is not awaited
            self.leases.forget(result.job_id)
            if not self._said_late:
                self._said_late = True
                log.warning(
                    "job %d's result came from worker %s after its lease had run out and the "
                    "job had gone out again: taken, the other attempt's work is lost. A worker "
                    "is heard from between steps only: if one step can take longer than "
                    "lease_s (%.3g s), raise lease_s",
                    result.job_id,
                    result.worker,
                    self.lease_s,
                )

    def on_heartbeat(self, data: bytes) -> None:
        try:
            worker = unpack(data, self.keys.run_id, Heartbeat).worker
        except WireError as err:
            self._drop("heartbeat", err)
            return
        self.leases.beat(worker, time.perf_counter())

    def on_failure(self, data: bytes) -> None:
        try:
            report = unpack(data, self.keys.run_id, Failure, Leaving)
        except WireError as err:
            self._drop("failure", err)
            return
        if isinstance(report, Leaving):
            self._on_leaving(report.worker)
            return
        worker, error, job_id = report.worker, report.error, report.job_id
        attempt, genome_id = report.attempt, report.genome_id
        self.counters.failures += 1
        event = {"type": "failure", "worker": worker, "job_id": job_id, "error": error}
        self.search.events.append(event)
        if job_id is None:
            self.roster.say_unable(worker, error, time.perf_counter())
            log.warning(
                "worker %s cannot run task %s: %s (the run goes on with the workers that can)",
                worker,
                self.spec.task_name,
                error,
            )
            return
        log.error("job %d failed on worker %s: %s", job_id, worker, error)
        if self.leases.answered(job_id, attempt) is not None:
            self.search.requeue(job_id, "failed", worker)
        self._count_failure(job_id if genome_id is None else genome_id, job_id, worker, error)

    def _on_leaving(self, worker: str) -> None:
        """A worker said it was stopped: no more jobs for it (its requests still parked would
        hand them to a worker on its way out); its token going says when its jobs go out."""
        if self.roster.say_leaving(worker):
            self.drop_parked(worker)

    def drop_parked(self, worker: str) -> None:
        """Finish ``worker``'s parked job requests unanswered: jobs for them would reach no one."""
        kept = deque()
        for entry in self.parked:
            if entry[2] == worker:
                entry[1].drop()
            else:
                kept.append(entry)
        self.parked = kept

    def _count_failure(self, genome_id: int, job_id: int, worker: str, error: str) -> None:
        """One more failed evaluation of ``genome_id`` (by genome: its retries are its own
        jobs); at MAX_JOB_FAILURES the run cannot go on, or (``on_failure`` = ``discard``)
        goes on without the genome."""
        failures = self.job_failures[genome_id] = self.job_failures.get(genome_id, 0) + 1
        if failures < MAX_JOB_FAILURES or self.failure is not None:
            return
        said = (
            f"the evaluation of genome {genome_id} failed {failures} times, last as job "
            f"{job_id} on worker {worker}: {error}"
        )
        if not self._discards:
            self.failure = said
            return
        if self.search.discard(job_id, error):
            log.warning("%s; the genome is discarded (on_failure = discard)", said)
        self.failure = self.search.stuck() or None

    def check_workers_can_run(self, now: float, grace_s: float = UNABLE_GRACE_S) -> None:
        """Fail the run when no worker that can build the task is left (see Roster)."""
        if self.failure is not None:
            return
        unable = self.roster.none_can_run(now, grace_s)
        if unable is not None:
            worker, error = unable
            self.failure = f"no worker can run task {self.spec.task_name} ({worker}: {error})"

    def on_worker_gone(self, worker: str) -> None:
        stopped = self.roster.lose(worker)  # it said it was stopped: its genome did nothing
        running, lost = self.leases.release(worker)
        self.drop_parked(worker)
        if lost:
            if stopped:
                self.counters.workers_left += 1
            else:
                self.counters.workers_lost += 1
            log.warning(
                "worker %s %s; its %d jobs go out again",
                worker,
                "was stopped" if stopped else "is gone",
                len(lost),
            )
        why = "worker left" if stopped else "worker gone"
        for lease in lost:
            self.search.requeue(lease.job.job_id, why, lease.worker)
        if running is not None and not stopped:
            # a genome that crashes its simulator kills each worker that takes it: counted as
            # a failed evaluation, so that it ends the run rather than every worker in turn
            # (a worker killed without a word for another reason, SIGKILL or a lost node,
            # costs an innocent genome one count)
            self._count_failure(
                running.genome_id,
                running.job_id,
                worker,
                "its worker was lost while evaluating it (killed, crashed, or cut off)",
            )

    def expire_leases(self, now: float) -> None:
        expired = self.leases.expire(now)
        if expired:
            log.warning(
                "%d leases ran out (worker %s not heard from for %.0f s); their jobs go out again",
                len(expired),
                expired[0].worker,
                self.lease_s,
            )
        for lease in expired:
            self.counters.lease_expired += 1
            self.search.requeue(lease.job.job_id, "lease expired", lease.worker)

    def dispatch(self, now: float) -> None:
        while self.parked and not self.search.done:
            job = self.search.ask()
            if job is None:
                self._check_capacity(now)
                break
            _, query, worker, want = self.parked.popleft()
            batch = [job]
            while len(batch) < want and (job := self.search.ask()) is not None:
                batch.append(job)
            for job in batch:
                job.issuer = self.issuer
            message = pack(Jobs.of(batch, self.task.encode_genome), self.keys.run_id)
            if not _answer(query, message):  # the asker is gone: requeue at once
                log.warning("%d jobs requeued: their reply failed", len(batch))
                for job in batch:
                    self.search.requeue(job.job_id, "reply failed", worker)
                continue
            self.leases.send(batch, worker, now)
            self.counters.jobs_sent += len(batch)
            self.counters.peak_jobs_out = max(self.counters.peak_jobs_out, len(self.leases))
        if not self.parked:
            self._starved_since = None  # every request served: nobody waits
        while self.parked and now - self.parked[0][0] > PARK_S:
            _answer(self.parked.popleft()[1], self._idle)
            if self.search.jobs and not self.search.done:
                self.counters.idle_replies += 1

    def _check_capacity(self, now: float) -> None:
        """Say once when, for CAPACITY_S on end, the search had nothing to hand out while
        fewer jobs were out than workers are alive: the population, not the wire, is what
        keeps workers waiting then."""
        alive = len(self.roster.alive)
        out = len(self.leases)
        starved = (
            out > 0
            and out < alive
            and self.search.live_front() is not None  # not a brief re-evaluation step
        )
        if not starved:
            self._starved_since = None
            return
        if self._starved_since is None:
            self._starved_since = now
        if self._said_capacity or now - self._starved_since < CAPACITY_S:
            return
        self._said_capacity = True
        log.warning(
            "%d workers, but for %.0f s the search had only %d jobs to hand out (population %s);"
            " the others wait. A larger population keeps more workers busy.",
            alive,
            CAPACITY_S,
            out,
            self.spec.config.get("population", "?"),
        )
        self.search.events.append({"type": "capacity", "workers": alive, "jobs_out": out})

    def new_front(self) -> bytes | None:
        """The front message to publish, once per front version (None: nothing new)."""
        live = self.search.live_front()
        if live is None:
            return None
        epoch, base, version, matrix = live
        if version == self._published_version:
            return None
        self._published_version = version
        # the issuer: a worker that outlived this master's dead predecessor may still hold its
        # last front, of the same epoch and base and a higher version, which may dominate what
        # this master's history never reached
        return pack(Front(epoch, base, version, matrix, self.issuer), self.keys.run_id)

    def answer_parked(self, payload: bytes) -> None:
        """Answer every parked job request with ``payload`` (the run is done)."""
        while self.parked:
            _answer(self.parked.popleft()[1], payload)

    def drop_all_parked(self) -> None:
        """Finish every parked job request without a reply: its get ends at once."""
        while self.parked:
            self.parked.popleft()[1].drop()


def _answer(query: zenoh.Query, payload: bytes) -> bool:
    """Reply to a job request and finish it; False (said) if that failed: the asker is gone."""
    try:
        with query:
            query.reply(query.key_expr, payload)
    except Exception as err:
        log.warning("a reply to a job request failed (%s)", err)
        return False
    return True
